"""Each live process's CPU against what zenoh-python alone costs for the same traffic,
in one run, thread by thread.

First the floor: ``bench/zenoh_floor.py``'s three roles (a leader-like publisher, a
follower-like echo and a proxy-like relay doing nothing but the traffic); then
``teleop demo`` (default scenario, no page) once per tree: with ``--before DIR`` first
the package installed in ``DIR`` (``pip install --no-deps --target DIR <checkout>``),
then this one. Every process's threads are read from ``/proc/PID/task/*/stat`` over the
same window and grouped: the main thread (the control loop; the floor's publisher's
loop), the other Python threads (subscriber callbacks, the proxy's release thread) and
zenoh's own (``tx-*``, ``rx-*``, ``net-*``, ``acc-*``). Prints, per process, its share
of a core by group and its ratio to the floor of its role (leader / publisher,
follower / echo, netem / relay).

    python bench/cpu_vs_floor.py [--seconds 10] [--settle 15] [--before DIR] [-- DEMO ARGS]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from demo_health import stop_demo, wait_for  # noqa: E402

#: The floor process each live role is measured against.
FLOOR_OF = {"leader": "pub", "follower": "echo", "netem": "relay"}
#: Thread groups, in print order.
GROUPS = ("main", "python", "zenoh")
_ZENOH_THREAD = re.compile(r"^(tx|rx|net|acc|app)-\d+$")


def thread_cpu(pid: int) -> dict[int, tuple[str, float]]:
    """Each thread of ``pid``: (name, user + system CPU so far, s)."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        out[int(tid)] = (name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def group_of(pid: int, tid: int, name: str) -> str:
    """``main``, ``python`` or ``zenoh`` for a thread."""
    if tid == pid:
        return "main"
    return "zenoh" if _ZENOH_THREAD.match(name) else "python"


def measure(pids: dict[str, int], window: float) -> dict[str, dict[str, float]]:
    """Per process, CPU by thread group over ``window`` s, % of a core (and ``total``)."""
    before = {k: thread_cpu(p) for k, p in pids.items()}
    t0 = time.monotonic()
    time.sleep(window)
    after = {k: thread_cpu(p) for k, p in pids.items()}
    dt = time.monotonic() - t0
    out: dict[str, dict[str, float]] = {}
    for k, pid in pids.items():
        share = dict.fromkeys(GROUPS, 0.0)
        for tid, (name, cpu) in after[k].items():
            share[group_of(pid, tid, name)] += 100 * (cpu - before[k].get(tid, (name, 0.0))[1]) / dt
        share["total"] = sum(share.values())
        out[k] = share
    return out


def floor(window: float) -> dict[str, dict[str, float]]:
    """The floor processes' CPU by thread group: ``pub``, ``echo``, ``relay``."""
    cmd = [sys.executable, str(HERE / "zenoh_floor.py"), "--relay", "--seconds", str(window + 6), "--role"]
    procs = {}
    for role, pause in (("relay", 0.7), ("echo", 0.7), ("pub", 0.0)):
        procs[role] = subprocess.Popen([*cmd, role], stdout=subprocess.DEVNULL)
        time.sleep(pause)
    try:
        time.sleep(3.0)  # connected and publishing
        return measure({k: p.pid for k, p in procs.items()}, window)
    finally:
        for p in procs.values():
            p.wait(timeout=window + 40)


def demo(settle: float, window: float, extra: list[str], tree: str | None) -> dict[str, dict[str, float]]:
    """The demo's processes' CPU by thread group, by name; ``tree``: a directory the
    package is installed in (None: the one this interpreter imports)."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = tree
    log = Path(tempfile.mkstemp(prefix="cpu-vs-floor-", suffix=".log")[1])
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tbps_teleop", "demo", *extra],
            stdout=out,
            stderr=out,
            env=env,
            cwd=tempfile.gettempdir(),  # not a checkout: the package comes from the environment
            start_new_session=True,
        )
    try:
        m = wait_for(log, r"pids (.+)\n", 60.0)
        if m is None:
            raise RuntimeError(f"teleop demo did not start: {log.read_text()[-300:]}")
        pids = {k: int(v) for k, v in re.findall(r"(\S+)=(\d+)", m.group(1))}
        time.sleep(settle)
        return measure(pids, window)
    finally:
        stop_demo(proc, log)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0, help="measurement window, s")
    p.add_argument("--settle", type=float, default=15.0, help="seconds of demo before measuring")
    p.add_argument("--before", metavar="DIR", help="also measure the package installed in DIR, first")
    p.add_argument("demo_args", nargs="*", help="teleop demo arguments (after --)")
    args = p.parse_args()
    base = floor(args.seconds)
    runs = [("before", args.before)] if args.before else []
    runs.append(("this tree", None))
    results = [(label, demo(args.settle, args.seconds, args.demo_args, tree)) for label, tree in runs]
    print("| process | run | total, % of a core | main thread | other Python threads | zenoh threads | ratio |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for role, ref in FLOOR_OF.items():
        f = base[ref]
        print(f"| {ref} (floor) | — | {f['total']:.1f} | {f['main']:.1f} | {f['python']:.1f} | {f['zenoh']:.1f} | 1 |")
        for label, live in results:
            if role in live:
                r = live[role]
                print(
                    f"| {role} | {label} | {r['total']:.1f} | {r['main']:.1f} | {r['python']:.1f} | "
                    f"{r['zenoh']:.1f} | {r['total'] / f['total']:.2f} |"
                )
    for label, live in results:
        if "dashboard" in live:
            print(f"| dashboard | {label} | {live['dashboard']['total']:.1f} | | | | — |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
