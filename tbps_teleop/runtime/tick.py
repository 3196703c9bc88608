"""A live side's whole tick in one compiled call: take the held packet, step the node,
write the packet to send, stamp the recorded row.

The same rule as the endpoint's Python (:class:`tbps_teleop.runtime.process.Endpoint`:
``take``, the node's ``step``, ``send``, ``stamp``), to the bit, with what it keeps
between ticks in arrays the Python shares:

* ``ints`` (int64, :data:`HAVE`, :data:`HELD_RUN`, :data:`HELD_SEQ`, :data:`SEQ`):
  whether a packet was taken yet, the run and sequence number of the last one taken
  (a packet is new when either differs) and the sequence number of the next one sent;
* ``sync``: the clock-offset estimate (:func:`tbps_teleop.runtime.timesync.add_sample`);
* the recorded row, whose runtime fields (:data:`tbps_teleop.runtime.process.RUNTIME_FIELDS`)
  are its first six columns, and the leader's round trip (s) in column ``rtt_col``, kept
  there until the next fresh echo.

The send stamp ``sent`` (s) is read just before the call, so a packet's stamp and the
hold it echoes are taken before the step rather than after it (the step's own time,
a few µs, apart).
"""

from __future__ import annotations

import math

from tbps_teleop.core.compiler import Array, IntArray, kernel
from tbps_teleop.core.node import follower_step_robot, leader_step_hand
from tbps_teleop.runtime.timesync import OFFSET, add_sample
from tbps_teleop.runtime.wire import U8Array, write_body

#: Columns of an endpoint's ``ints``.
HAVE, HELD_RUN, HELD_SEQ, SEQ = range(4)


@kernel
def take(
    ints: IntArray,
    sync: Array,
    no_msg: Array,
    have: bool,
    run: int,
    seq: int,
    t: float,
    values: Array,
    echo: bool,
    et: float,
    eh: float,
    arrival: float,
    now: float,
    timeout: float,
) -> tuple[bool, bool, bool, float]:
    """The held packet at clock ``now`` (s): ``(ok, new, fresh, age)``. ``have``: whether
    one is held (then its ``run``, ``seq``, stamp ``t`` (s), ``values``, echo ``(et, eh)``
    if ``echo``, and ``arrival`` (s)). ``ok`` is false, with nothing taken, if ``values``
    is not the shape of the node's ``no_msg``. A new packet is remembered in ``ints`` and
    its echo added to ``sync``; fresh: arrived at most ``timeout`` s ago
    (:func:`tbps_teleop.core.node.is_fresh`); age: ``now − t``, s (NaN: none)."""
    if not have:
        return True, False, False, math.nan
    if values.shape[0] != no_msg.shape[0] or values.shape[1] != no_msg.shape[1]:
        return False, False, False, math.nan
    new = not (ints[HAVE] == 1 and ints[HELD_RUN] == run and ints[HELD_SEQ] == seq)
    if new:
        ints[HAVE], ints[HELD_RUN], ints[HELD_SEQ] = 1, run, seq
        if echo:
            add_sample(sync, et, t, eh, arrival)
    return True, new, now - arrival <= timeout, now - t


@kernel
def send(
    ints: IntArray,
    sync: Array,
    buf: U8Array,
    code: int,
    my_run: int,
    my_dt: float,
    dof: int,
    flat: Array,
    bits: Array,
    sent: float,
    have: bool,
    run: int,
    seq: int,
    t: float,
    arrival: float,
    row: Array,
    t_nominal: float,
    now: float,
    lateness: float,
) -> int:
    """Write the packet body of the message ``flat`` (:func:`tbps_teleop.runtime.wire.write_body`
    into ``buf``, sequence number ``ints[SEQ]``, then counted), stamped ``sent`` (s) and
    echoing the held packet's ``t`` and how long it was held (``sent − arrival``, s) if
    ``have``; then the row's runtime fields. Returns the body's length, bytes."""
    n = write_body(buf, code, my_run, ints[SEQ], sent, my_dt, dof, flat, have, t, sent - arrival, bits)
    ints[SEQ] += 1
    row[0], row[1], row[2] = t_nominal, now, lateness
    if have:
        row[3], row[4] = float(seq), arrival - t
    else:
        row[3], row[4] = -1.0, math.nan
    row[5] = sync[OFFSET]
    return n


@kernel
def leader_tick(
    lp: Array,
    step_gain: float,
    ls: Array,
    run_of: IntArray,
    gain: Array,
    hand: Array,
    hp: Array,
    dt: float,
    rows: Array,
    sent_msg: Array,
    out: Array,
    columns: IntArray,
    no_msg: Array,
    ints: IntArray,
    sync: Array,
    buf: U8Array,
    code: int,
    my_run: int,
    flat: Array,
    bits: Array,
    timeout: float,
    rtt_col: int,
    f_star: Array,
    i: int,
    have: bool,
    run: int,
    seq: int,
    t: float,
    values: Array,
    echo: bool,
    et: float,
    eh: float,
    arrival: float,
    now: float,
    sent: float,
    lateness: float,
    t_nominal: float,
) -> int:
    """One leader tick: :func:`take`, the round trip into ``out[rtt_col]`` while fresh
    with an echo (s, ``arrival − et − eh``), the node's step
    (:func:`tbps_teleop.core.node.leader_step_hand`, the node's buffers from ``lp`` to
    ``columns``: :meth:`tbps_teleop.core.node.LeaderNode.step_buffers`) with the exogenous
    force row ``i`` of ``f_star`` (N), then :func:`send` into ``out``. Returns the packet
    body's length, bytes, or −1 with nothing done if ``values`` is not ``no_msg``'s shape."""
    ok, new, fresh, age = take(ints, sync, no_msg, have, run, seq, t, values, echo, et, eh, arrival, now, timeout)
    if not ok:
        return -1
    if fresh and echo:
        out[rtt_col] = arrival - et - eh
    msg = values if new else no_msg
    peer = run if new else 0
    leader_step_hand(
        lp,
        step_gain,
        ls,
        run_of,
        gain,
        new,
        msg,
        peer,
        fresh,
        hand,
        hp,
        f_star,
        i,
        age,
        dt,
        rows,
        sent_msg,
        out,
        columns,
    )
    dof = ls.shape[2]
    return send(
        ints,
        sync,
        buf,
        code,
        my_run,
        dt,
        dof,
        flat,
        bits,
        sent,
        have,
        run,
        seq,
        t,
        arrival,
        out,
        t_nominal,
        now,
        lateness,
    )


@kernel
def follower_tick(
    fp: Array,
    fs: Array,
    fi: IntArray,
    env_kind: int,
    yield_tau: float,
    ep: Array,
    robot: Array,
    dt: float,
    f3: Array,
    rows: Array,
    sent_msg: Array,
    out: Array,
    columns: IntArray,
    no_msg: Array,
    ints: IntArray,
    sync: Array,
    buf: U8Array,
    code: int,
    my_run: int,
    flat: Array,
    bits: Array,
    timeout: float,
    have: bool,
    run: int,
    seq: int,
    t: float,
    values: Array,
    echo: bool,
    et: float,
    eh: float,
    arrival: float,
    now: float,
    sent: float,
    lateness: float,
    t_nominal: float,
) -> int:
    """One follower tick: :func:`take`, the node's step
    (:func:`tbps_teleop.core.node.follower_step_robot`, the node's buffers from ``fp`` to
    ``columns``: :meth:`tbps_teleop.core.node.FollowerNode.step_buffers`), then
    :func:`send` into ``out``; returns as :func:`leader_tick`."""
    ok, new, fresh, age = take(ints, sync, no_msg, have, run, seq, t, values, echo, et, eh, arrival, now, timeout)
    if not ok:
        return -1
    msg = values if new else no_msg
    peer = run if new else 0
    follower_step_robot(
        fp, fs, fi, new, msg, peer, fresh, env_kind, yield_tau, ep, robot, age, dt, f3, rows, sent_msg, out, columns
    )
    dof = fs.shape[2]
    return send(
        ints,
        sync,
        buf,
        code,
        my_run,
        dt,
        dof,
        flat,
        bits,
        sent,
        have,
        run,
        seq,
        t,
        arrival,
        out,
        t_nominal,
        now,
        lateness,
    )
