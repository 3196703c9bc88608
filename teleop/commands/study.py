"""``teleop study``: a live study through the real processes and the proxy."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from teleop.commands.paths import out_dir, parse_list
from teleop.commands.report import write_report
from teleop.config import ConfigError


def add(sub: argparse._SubParsersAction) -> None:
    """Register ``teleop study`` on the subcommand parsers ``sub``."""
    p = sub.add_parser(
        "study",
        help="live fault/jitter study: real leader, follower and proxy through a scenario, per stabilizer",
        description="Run the real leader, follower and netem proxy headless through a study scenario "
        "(see teleop/study.py) once per stabilizer and repeat, then write results.json, arrays.npz, "
        "report.md and figures like teleop grid. Runs are sequential (live processes need the cores).",
    )
    p.add_argument("--scenario", required=True, metavar="FILE", help="study scenario YAML")
    p.add_argument("--stabilizers", default="tbps2,tdpa-cf", metavar="LIST", help="default: tbps2,tdpa-cf")
    p.add_argument("--repeat", type=int, default=1, metavar="N", help="runs per stabilizer (proxy seeds differ)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=cmd_study)


def cmd_study(args: argparse.Namespace) -> int:
    """``teleop study``: see the subcommand's ``--help``."""
    from teleop import figures, study
    from teleop.experiment import check_stabilizers

    stabs = parse_list("--stabilizers", args.stabilizers)
    check_stabilizers(stabs)
    if args.repeat < 1:
        raise ConfigError(f"--repeat must be >= 1, got {args.repeat}")
    scn = study.load_scenario(args.scenario)
    out = out_dir(args.out)
    try:
        result = study.run(scn, stabs, args.repeat, out, progress=False if args.no_progress else None)
    except study.StudyError as e:
        print(f"teleop study: error: {e}", file=sys.stderr)
        return 1
    tmp = out / "results.json.part"
    tmp.write_text(json.dumps(study.results_json(result), indent=1, sort_keys=True) + "\n")
    tmp.replace(out / "results.json")
    table = study.table(result)
    arrays = {f"{env}/{s}/{m}": v for env, by in table.values.items() for s, ms in by.items() for m, v in ms.items()}
    np.savez_compressed(out / "arrays.part.npz", **arrays)
    (out / "arrays.part.npz").replace(out / "arrays.npz")
    figs = write_report(table, out, figures_too=False)
    if not args.no_figures:
        figs = figures.box_plots(table, out / "figures") + study.tracking_figures(result, out / "figures")
    for s in stabs:
        m = result.runs[s][0]["metrics"]
        print(f"{s}: drift {m['drift_mean_m']:.3g} m, Spearman v {m['spearman_v']:.3f}, f {m['spearman_f']:.3f}")
    print(f"{len(stabs) * args.repeat} live runs in {result.wall_s:.1f} s; wrote {out / 'report.md'}, "
          f"{out / 'results.json'}, {len(figs)} figures")  # fmt: skip
    return 0
