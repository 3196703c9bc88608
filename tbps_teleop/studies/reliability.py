"""Network faults through the real processes, and what the recordings say about them.

Each fault of :data:`FAULTS` is a study scenario (:mod:`tbps_teleop.studies.study`) with a fault
window ``[start, end)`` in proxy time. :func:`analyse` reads the leader and follower
recordings and the proxy's decision log (whose header gives the proxy clock's zero on
the machine's monotonic clock, the clock the recordings' ``wall`` column uses) and
reports, per side:

* ``safe_s``: from the fault start to the first tick in the safe state (no fresh packet
  for ``live.timeout``), ``None`` if the side never went there; it includes how late the
  proxy and the side ran on a loaded machine;
* ``held_before_safe_s``: at the last fresh tick before that, how long the packet held
  had been held (from the tick that first held it), s: below ``live.timeout`` whatever
  the load, as the freshness rule demands;
* ``resume_s``: from the fault end to the first tick from which the side stays fresh
  (leader: and its feedback gain back at 1) for :data:`RESUME_HOLD` s, ``None`` if it
  never resumed; ``stale_after_resume`` counts the stale ticks after that hold (a host
  stall late in the run shows there, not as a failed resume);
* the smallest stabilizer margin over all ticks, J, and the largest rendered force /
  commanded velocity, against the configured device limits;
* whether the follower commanded zero velocity at every tick of its safe state.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.core.config import live_defaults
from tbps_teleop.runtime.recording import load as load_recording
from tbps_teleop.studies.events import RESUME_HOLD, first_time, resumed_from
from tbps_teleop.studies.study import StudyScenario, load_scenario, run_one

#: Base one-way delay of every fault scenario, s.
BASE_DELAY = 0.02
LIMITS = live_defaults()["stabilizer"]["options"]


def _both(update: dict[str, Any]) -> dict[str, Any]:
    return {"l2f": update, "f2l": update}


@dataclass(frozen=True)
class Fault:
    """A network fault: the proxy timeline and the window it is active, s (proxy time)."""

    name: str
    duration: float
    events: tuple[dict[str, Any], ...]
    window: tuple[float, float]
    base_delay: float = BASE_DELAY
    outage: tuple[float, float] | None = None

    @property
    def recovery_from(self) -> float:
        """Proxy time from which the link is expected to work again, s."""
        return self.outage[1] if self.outage is not None else self.window[1]

    def scenario(self) -> StudyScenario:
        """As a validated study scenario (through the same checks as a file)."""
        import tempfile

        import yaml

        data = {
            "duration": self.duration,
            "netem": _both({"delay": {"kind": "constant", "base": self.base_delay}}),
            "events": list(self.events),
        }
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / f"{self.name.replace(' ', '-')}.yaml"
            p.write_text(yaml.safe_dump(data))
            return load_scenario(p)


def _blackout(seconds: float, start: float = 2.0) -> Fault:
    return Fault(
        f"blackout {seconds:g} s",
        start + seconds + 3.0,
        ({"at": start, "blackout": {"duration": seconds, "direction": "both"}},),
        (start, start + seconds),
        outage=(start, start + seconds),
    )


def _span(name: str, update: dict[str, Any], undo: dict[str, Any], start: float = 2.0, end: float = 5.0) -> Fault:
    return Fault(name, end + 2.5, ({"at": start, "set": _both(update)}, {"at": end, "set": _both(undo)}), (start, end))


#: The fault scenarios, each a few seconds long.
FAULTS: tuple[Fault, ...] = (
    _blackout(0.1),
    _blackout(1.0),
    _blackout(10.0),
    _span("random loss 50 %", {"loss": {"kind": "bernoulli", "p": 0.5}}, {"loss": {"kind": "none"}}),
    _span(
        "Gilbert–Elliott bursts",
        {"loss": {"kind": "gilbert_elliott", "p": 0.05, "r": 0.1, "loss_bad": 1.0, "loss_good": 0.0}},
        {"loss": {"kind": "none"}},
    ),
    _span(
        "reordering",
        {"order": "timestamp", "delay": {"jitter": {"dist": "uniform", "scale": 0.015}}},
        {"order": "fifo", "delay": {"jitter": {"dist": "none"}}},
    ),
    _span("duplication 50 %", {"duplicate": 0.5}, {"duplicate": 0.0}),
    Fault(
        "delay step 0 → 500 ms → 0",
        7.5,
        ({"at": 2.0, "set": _both({"delay": {"base": 0.5}})}, {"at": 4.5, "set": _both({"delay": {"base": 0.0}})}),
        (2.0, 4.5),
        base_delay=0.0,
        outage=(2.0, 2.5),  # nothing arrives until the first packet sent under 500 ms
    ),
)


def _up_at_end(t: np.ndarray, fresh: np.ndarray, span: float = 1.0) -> bool:
    """Whether the side is fresh at ≥ 90 % of its ticks in the last ``span`` s: up at the
    end, a single host stall (every process late at once, a few ticks stale) aside."""
    last = t >= t[-1] - span
    return bool(fresh[last].mean() >= 0.9)


def _held_before(t: np.ndarray, seq: np.ndarray, at: float) -> float | None:
    """At the tick before the one at ``at``, time since the packet held was first held, s."""
    i = int(np.searchsorted(t, at))
    if i < 1:
        return None
    first = np.flatnonzero(np.diff(seq[:i], prepend=math.nan) != 0)  # ticks holding a new packet
    return float(t[i - 1] - t[first[-1]]) if first.size and seq[first[-1]] >= 0 else None


def analyse(files: dict[str, Path], fault: Fault) -> dict[str, Any]:
    """Times to safe state and to resume, margins and bounds of one fault run."""
    header = json.loads(Path(files["log"]).read_text().splitlines()[0])
    zero = float(header["start_monotonic"])
    t_on, t_off = zero + fault.window[0], zero + fault.window[1]
    t_back = zero + fault.recovery_from
    recs = {side: load_recording(files[side]) for side in ("leader", "follower")}
    t_end = min(recs["leader"]["wall"][-1], recs["follower"]["wall"][-1])  # while both ran
    out: dict[str, Any] = {"fault": fault.name, "outage": fault.outage is not None}
    for side, r0 in recs.items():
        keep = r0["wall"] <= t_end
        r = {k: v[keep] for k, v in r0.items() if isinstance(v, np.ndarray) and len(v) == len(keep)}
        t, fresh = r["wall"], r["fresh"] > 0.5
        safe_at = first_time(t, ~fresh, t_on)
        ok = fresh & (r["gain"] >= 1.0) if side == "leader" else fresh
        back = resumed_from(t, ok, t_back)
        cmd = r["f0"] if side == "leader" else r["v3"]
        out[side] = {
            "safe_s": None if safe_at is None or safe_at > t_off + 1.0 else safe_at - t_on,
            "held_before_safe_s": None if safe_at is None else _held_before(t, r["rx_seq"], safe_at),
            "resume_s": None if back is None else max(0.0, back - t_back),
            "min_margin_j": float(np.nanmin(r["margin"])) if np.isfinite(r["margin"]).any() else math.nan,
            "max_abs_command": float(np.abs(cmd).max()),
            "fresh_at_end": _up_at_end(t, fresh),
            "stale_ticks": int((~fresh).sum()),
            "stale_after_resume": int((~fresh & (t >= (back if back is not None else t[-1]) + RESUME_HOLD)).sum()),
        }
        if side == "follower":
            out[side]["zero_velocity_when_safe"] = bool(np.all(r["v3"][~fresh & (t > t[0] + 1.0)] == 0.0))
    return out


def run_fault(fault: Fault, workdir: Path, stabilizer: str = "tbps2") -> dict[str, Any]:
    """Run one fault through the real processes and analyse it."""
    files = run_one(fault.scenario(), stabilizer, 0, workdir, log=True)
    return analyse(files, fault)


def run_kill(victim: str, workdir: Path, kill_at: float = 2.5, down: float = 1.0, total: float = 7.0) -> dict[str, Any]:
    """SIGKILL ``victim`` (leader, follower or netem) mid-run, restart it ``down`` s later.

    Returns, for each surviving side, the time from the kill to its safe state and from
    the restart to resumed teleoperation; for the victim, how much of its recording the
    kill lost (time from its last recorded tick to the kill, bounded by
    ``live.flush_interval``) and whether the truncated recording loads.
    """
    import os
    import signal
    import subprocess
    import time

    from tbps_teleop.core.config import write_yaml
    from tbps_teleop.runtime.launch import free_port, terminate
    from tbps_teleop.runtime.launch import spawn as launch

    workdir.mkdir(parents=True, exist_ok=True)
    cfg = json.loads(json.dumps(fault_config()))
    write_yaml(workdir / "config.yaml", cfg)
    write_yaml(
        workdir / "netem.yaml",
        {
            "l2f": {"delay": {"kind": "constant", "base": BASE_DELAY}},
            "f2l": {"delay": {"kind": "constant", "base": BASE_DELAY}},
        },
    )
    pl, pf = free_port(), free_port()
    s = ["--session", f"kill-{os.getpid()}-{victim}"]
    args = {
        "netem": [
            "netem",
            *s,
            "--connect",
            f"tcp/127.0.0.1:{pl}",
            "--connect",
            f"tcp/127.0.0.1:{pf}",
            "--config",
            str(workdir / "netem.yaml"),
            "--quiet",
        ],
        "follower": [
            "follower",
            *s,
            "--listen",
            f"tcp/127.0.0.1:{pf}",
            "--connect",
            f"tcp/127.0.0.1:{pl}",
            "--config",
            str(workdir / "config.yaml"),
            "--link",
            "proxy",
            "--quiet",
        ],
        "leader": [
            "leader",
            *s,
            "--listen",
            f"tcp/127.0.0.1:{pl}",
            "--config",
            str(workdir / "config.yaml"),
            "--link",
            "proxy",
            "--quiet",
        ],
    }
    recs = {n: workdir / f"{n}.rec" for n in ("leader", "follower")}
    for p in [*recs.values(), workdir / "leader-2.rec", workdir / "follower-2.rec"]:
        p.unlink(missing_ok=True)

    def spawn(name: str, second: bool = False) -> subprocess.Popen[bytes]:
        extra = []
        if name in recs:
            extra = ["--record", str(workdir / f"{name}-2.rec") if second else str(recs[name])]
        return launch([*args[name], *extra], log=workdir / f"{name}{'-2' if second else ''}.log")

    procs = {n: spawn(n) for n in ("netem", "follower", "leader")}
    t0 = time.monotonic()
    try:
        time.sleep(max(0.0, kill_at - (time.monotonic() - t0)))
        procs[victim].send_signal(signal.SIGKILL)
        procs[victim].wait()
        t_kill = time.monotonic()
        time.sleep(down)
        procs[victim] = spawn(victim, second=True)
        t_restart = time.monotonic()
        time.sleep(max(0.0, total - (time.monotonic() - t0)))
    finally:
        terminate(procs.values(), timeout=20)
    out: dict[str, Any] = {"fault": f"kill -9 {victim}, restart after {down:g} s"}
    for side in ("leader", "follower"):
        if side == victim:
            first = load_recording(recs[side])
            out[side] = {
                "killed": True,
                "recording_loads": len(first["t"]) > 0,
                "lost_s": t_kill - float(first["wall"][-1]),
                "min_margin_j": float(np.nanmin(first["margin"])),
            }
            continue
        r = load_recording(recs[side])
        t, fresh = r["wall"], r["fresh"] > 0.5
        ok = fresh & (r["gain"] >= 1.0) if side == "leader" else fresh
        safe_at = first_time(t, ~fresh, t_kill)
        back = resumed_from(t, ok, t_restart)
        cmd = r["f0"] if side == "leader" else r["v3"]
        out[side] = {
            "safe_s": None if safe_at is None else safe_at - t_kill,
            "resume_s": None if back is None else back - t_restart,
            "min_margin_j": float(np.nanmin(r["margin"])),
            "max_abs_command": float(np.abs(cmd).max()),
            "fresh_at_end": _up_at_end(t, fresh),
        }
    return out


def fault_config() -> dict[str, Any]:
    """Leader/follower configuration of the fault runs: the live defaults."""
    from tbps_teleop.core import config as cfgmod

    return cfgmod.to_dict(cfgmod.from_dict(live_defaults()))
