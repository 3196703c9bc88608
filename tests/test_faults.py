"""Network faults through the real leader, follower and proxy: at every tick
the invariants hold and the commands stay within the device limits; a connectivity loss
puts both sides in their safe state within the timeout; teleoperation resumes by itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tbps_teleop.studies.reliability import FAULTS, LIMITS, fault_config, run_fault

TIMEOUT = fault_config()["live"]["timeout"]


@pytest.mark.live
@pytest.mark.parametrize("fault", FAULTS, ids=[f.name for f in FAULTS])
def test_fault_keeps_invariants_bounds_safe_state_and_resumes(fault, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    r = run_fault(fault, tmp_path)
    lead, fol = r["leader"], r["follower"]
    for side in (lead, fol):
        assert side["min_margin_j"] >= -1e-9, r
        assert side["fresh_at_end"], r  # resumed by itself
        assert side["resume_s"] is not None and side["resume_s"] < 0.25, r
    assert lead["max_abs_command"] <= LIMITS["f_max"] and fol["max_abs_command"] <= LIMITS["v_max"]
    assert fol["zero_velocity_when_safe"], r
    if fault.outage is not None and fault.outage[1] - fault.outage[0] > TIMEOUT + 0.02:
        for side in (lead, fol):  # the gap is longer than the timeout: safe state, in time
            # At the last fresh tick the packet was younger than the timeout (whatever
            # the machine's load); the safe state follows the next tick, and end to end
            # (proxy and side both late on a loaded machine) well within the fault.
            assert side["held_before_safe_s"] is not None and side["held_before_safe_s"] <= TIMEOUT, r
            assert side["safe_s"] is not None and side["safe_s"] <= TIMEOUT + 0.25, r


@pytest.mark.live
def test_sigkill_leaves_a_recording_that_loads_up_to_its_last_flush(tmp_path: Path) -> None:
    import time

    from tbps_teleop.runtime.recording import load

    from .live import free_port, poll, rows, start

    rec = tmp_path / "l.rec"
    p = start("leader", "--listen", f"tcp/127.0.0.1:{free_port()}", "--record", str(rec), "--session", "kill9")
    poll(lambda: (r := rows(rec)) is not None and len(r["t"]) > 1500, 30, "1.5 s recorded")
    t_kill = time.monotonic()
    p.kill()
    p.wait()
    r = load(rec)  # the truncated tail (a partial row or block) is ignored, the rest loads
    flush = fault_config()["live"]["flush_interval"]
    assert t_kill - r["wall"][-1] <= flush + 0.1  # lost at most one flush interval
    assert np.all(np.diff(r["t"]) > 0) and np.isfinite(r["margin"]).all()
