"""Network faults through the real leader, follower and proxy (issue 7): at every tick
the invariants hold and the commands stay within the device limits; a connectivity loss
puts both sides in their safe state within the timeout; teleoperation resumes by itself."""

from __future__ import annotations

from pathlib import Path

import pytest

from teleop.reliability import FAULTS, LIMITS, fault_config, run_fault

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
            assert side["safe_s"] is not None and side["safe_s"] <= TIMEOUT + 0.03, r
