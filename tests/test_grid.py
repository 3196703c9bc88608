"""``teleop grid`` and ``teleop experiment`` end to end, as processes: files, figures,
statistics against scipy on the same arrays, determinism, bad input."""

from __future__ import annotations

import json
import struct
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from tbps_teleop.core.metrics import METRICS
from tbps_teleop.runtime.launch import command
from tbps_teleop.studies import report
from tbps_teleop.studies.grid import STABILIZERS

N, DURATION = 3, 5.0


def teleop(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("grid") / "out"
    r = teleop("grid", "--n", str(N), "--duration", str(DURATION), "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "claim 1:" in r.stdout and "trials in" in r.stdout
    return out


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


def test_results_json_has_every_trial_with_its_grid_point_and_metrics(study: Path) -> None:
    data = json.loads((study / "results.json").read_text())
    trials = data["trials"]
    assert len(trials) == 2 * len(STABILIZERS) * N * N
    assert data["args"]["n"] == N and data["args"]["duration_s"] == DURATION
    for env, (lo, hi) in (("resistive", (0.0, 90.0)), ("assistive", (-90.0, 0.0))):
        rows = [t for t in trials if t["env"] == env and t["stabilizer"] == "tbps2"]
        assert sorted({r["be_ns_per_m"] for r in rows}) == pytest.approx(list(np.linspace(lo, hi, N)))
        assert sorted({r["delay_s"] for r in rows}) == pytest.approx(list(np.linspace(0.0, 0.3, N)))
    for t in trials:
        assert set(METRICS) <= set(t)
        assert t["spearman_v"] is None or -1.0 <= t["spearman_v"] <= 1.0


def test_arrays_match_results_json(study: Path) -> None:
    data = json.loads((study / "results.json").read_text())
    arr = np.load(study / "arrays.npz")
    for t in data["trials"]:
        grid = arr[f"{t['env']}/{t['stabilizer']}/drift_mean_m"]
        assert grid.shape == (N, N)
        want = np.nan if t["drift_mean_m"] is None else t["drift_mean_m"]
        assert grid[t["i_delay"], t["i_be"]] == pytest.approx(want, nan_ok=True)
    # Showcase series are kept for every stabilizer.
    show = np.load(study / "showcases.npz")
    assert show["case/tbps2/leader.x0"].shape == (round(DURATION / 0.001), 1)
    assert show["impulse/tdpa-cf/follower.v3"].shape == (round(DURATION / 0.001), 1)
    assert np.isfinite(show["impulse/tbps2/follower.x3"]).all()


def test_report_statistics_agree_with_scipy_on_the_same_arrays(study: Path) -> None:
    arr = np.load(study / "arrays.npz")
    md = (study / "report.md").read_text()
    for env in ("resistive", "assistive"):
        tb = arr[f"{env}/tbps2/spearman_f"]
        q1, q2, q3 = np.percentile(tb[np.isfinite(tb)], [25, 50, 75])
        s = report.summary(tb)
        assert (s.median, s.q1, s.q3) == pytest.approx((q2, q1, q3))
        for other in ("tdpa", "tdpa-eng"):
            o = arr[f"{env}/{other}/spearman_f"]
            ok = np.isfinite(tb) & np.isfinite(o)
            want = stats.wilcoxon(tb[ok], o[ok]).pvalue
            got = report.wilcoxon_p(tb, o)
            assert got is not None and got[0] == pytest.approx(want) and got[1] == ok.sum()
            assert f"p = {want:.2g}, Holm " in md  # raw and adjusted p side by side
        v = arr[f"{env}/tdpa/spearman_f"].ravel()
        gof = stats.goodness_of_fit(stats.norm, v, statistic="ks", random_state=0)
        got_ks = report.lilliefors(v)
        assert got_ks is not None and got_ks[0] == pytest.approx(gof.statistic)
        assert abs(got_ks[1] - gof.pvalue) < 0.02 + 0.1 * gof.pvalue  # two Monte-Carlo estimates of one p
        assert f"D = {gof.statistic:.3f}, p {'≤' if got_ks[1] <= 1e-4 else '='} {got_ks[1]:.2g}, Holm " in md
    assert md.count("\n| 1 |") == 1 and "| 5 |" in md
    for status in ("holds", "partly holds", "does not hold", "not evaluated"):
        md = md.replace(f"**{status}**", "")
    assert "**" not in md.split("## Resistive")[0]  # every claim got one of the four statuses


def test_figures_are_written_as_png_and_svg_of_sensible_size(study: Path) -> None:
    figs = study / "figures"
    stems = ["case", "impulse"]
    for env in ("resistive", "assistive"):
        stems += [f"side_{env}", f"box_{env}"] + [f"surface_{env}_{m}" for m in report.REPORT_METRICS]
    for stem in stems:
        w, h = png_size(figs / f"{stem}.png")
        assert 600 <= w <= 4000 and 250 <= h <= 3000, (stem, w, h)
        assert (figs / f"{stem}.png").stat().st_size > 20_000, stem  # not a blank canvas
        root = ET.parse(figs / f"{stem}.svg").getroot()
        assert root.tag.endswith("svg") and len(list(root.iter())) > 100, stem
    assert not list(figs.glob("*.part*"))


def test_rerun_with_other_worker_count_gives_identical_results_json(tmp_path: Path) -> None:
    args = ["grid", "--n", "2", "--duration", "1", "--stabilizers", "tbps2,tdpa-cf,tdpa", "--no-figures"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert teleop(*args, "--workers", "2", "--out", str(a)).returncode == 0
    assert teleop(*args, "--workers", "1", "--out", str(b)).returncode == 0
    assert (a / "results.json").read_bytes() == (b / "results.json").read_bytes()
    assert (a / "report.md").read_bytes() == (b / "report.md").read_bytes()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "lunar"], "--env: unknown environment 'lunar'"),
        (["--stabilizers", "tbps2,tdpa-xx"], "unknown stabilizer 'tdpa-xx'"),
        (["--be-min", "-5"], "--be-min/--be-max need exactly one --env"),
        (["--env", "resistive", "--be-min", "50", "--be-max", "10"], "need min <= max"),
        (["--n", "1"], "--n must be >= 2"),
        (["--set", "leader.period=-1"], "leader.period"),
        (["--workers", "0"], "--workers must be >= 1"),
    ],
)
def test_bad_arguments_exit_2_naming_the_problem_and_write_nothing(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out = tmp_path / "out"
    r = teleop("grid", *args, "--out", str(out))
    assert r.returncode == 2
    assert message in r.stderr
    assert not out.exists()


def test_out_that_is_a_file_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("keep me")
    r = teleop("grid", "--n", "2", "--duration", "0.1", "--out", str(f))
    assert r.returncode == 2 and "not a directory" in r.stderr
    assert f.read_text() == "keep me"


def test_experiment_writes_per_axis_results_and_tbps2_drifts_less(tmp_path: Path) -> None:
    r = teleop("experiment", "--set", "duration=6", "--set", "leader.force.segment=1.0", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "experiment.json").read_text())
    assert data["config"]["dof"] == 6 and data["config"]["leader"]["xi"] == 6.8
    assert data["config"]["channel"]["l2f"]["delay"]["kind"] == "sine"
    tb, cf = data["stabilizers"]["tbps2"], data["stabilizers"]["tdpa-cf"]
    assert [a["axis"] for a in tb["axes"]] == ["X", "Y", "Z", "rot X", "rot Y", "rot Z"]
    for a in range(5):  # every moving axis
        assert tb["axes"][a]["drift_mean_m"] < cf["axes"][a]["drift_mean_m"]
    md = (tmp_path / "experiment.md").read_text()
    assert md.count("| `tbps2` |") == 6
    for kind in ("tracking", "drift"):
        w, h = png_size(tmp_path / f"experiment_{kind}.png")
        assert w > 600 and h > 600
    bad = teleop("experiment", "--stabilizers", "tbps3", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "unknown stabilizer 'tbps3'" in bad.stderr


def test_report_rerenders_the_same_report_from_the_files(study: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("results.json", "arrays.npz", "showcases.npz"):
        (copy / name).write_bytes((study / name).read_bytes())
    r = teleop("report", str(copy), "--no-figures")
    assert r.returncode == 0, r.stderr
    assert (copy / "report.md").read_text() == (study / "report.md").read_text()
    (copy / "results.json").write_text('{"format": "something else"}')
    bad = teleop("report", str(copy))
    assert bad.returncode == 2 and "results.json: not a tbps-teleop results.json" in bad.stderr
