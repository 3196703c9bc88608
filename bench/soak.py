"""Soak: the demo's four processes for a long run through a cycling netem scenario.

Starts the netem proxy (a timeline that cycles every ``--period`` s through delay,
jitter, loss, bursts, reordering, duplication, a delay step and a blackout), the
follower and the leader (``--link proxy``, recording every tick) and the dashboard, on
their own ports and session. Every ``--interval`` s it samples each process's resident
memory and CPU time from ``/proc``. At the end it stops everything with SIGTERM and
reads the recordings: ticks done against ticks due, loop lateness, the stabilizer
margins at every tick, the largest rendered force and commanded velocity, and the
memory growth per process (least-squares slope after the first 5 minutes).

    python bench/soak.py --minutes 60 --out /tmp/soak   # prints a Markdown summary

Writes ``summary.json`` and ``memory.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import yaml

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import load

CYCLE = [  # (name, netem settings update applied to both directions)
    ("100 ms", {"delay": {"kind": "constant", "base": 0.1, "jitter": {"dist": "none"}}, "loss": {"kind": "none"}}),
    ("jitter 10 ms ρ 0.8", {"delay": {"jitter": {"dist": "normal", "scale": 0.01, "corr": 0.8}}}),
    ("loss 20 %", {"delay": {"jitter": {"dist": "none"}}, "loss": {"kind": "bernoulli", "p": 0.2}}),
    ("GE bursts", {"loss": {"kind": "gilbert_elliott", "p": 0.02, "r": 0.2, "loss_bad": 1.0, "loss_good": 0.0}}),
    (
        "reorder",
        {"loss": {"kind": "none"}, "order": "timestamp", "delay": {"jitter": {"dist": "uniform", "scale": 0.02}}},
    ),
    ("duplicate 30 %", {"order": "fifo", "delay": {"jitter": {"dist": "none"}}, "duplicate": 0.3}),
    ("delay 400 ms", {"duplicate": 0.0, "delay": {"base": 0.4}}),
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def timeline(minutes: float, period: float) -> dict:
    events, t, i = [], 0.0, 0
    while t < minutes * 60:
        _, upd = CYCLE[i % len(CYCLE)]
        events.append({"at": round(t, 3), "set": {"l2f": upd, "f2l": upd}})
        if i % len(CYCLE) == len(CYCLE) - 1:
            events.append({"at": round(t + period / 2, 3), "blackout": {"duration": 1.0, "direction": "both"}})
        t += period
        i += 1
    return {"events": events}


def proc_sample(pid: int) -> tuple[float, float]:
    """(resident MB, CPU seconds) of a process."""
    rss = 0.0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss = float(line.split()[1]) / 1024
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    tck = os.sysconf("SC_CLK_TCK")
    return rss, (int(fields[11]) + int(fields[12])) / tck


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--period", type=float, default=30.0, help="seconds per impairment of the cycle")
    ap.add_argument("--interval", type=float, default=10.0, help="memory sampling interval, s")
    ap.add_argument("--out", default="/tmp/soak")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "timeline.yaml").write_text(yaml.safe_dump(timeline(args.minutes, args.period)))
    pl, pf, pd = free_port(), free_port(), free_port()
    s = ["--session", "soak"]
    dur = args.minutes * 60
    specs = {
        "netem": [
            "netem",
            *s,
            "--connect",
            f"tcp/127.0.0.1:{pl}",
            "--connect",
            f"tcp/127.0.0.1:{pf}",
            "--scenario",
            str(out / "timeline.yaml"),
            "--quiet",
        ],
        "follower": [
            "follower",
            *s,
            "--listen",
            f"tcp/127.0.0.1:{pf}",
            "--connect",
            f"tcp/127.0.0.1:{pl}",
            "--link",
            "proxy",
            "--record",
            str(out / "follower.rec"),
            "--quiet",
        ],
        "leader": [
            "leader",
            *s,
            "--listen",
            f"tcp/127.0.0.1:{pl}",
            "--link",
            "proxy",
            "--record",
            str(out / "leader.rec"),
            "--duration",
            str(dur),
            "--quiet",
        ],
        "dashboard": ["dashboard", *s, "--connect", f"tcp/127.0.0.1:{pl}", "--port", str(pd)],
    }
    procs = {
        n: subprocess.Popen([*command(), *a], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        for n, a in specs.items()
    }
    t0 = time.monotonic()
    samples: dict[str, list[tuple[float, float, float]]] = {n: [] for n in procs}
    try:
        while procs["leader"].poll() is None:
            for n, p in procs.items():
                if p.poll() is None:
                    rss, cpu = proc_sample(p.pid)
                    samples[n].append((time.monotonic() - t0, rss, cpu))
            time.sleep(args.interval)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes = {}
        for n, p in procs.items():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            codes[n] = p.returncode
    summary: dict = {"minutes": args.minutes, "exit_codes": codes, "processes": {}}
    for n, ss in samples.items():
        a = np.array(ss)
        late = a[a[:, 0] > 300] if len(a) and (a[:, 0] > 300).sum() > 3 else a
        slope = float(np.polyfit(late[:, 0] / 3600, late[:, 1], 1)[0]) if len(late) > 2 else float("nan")
        wall = a[-1, 0] - a[0, 0] if len(a) > 1 else float("nan")
        summary["processes"][n] = {
            "rss_start_mb": float(a[0, 1]),
            "rss_end_mb": float(a[-1, 1]),
            "rss_max_mb": float(a[:, 1].max()),
            "rss_slope_mb_per_h": slope,
            "cpu_share": float((a[-1, 2] - a[0, 2]) / wall) if wall else None,
        }
    for side, period in (("leader", 0.001), ("follower", 0.00125)):
        r = load(out / f"{side}.rec")
        k = np.round(r["t"] / period).astype(np.int64)
        summary[side] = {
            "ticks": len(k),
            "ticks_missing": int((k[-1] - k[0] + 1) - len(np.unique(k))),
            "lateness_p50_ms": float(np.percentile(r["lateness"], 50) * 1e3),
            "lateness_p99_ms": float(np.percentile(r["lateness"], 99) * 1e3),
            "lateness_max_ms": float(r["lateness"].max() * 1e3),
            "min_margin_j": float(np.nanmin(r["margin"])),
            "max_abs_command": float(np.abs(r["f0" if side == "leader" else "v3"]).max()),
            "stale_fraction": float(1.0 - r["fresh"].mean()),
        }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
        for n, ss in samples.items():
            a = np.array(ss)
            ax.plot(a[:, 0] / 60, a[:, 1], label=n)
        ax.set_xlabel("t [min]")
        ax.set_ylabel("resident memory [MB]")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.savefig(out / "memory.png", dpi=110)
    except ImportError:  # pragma: no cover
        pass
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
