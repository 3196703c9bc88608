"""Each live process's CPU against what zenoh-python alone costs for the same traffic,
in one run, thread by thread.

First the floor, twice: ``bench/zenoh_floor.py``'s roles doing nothing but the traffic,
a leader-like publisher (1 kHz, its own clock), a proxy-like relay and a follower-like
side that either answers each message (``echo``, the first floor measured) or, as the
live follower does, publishes on its own 800 Hz clock (``clocked``: the same traffic
as the live pair, the ratios' reference); then
``teleop demo`` (default scenario, no page) once per tree: with ``--before DIR`` first
the package installed in ``DIR`` (``pip install --no-deps --target DIR <checkout>``),
then this one. Every process's threads are read from ``/proc/PID/task/*/stat`` over the
same window and grouped: the main thread (the control loop; the floor's publisher's
loop), the other Python threads (subscriber callbacks, the proxy's release thread) and
zenoh's own (``tx-*``, ``rx-*``, ``net-*``, ``acc-*``). Prints, per process, its share
of a core by group and its ratio to the floor of its role (leader / publisher,
follower / follower-like, netem / relay); with ``--rounds N`` the medians of N rounds.
With ``--before``, the two trees take turns at running first (ABBA...): whichever demo
runs first after the floors costs more (the same tree twice: 0.9–2.2 points more when
first, 2026-12-21), so a fixed order would favour the second.

With ``--instructions`` (Linux ``perf`` with hardware counters), each process's user-space
instructions per second are also counted, thread group by thread group, in a second
window right after the first (``perf stat --per-thread``: the counters' own cost on a VM
would inflate the CPU figures if both were read at once). Instructions do not depend on
how fast the host runs that minute, so their ratio to the floor's is the steadier
figure; what one costs in CPU depends on the caches it finds cold.

With ``--tick-floor``, a third floor: the same processes, the publisher and the clocked
side sending what one compiled call writes, tagged by the product's sealer, and checking
and reading what they receive (``zenoh_floor.py --variant tick``, ``compiled_tick.py``):
what a live side would cost if its whole tick were one compiled call, against the floor.

With ``--page``, a headless Chromium page (Debian's ``/usr/bin/chromium``, 1600 × 1000)
is open on the demo's dashboard, its first tab drawn, for the demo's settle and window:
the demo as users run it. The floors run without one (they have no page to show), so
the ratios then include what the page's load on the machine costs the live processes.

With ``--delay-floor S``, a fourth: the clocked floor with its relay holding every message
``S`` s before republishing it (``zenoh_floor.py --relay-delay``: a heap and a release
thread woken per message, as the proxy's), and the proxy's ratio to it beside the ratio to
the bare relay: what holding messages costs zenoh-python and Python's threads, with none
of the proxy's decisions.

    python bench/cpu_vs_floor.py [--seconds 10] [--settle 15] [--rounds 1] [--before DIR] [--instructions]
                                 [--tick-floor] [--delay-floor S] [--page] [-- DEMO ARGS]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from demo_health import stop_demo, wait_for  # noqa: E402

#: The floor process each live role is measured against.
FLOOR_OF = {"leader": "pub", "follower": "follower", "netem": "relay"}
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


def instructions(pids: dict[str, int], window: float) -> dict[str, dict[str, float]]:
    """Per process, user-space instructions per second by thread group over ``window`` s,
    millions (and ``total``), from ``perf stat --per-thread``."""
    groups = {
        k: {thread_id: group_of(pid, thread_id, name) for thread_id, (name, _) in thread_cpu(pid).items()}
        for k, pid in pids.items()
    }
    out = subprocess.run(
        [
            "perf",
            "stat",
            "-x,",
            "-e",
            "instructions:u",
            "--per-thread",
            "-p",
            ",".join(map(str, pids.values())),
            "--",
            "sleep",
            str(window),
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stderr
    got = {k: dict.fromkeys((*GROUPS, "total"), 0.0) for k in pids}
    for line in out.splitlines():
        cells = line.split(",")
        if len(cells) < 4 or not cells[1].isdigit() or "-" not in cells[0]:
            continue
        thread_id = int(cells[0].rsplit("-", 1)[1])
        for k, by_thread in groups.items():
            if thread_id in by_thread:
                got[k][by_thread[thread_id]] += int(cells[1]) / window / 1e6
                got[k]["total"] += int(cells[1]) / window / 1e6
    return got


def measure_all(pids: dict[str, int], window: float, count: bool) -> dict[str, dict[str, float]]:
    """:func:`measure`, then with ``count`` :func:`instructions` in a second window (as
    ``instr_<group>`` figures)."""
    got = measure(pids, window)
    if count:
        for k, n in instructions(pids, window).items():
            got[k].update({f"instr_{g}": v for g, v in n.items()})
    return got


@contextlib.contextmanager
def running_floor(
    seconds: float, follower: str = "clocked", variant: str = "express", relay_delay: float = 0.0
) -> Iterator[dict[str, int]]:
    """The floor's three processes (:mod:`zenoh_floor`, ``--relay``, the relay holding
    each message ``relay_delay`` s), each running its own ``seconds`` s window once
    connected: their pids by the live role they stand for (``pub``, ``follower``: ``echo``
    or ``clocked``, ``relay``); waited for on exit."""
    cmd = [sys.executable, str(HERE / "zenoh_floor.py"), "--variant", variant, "--relay", "--seconds", str(seconds)]
    cmd += ["--relay-delay", str(relay_delay)]
    procs = {}
    for role, pause in (("relay", 0.7), (follower, 0.7), ("pub", 0.0)):
        procs[role] = subprocess.Popen([*cmd, "--role", role], stdout=subprocess.DEVNULL)
        time.sleep(pause)
    try:
        time.sleep(3.0)  # connected and publishing
        yield {"pub": procs["pub"].pid, "follower": procs[follower].pid, "relay": procs["relay"].pid}
    finally:
        for p in procs.values():
            p.wait(timeout=seconds + 40)


def floor(
    window: float, follower: str, count: bool = False, variant: str = "express", relay_delay: float = 0.0
) -> dict[str, dict[str, float]]:
    """The floor processes' CPU by thread group: ``pub``, ``follower`` (``echo`` or
    ``clocked``, :mod:`zenoh_floor`) and ``relay`` (holding each message ``relay_delay``
    s); ``variant``: :mod:`zenoh_floor`'s."""
    with running_floor(window * (2 if count else 1) + 6, follower, variant, relay_delay) as pids:
        return measure_all(pids, window, count)


@contextlib.contextmanager
def open_page(url: str) -> Iterator[None]:
    """A headless Chromium page at 1600 × 1000 on the dashboard at ``url``, its first tab's
    first plot drawn; closed on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(url, timeout=120_000)
            page.get_by_text("Margins").first.wait_for(timeout=120_000)
            yield
        finally:
            browser.close()


@contextlib.contextmanager
def running_demo(extra: Sequence[str] = (), tree: str | None = None, page: bool = False) -> Iterator[dict[str, int]]:
    """``teleop demo`` with ``extra`` arguments, its package from ``tree`` (a directory
    it is installed in; None: the one this interpreter imports), with ``page`` a browser
    page open on its dashboard: its processes' pids by name; stopped on exit."""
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
        url = re.search(r"dashboard at (\S+)", log.read_text())
        if page and url is None:
            raise RuntimeError(f"teleop demo printed no dashboard URL: {log.read_text()[-300:]}")
        with open_page(url.group(1)) if page and url else contextlib.nullcontext():
            yield pids
    finally:
        stop_demo(proc, log)


def demo(
    settle: float, window: float, extra: list[str], tree: str | None, count: bool = False, page: bool = False
) -> dict[str, dict[str, float]]:
    """The demo's processes' CPU by thread group, by name; ``tree``: a directory the
    package is installed in (None: the one this interpreter imports); ``page``: a browser
    page open on its dashboard."""
    with running_demo(extra, tree, page) as pids:
        time.sleep(settle)
        return measure_all(pids, window, count)


def median(rounds: list[dict[str, dict[str, float]]], name: str) -> dict[str, float]:
    """The median over rounds of each figure of process ``name``."""
    return {g: statistics.median(r[name][g] for r in rounds) for g in rounds[0][name]}


def round_ratio(
    lives: list[dict[str, dict[str, float]]], floors: list[dict[str, dict[str, float]]], role: str, ref: str
) -> float:
    """The median over rounds of each round's ratio of ``role``'s CPU to its floor ``ref``
    (a round's floor and demo are measured a minute apart, on the same machine state)."""
    return statistics.median(round_ratios(lives, floors, role, ref))


def round_ratios(
    lives: list[dict[str, dict[str, float]]], floors: list[dict[str, dict[str, float]]], role: str, ref: str
) -> list[float]:
    """Each round's ratio of ``role``'s CPU to its floor ``ref``."""
    return [r[role]["total"] / f[ref]["total"] for r, f in zip(lives, floors, strict=True)]


def row(name: str, run: str, r: dict[str, float], ratio: str | None) -> str:
    """One table row; ``ratio``: its last column (None: —)."""
    ratio = ratio or "—"
    return f"| {name} | {run} | {r['total']:.1f} | {r['main']:.1f} | {r['python']:.1f} | {r['zenoh']:.1f} | {ratio} |"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0, help="measurement window, s")
    p.add_argument("--settle", type=float, default=15.0, help="seconds of demo before measuring")
    p.add_argument("--rounds", type=int, default=1, help="rounds of every measurement; the medians are printed")
    p.add_argument(
        "--before", metavar="DIR", help="also measure the package installed in DIR (the trees take turns first)"
    )
    p.add_argument("--instructions", action="store_true", help="also count user-space instructions (perf)")
    p.add_argument(
        "--tick-floor",
        action="store_true",
        help="also measure the floor's sides sending and checking tagged packets of one compiled call "
        "(zenoh_floor.py --variant tick: what a wholly compiled tick would cost)",
    )
    p.add_argument(
        "--delay-floor",
        type=float,
        metavar="S",
        help="also measure the floor with its relay holding every message S s (the demo's base delay: 0.1)",
    )
    p.add_argument("--page", action="store_true", help="a headless Chromium page open on the demo's dashboard")
    p.add_argument("demo_args", nargs="*", help="teleop demo arguments (after --)")
    args = p.parse_args()
    if args.instructions and shutil.which("perf") is None:
        p.error("--instructions needs Linux perf (Debian: apt install linux-perf)")
    runs = [("before", args.before)] if args.before else []
    runs.append(("this tree", None))
    floors: dict[str, list[dict[str, dict[str, float]]]] = {"echo": [], "clocked": []}
    if args.tick_floor:
        floors["tick"] = []
    if args.delay_floor:
        floors["delay"] = []
    lives: dict[str, list[dict[str, dict[str, float]]]] = {label: [] for label, _ in runs}
    for r in range(args.rounds):
        for follower in floors:
            variant = "tick" if follower == "tick" else "express"
            side = "clocked" if follower in ("tick", "delay") else follower
            hold = args.delay_floor if follower == "delay" else 0.0
            floors[follower].append(floor(args.seconds, side, args.instructions, variant, hold))
        for label, tree in runs if r % 2 == 0 else runs[::-1]:  # ABBA: each tree first in every other round
            lives[label].append(demo(args.settle, args.seconds, args.demo_args, tree, args.instructions, args.page))
    print(
        f"Medians of {args.rounds} round(s); ratio: the median of each round's ratio to its clocked floor "
        "(to its echo floor in brackets).\n"
    )
    print("| process | run | total, % of a core | main thread | other Python threads | zenoh threads | ratio |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for role, ref in FLOOR_OF.items():
        clocked = median(floors["clocked"], ref)
        echo = median(floors["echo"], ref)
        print(row(f"{ref} floor", "clocked follower", clocked, None))
        if ref != "pub" or echo["total"] != clocked["total"]:
            print(row(f"{ref} floor", "echo follower", echo, None))
        if args.tick_floor:
            tick = median(floors["tick"], ref)
            each = round_ratios(floors["tick"], floors["clocked"], ref, ref)
            print(row(f"{ref} floor", "compiled tick", tick, f"{statistics.median(each):.2f} to the clocked floor"))
        held = ref == "relay" and args.delay_floor
        if held:
            each = round_ratios(floors["delay"], floors["clocked"], ref, ref)
            what = f"holding {args.delay_floor:g} s"
            print(
                row(
                    f"{ref} floor",
                    what,
                    median(floors["delay"], ref),
                    f"{statistics.median(each):.2f} to the clocked floor",
                )
            )
        for label, _ in runs:
            live = median(lives[label], role)
            each = round_ratios(lives[label], floors["clocked"], role, ref)
            ratio = f"{statistics.median(each):.2f} ({round_ratio(lives[label], floors['echo'], role, ref):.2f})"
            if len(each) > 1:
                ratio += f", rounds {min(each):.2f}–{max(each):.2f}"
            if held:
                ratio += f"; to the holding floor {round_ratio(lives[label], floors['delay'], role, ref):.2f}"
            print(row(role, label, live, ratio))
    for label, _ in runs:
        print(row("dashboard", label, median(lives[label], "dashboard"), None))
    if args.instructions:
        print(
            "\nUser-space instructions, millions per second (main / other Python / zenoh threads), medians; "
            "ratio to the clocked floor's:\n"
        )
        print("| process | run | total | main | other Python | zenoh | ratio |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for role, ref in FLOOR_OF.items():
            base = median(floors["clocked"], ref)
            print(instr_row(f"{ref} floor", "clocked follower", base, None))
            if args.tick_floor:
                tick = median(floors["tick"], ref)
                print(
                    instr_row(f"{ref} floor", "compiled tick", tick, f"{tick['instr_total'] / base['instr_total']:.2f}")
                )
            for label, _ in runs:
                live = median(lives[label], role)
                print(instr_row(role, label, live, f"{live['instr_total'] / base['instr_total']:.2f}"))
    return 0


def instr_row(name: str, run: str, r: dict[str, float], ratio: str | None) -> str:
    """One row of the instructions table; ``ratio``: its last column (None: —)."""
    cells = " | ".join(f"{r[f'instr_{g}']:.1f}" for g in ("total", *GROUPS))
    return f"| {name} | {run} | {cells} | {ratio or '—'} |"


if __name__ == "__main__":
    sys.exit(main())
