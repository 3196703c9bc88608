"""Recordings read by other tools: MCAP read back with the ``mcap`` reader, CSV, pandas."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import Recorder, columns, epoch, load, peer_clock, to_dataframe

from .conftest import ROOT


def write_rec(path: Path, role: str, n: int = 50, clock: bool = True, offset_from: int = 5) -> dict[str, Any]:
    """A recording written by the recorder the processes use, with known values."""
    meta: dict[str, Any] = {"role": role, "session": "x", "run": 1}
    if clock:
        meta["clock"] = {"epoch_s": 1_700_000_000.0, "monotonic_s": 100.0}
    fields = [("t", 0), ("wall", 0), ("fresh", 0), ("clock_offset", 0), ("x0", 2)]
    rec = Recorder(path, fields, meta)
    for k in range(n):
        off = 1000.0 if k >= offset_from else math.nan
        rec.append_row(
            {
                "t": k * 1e-3,
                "wall": 100.5 + k * 1e-3,
                "fresh": float(k % 2),
                "clock_offset": off,
                "x0": [k * 0.1, math.nan if k == 3 else -k * 0.1],
            }
        )
    rec.close()
    return load(path)


def read_mcap(path: Path) -> tuple[dict[str, Any], list[tuple[str, int, dict[str, Any]]]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        msgs = [(ch.topic, m.log_time, json.loads(m.data)) for _, ch, m in reader.iter_messages()]
    return schemas, msgs


def test_columns_dataframe_epoch_and_peer_clock(tmp_path: Path) -> None:
    rec = write_rec(tmp_path / "leader.rec", "leader")
    names = [n for n, _ in columns(rec)]
    assert names == ["leader.t", "leader.wall", "leader.fresh", "leader.clock_offset", "leader.x0[0]", "leader.x0[1]"]
    assert epoch(rec)[0] == pytest.approx(1_700_000_000.5)
    on_peer = peer_clock(rec)
    assert on_peer[0] == pytest.approx(1100.5) and on_peer[-1] == pytest.approx(1100.5 + 49e-3)  # back-filled
    df = to_dataframe(tmp_path / "leader.rec")
    assert df.index.name == "leader.t" and len(df) == 50
    assert list(df.columns)[-1] == "leader.epoch" and "leader.x0[1]" in df.columns
    assert np.isnan(df["leader.x0[1]"].iloc[3]) and df["leader.x0[0]"].iloc[10] == pytest.approx(1.0)


def test_mcap_has_one_message_per_tick_on_typed_channels(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    write_rec(run / "leader.rec", "leader")
    write_rec(run / "follower.rec", "follower", n=40)
    out = tmp_path / "run.mcap"
    r = subprocess.run(
        [*command(), "export", str(run), "--to", "mcap", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    schemas, msgs = read_mcap(out)
    assert set(schemas) == {"teleop.leader.tick", "teleop.leader.meta", "teleop.follower.tick", "teleop.follower.meta"}
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    props = json.loads(schemas["teleop.leader.tick"].data)["properties"]
    assert props["x0"]["type"] == "array" and props["fresh"]["type"] == ["number", "null"]
    by_topic: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    for topic, t, m in msgs:
        by_topic.setdefault(topic, []).append((t, m))
    assert {k: len(v) for k, v in by_topic.items()} == {
        "/leader/tick": 50,
        "/leader/meta": 1,
        "/follower/tick": 40,
        "/follower/meta": 1,
    }
    ticks = by_topic["/leader/tick"]
    times = np.array([t for t, _ in ticks])
    assert (np.diff(times) > 0).all() and times[0] == round((1_700_000_000.0 + 0.5) * 1e9)
    assert ticks[3][1]["x0"] == [pytest.approx(0.3), None]  # NaN as null: valid JSON
    assert ticks[10][1]["fresh"] == 0.0 and by_topic["/leader/meta"][0][1]["role"] == "leader"


def test_csv_export_round_trips(tmp_path: Path) -> None:
    rec = write_rec(tmp_path / "follower.rec", "follower")
    r = subprocess.run(
        [*command(), "export", str(tmp_path / "follower.rec"), "--to", "csv", "--out", str(tmp_path / "csv")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    lines = (tmp_path / "csv" / "follower.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert head[:2] == ["follower.t", "follower.wall"] and head[-1] == "follower.epoch" and len(lines) == 51
    row = dict(zip(head, lines[4].split(","), strict=True))
    assert row["follower.x0[1]"] == "" and float(row["follower.x0[0]"]) == rec["x0"][3, 0]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["/nonexistent-run", "--to", "mcap", "--out", "x.mcap"], "/nonexistent-run"),
        (["{run}", "--to", "mcap", "--out", "{tmp}/plain"], "FILE.mcap"),
        (["{old}", "--to", "mcap", "--out", "{tmp}/o.mcap"], "meta.clock"),
        (["{run}", "--to", "parquet", "--out", "{tmp}/o"], "--to"),
    ],
)
def test_bad_export_input_exits_2_naming_the_problem(tmp_path: Path, args: list[str], needle: str) -> None:
    run = tmp_path / "run"
    run.mkdir()
    write_rec(run / "leader.rec", "leader")
    old = tmp_path / "old"
    old.mkdir()
    write_rec(old / "leader.rec", "leader", clock=False)
    argv = [a.format(run=run, tmp=tmp_path, old=old) for a in args]
    r = subprocess.run([*command(), "export", *argv], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not list(tmp_path.glob("*.mcap*"))  # nothing half-written


@pytest.mark.live
def test_a_live_run_exports_one_message_per_tick_with_epoch_times(tmp_path: Path) -> None:
    from .test_live import pair

    L, F = pair(tmp_path, 2.0, session="exp")
    out = tmp_path / "live.mcap"
    r = subprocess.run(
        [*command(), "export", str(tmp_path), "--to", "mcap", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    _, msgs = read_mcap(out)
    lt = np.array([t for topic, t, _ in msgs if topic == "/leader/tick"])
    ft = np.array([t for topic, t, _ in msgs if topic == "/follower/tick"])
    assert len(lt) == len(L["t"]) == 2000 and len(ft) == len(F["t"]) == 1600
    assert (np.diff(lt) > 0).all() and (np.diff(ft) > 0).all()
    # Epoch times on one machine: the two sides ran over the same two seconds.
    assert abs(lt[0] - ft[0]) < 1e9 and abs(lt[-1] - ft[-1]) < 1e9
    assert abs(lt[0] * 1e-9 - load(tmp_path / "leader.rec")["meta"]["clock"]["epoch_s"]) < 30
