"""``teleop study``: a live study through the real processes and the proxy."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tbps_teleop.commands.paths import out_dir, parse_list
from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import ConfigError

#: ``teleop study --help``'s description.
DESCRIPTION = (
    "Run the real leader, follower and netem proxy headless through a study scenario and every "
    "condition of its sweep (see tbps_teleop/studies/study.py), per stabilizer and repeat, then write results.json "
    "(with per-event metrics), report.md (per sweep axis, per event, TBPS² against each paired by condition "
    "and seed) and figures. Each finished run is kept in DIR/partial/; --resume DIR runs the rest."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop study`` on ``p``."""
    p.add_argument("--scenario", metavar="FILE", help="study scenario YAML or shipped name (study-faults, study-sweep)")
    p.add_argument("--stabilizers", default="tbps2,tdpa-cf", metavar="LIST", help="default: tbps2,tdpa-cf")
    p.add_argument(
        "--repeat", type=int, default=1, metavar="N", help="runs per condition and stabilizer (proxy seeds differ)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="runs at once on this machine (each trio on its own ports and session; more than one "
        "on two cores costs loop timing: docs/benchmarks.md)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786 "
        "(each worker runs one trio at a time: start workers with --nthreads 1)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--resume", metavar="DIR", help="finish the partial study in DIR (its arguments)")
    p.set_defaults(func=cmd_study)


def _from_partial(directory: str) -> tuple[Any, tuple[str, ...], int]:
    """The study, stabilizers and repeat of the partial run in ``directory``."""
    import tempfile

    from tbps_teleop.studies import study
    from tbps_teleop.studies.batches import Checkpoint

    a = Checkpoint(directory).plan()["args"]
    try:
        data = {
            "duration": a["duration_s"],
            "config": a["config"],
            "netem": a["netem"],
            "events": a["events"],
            "seed": a["seed"],
            "sweep": a["sweep"],
        }
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"{a['scenario']}.yaml"
            cfgmod.write_yaml(path, data)
            return study.load_study(path), tuple(a["stabilizers"]), int(a["repeat"])
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"--resume {directory}: bad stored arguments ({e})") from None


def cmd_study(args: argparse.Namespace) -> int:
    """``teleop study``: see the subcommand's ``--help``."""
    from tbps_teleop.studies import study, study_report
    from tbps_teleop.studies.batches import Checkpoint
    from tbps_teleop.studies.experiment import check_stabilizers

    if (args.out is None) == (args.resume is None):
        raise ConfigError("give --out DIR (and --scenario FILE) for a new study or --resume DIR")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.resume is not None:
        st, stabs, repeat = _from_partial(args.resume)
        out = out_dir(args.resume)
    else:
        if args.scenario is None:
            raise ConfigError("--scenario FILE: needed for a new study")
        stabs = parse_list("--stabilizers", args.stabilizers)
        check_stabilizers(stabs)
        if args.repeat < 1:
            raise ConfigError(f"--repeat must be >= 1, got {args.repeat}")
        repeat = args.repeat
        st = study.load_study(args.scenario)  # every condition validated before anything starts
        out = out_dir(args.out)
    try:
        result = study.run(
            st,
            stabs,
            repeat,
            out,
            progress=False if args.no_progress else None,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume is not None,
        )
    except study.StudyError as e:
        print(f"teleop study: error: {e}", file=sys.stderr)
        return 1
    tmp = out / "results.json.part"
    tmp.write_text(json.dumps(study.results_json(result), indent=1, sort_keys=True) + "\n")
    tmp.replace(out / "results.json")
    tmp = out / "report.md.part"
    tmp.write_text(study_report.markdown(result) + "\n")
    tmp.replace(out / "report.md")
    figs = []
    if not args.no_figures:
        figs = study.tracking_figures(result, out / "figures") + study_report.figures(result, out / "figures")
    Checkpoint(out).finish()
    for r in result.runs:
        m = r["metrics"]
        print(
            f"{r['name']}: drift {_shown(m['drift_mean_m'], '.3g')} m, "
            f"true error {_shown(m['tracking_error_mean_m'], '.3g')} m, "
            f"Spearman v {_shown(m['spearman_v'], '.3f')}, f {_shown(m['spearman_f'], '.3f')}"
        )
    print(
        f"{len(result.runs)} live runs in {result.wall_s:.1f} s; wrote {out / 'report.md'}, "
        f"{out / 'results.json'}, {len(figs)} figures"
    )
    return 0


def _shown(value: float | None, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``n/a`` where the run left it undefined
    (``None``: e.g. the true error of a follower that never held a leader packet)."""
    return "n/a" if value is None else format(value, spec)
