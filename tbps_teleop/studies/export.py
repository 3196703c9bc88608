"""Recordings in the formats other tools read: MCAP (Foxglove, PlotJuggler) and CSV.

``teleop export RUN... --to mcap|csv --out PATH`` converts the live processes'
recordings after the run (:mod:`tbps_teleop.runtime.recording`), so the 1 kHz loops keep their
fixed-row binary append (``docs/benchmarks.md``, "Recording formats").

MCAP (``mcap`` extra): one file per run; per side two JSON-schema channels,
``/<side>/tick`` (one message per tick: every recorded series, bare names as in
``docs/formats.md``, NaN as null) and ``/<side>/meta`` (one message: role, session,
run id, clock stamp, configuration). ``log_time`` and ``publish_time`` are nanoseconds
since the epoch: each side's ``wall`` on its machine's wall clock, or with ``align``
the follower's on the leader's (through the ``clock_offset`` it estimated, then the
leader's clock stamp), for machines whose wall clocks disagree.

CSV: per run a directory with ``leader.csv`` / ``follower.csv``, the flat columns of
:func:`tbps_teleop.runtime.recording.columns` (``leader.x0[0]``, …) and ``<side>.epoch`` (s).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.runtime.recording import columns, epoch, peer_clock

#: Output formats.
FORMATS = ("mcap", "csv")


def _schema(rec: Mapping[str, Any], role: str) -> dict[str, Any]:
    props: dict[str, Any] = {}
    for name, v in rec.items():
        if name == "meta":
            continue
        num = {"type": ["number", "null"]}
        props[name] = num if v.ndim == 1 else {"type": "array", "items": num, "minItems": v.shape[1]}
    return {"title": f"teleop.{role}.tick", "type": "object", "properties": props}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def log_times(run: Mapping[str, Mapping[str, Any]], align: bool) -> dict[str, np.ndarray]:
    """Per side, each row's time in nanoseconds since the epoch (see the module text).

    Raises:
        ValueError: a recording without a clock stamp, or ``align`` without a leader
            recording or without any clock-offset estimate in the follower's.
    """
    out = {role: np.round(epoch(rec) * 1e9).astype(np.int64) for role, rec in run.items()}
    if align and "follower" in run:
        if "leader" not in run:
            raise ValueError("--align: needs the leader's recording of the run")
        lead = run["leader"]["meta"]["clock"]
        on_leader = peer_clock(run["follower"])
        if not np.isfinite(on_leader).any():
            raise ValueError("--align: the follower's recording has no clock-offset estimate")
        t = float(lead["epoch_s"]) + (on_leader - float(lead["monotonic_s"]))
        out["follower"] = np.round(t * 1e9).astype(np.int64)
    return out


def to_mcap(run: Mapping[str, Mapping[str, Any]], path: Path, align: bool = False) -> Path:
    """Write one run (recordings by role) as an MCAP file at ``path``; returns it.

    Raises:
        ImportError: the ``mcap`` package is missing (``pip install 'tbps-teleop[mcap]'``).
        ValueError: see :func:`log_times`.
    """
    try:
        from mcap.writer import Writer
    except ImportError:  # an optional extra
        raise ImportError("--to mcap needs the mcap package: pip install 'tbps-teleop[mcap]'") from None
    from tbps_teleop.runtime.args import version_string

    times = log_times(run, align)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        w = Writer(f)
        w.start(profile="", library=version_string())
        for role, rec in run.items():
            tick_schema = w.register_schema(
                f"teleop.{role}.tick", "jsonschema", json.dumps(_schema(rec, role)).encode()
            )
            meta_schema = w.register_schema(f"teleop.{role}.meta", "jsonschema", b'{"type": "object"}')
            tick = w.register_channel(f"/{role}/tick", "json", tick_schema)
            meta = w.register_channel(f"/{role}/meta", "json", meta_schema)
            ts = times[role]
            w.add_message(meta, int(ts[0]), json.dumps(rec["meta"], default=str).encode(), int(ts[0]))
            names = [n for n in rec if n != "meta"]
            arrays = [rec[n].tolist() for n in names]
            for i in range(len(ts)):
                msg = {}
                for n, a in zip(names, arrays, strict=True):
                    v = a[i]
                    msg[n] = [_finite(x) for x in v] if isinstance(v, list) else _finite(v)
                w.add_message(tick, int(ts[i]), json.dumps(msg).encode(), int(ts[i]), sequence=i)
        w.finish()
    tmp.replace(path)
    return path


def to_csv(run: Mapping[str, Mapping[str, Any]], directory: Path) -> list[Path]:
    """Write one run as ``directory/<side>.csv`` (flat columns and ``<side>.epoch``);
    returns the files."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for role, rec in run.items():
        cols = dict(columns(rec))
        if isinstance(rec["meta"].get("clock"), dict):
            cols[f"{role}.epoch"] = epoch(rec)
        p = directory / f"{role}.csv"
        tmp = p.with_name(p.name + ".part")
        with open(tmp, "w", newline="") as f:
            out = csv.writer(f)
            out.writerow(cols)
            for row in zip(*cols.values(), strict=True):
                out.writerow(["" if not math.isfinite(x) else repr(float(x)) for x in row])
        tmp.replace(p)
        paths.append(p)
    return paths


def export(runs: Sequence[Mapping[str, Mapping[str, Any]]], to: str, out: Path, align: bool = False) -> list[Path]:
    """Export ``runs`` (:func:`tbps_teleop.runtime.recording.sessions`) as ``to`` (:data:`FORMATS`).

    ``out``: with one run, the MCAP file (``.mcap``) or the CSV directory; with several,
    a directory holding ``<run>.mcap`` or ``<run>/`` per run, named after each run's
    directory (``run<i>`` for loose files). Returns the files written.
    """
    if to not in FORMATS:
        raise ValueError(f"--to {to}: expected one of {', '.join(FORMATS)}")
    written: list[Path] = []
    single = len(runs) == 1 and (to == "csv" or out.suffix == ".mcap")
    if not single:
        out.mkdir(parents=True, exist_ok=True)
    names: set[str] = set()
    for i, run in enumerate(runs):
        name = Path(str(next(iter(run.values()))["meta"].get("path", ""))).parent.name or f"run{i}"
        name = name if name not in names else f"{name}-{i}"
        names.add(name)
        if to == "mcap":
            written.append(to_mcap(run, out if single else out / f"{name}.mcap", align))
        else:
            written += to_csv(run, out if single else out / name)
    return written
