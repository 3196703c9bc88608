"""Every fault scenario through the real processes, as the table of docs/reliability.md.

Runs each network fault of :data:`tbps_teleop.studies.reliability.FAULTS` (proxy timelines) and a
SIGKILL + restart of the leader, the follower and the proxy, then prints one Markdown
row per fault: time from the fault to each side's safe state, from the end of the
outage (or the restart) to resumed teleoperation, the smallest margin, the largest
rendered force / commanded velocity, and for a killed side what its recording lost.

    python bench/reliability.py [--workdir /tmp/reliability] [--stabilizer tbps2]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tbps_teleop.studies.reliability import FAULTS, LIMITS, run_fault, run_kill


def ms(x: float | None) -> str:
    return "–" if x is None else f"{x * 1e3:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", default="/tmp/reliability")
    ap.add_argument("--stabilizer", default="tbps2")
    args = ap.parse_args()
    root = Path(args.workdir)
    results = [run_fault(f, root / f"fault{i}", args.stabilizer) for i, f in enumerate(FAULTS)]
    results += [run_kill(v, root / f"kill-{v}") for v in ("leader", "follower", "netem")]
    (root / "results.json").write_text(json.dumps(results, indent=1))
    print(f"Limits: |f0| ≤ {LIMITS['f_max']:g} N, |v3| ≤ {LIMITS['v_max']:g} m/s; times in ms.\n")
    print(
        "| fault | leader → safe | leader resumed | follower → safe | follower resumed | min margin L / F, J "
        "| max \\|f0\\| N / \\|v3\\| m/s | killed side: recording lost |"
    )
    print("|---|---:|---:|---:|---:|---|---|---|")
    for r in results:
        lead, fol = r["leader"], r["follower"]
        lost = "–"
        for side in (lead, fol):
            if side.get("killed"):
                lost = f"{side['lost_s'] * 1e3:.0f} ms, loads: {side['recording_loads']}"
        cells = []
        for side in (lead, fol):
            if side.get("killed"):
                cells += ["killed", "restarted"]
            else:
                cells += [ms(side["safe_s"]), ms(side["resume_s"])]
        margins = " / ".join(f"{s['min_margin_j']:.2g}" for s in (lead, fol))
        cmds = " / ".join(f"{s['max_abs_command']:.3g}" if "max_abs_command" in s else "–" for s in (lead, fol))
        print(f"| {r['fault']} | {' | '.join(cells)} | {margins} | {cmds} | {lost} |")


if __name__ == "__main__":
    main()
