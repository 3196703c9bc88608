"""The MuJoCo arm in the dashboard, in a real headless Chromium against a real leader and
an arm follower over Zenoh: the page draws the arm at least 300 px tall at both window
sizes, and its pose on the page is the one the follower's recorded joint angles give."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from tbps_teleop.core.arm import ArmParams, load_model
from tbps_teleop.dashboard.scene import FOLLOWER_ORIGIN

from .live import free_port, poll, rows, start, stop
from .test_dashboard import CHROMIUM, browser, open_page  # noqa: F401 (the browser fixture)

pytestmark = [
    pytest.mark.live,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian chromium (.ci/run installs it)"),
]
#: The page reads the scene's three.js objects: the tool tip's pose as the page holds it
#: (the dashboard's frame, m) and every arm node's centre projected to the canvas (px).
TIP = "/arm/geom{}"
READ = """(name) => {
  const m = window.__viserMutable;
  const ref = m && m.nodeRefFromName[name];
  const arm = m && m.nodeRefFromName['/arm'];
  if (!ref || !arm || !m.camera) return null;
  let mesh = null;
  arm.traverse(o => { if (!mesh && o.geometry) mesh = o; });
  if (!mesh) return null;
  mesh.geometry.computeBoundingBox();
  const box = new mesh.geometry.boundingBox.constructor();
  for (const [n, o] of Object.entries(m.nodeRefFromName)) {  // the arm's links, not its scene
    if (n.startsWith('/arm/geom') && o && ![%s].includes(n)) box.expandByObject(o);
  }
  const ys = [];
  for (const x of [box.min.x, box.max.x])
    for (const y of [box.min.y, box.max.y])
      for (const z of [box.min.z, box.max.z]) {
        const v = new ref.position.constructor(x, y, z);
        v.project(m.camera);
        ys.push(v.y);
      }
  const r = m.canvas.getBoundingClientRect();
  const p = ref.position;
  return {tip: [p.x, p.y, p.z], height_px: (Math.max(...ys) - Math.min(...ys)) / 2 * r.height};
}"""


def arm_on_page(page: Any, script: str, name: str, timeout: float = 90.0) -> dict[str, Any] | None:
    """The page's reading of the arm once it is drawn at least 300 px tall (the camera and
    poses arrive after the page opens), or its last reading at the deadline."""
    deadline = time.monotonic() + timeout
    got = None
    while time.monotonic() < deadline:
        got = page.evaluate(script, name)
        if got and got["height_px"] >= 300:
            return got
        page.wait_for_timeout(200)
    return got


def test_the_page_draws_the_arm_as_the_follower_recorded_it(tmp_path: Path, browser: Any) -> None:  # noqa: F811
    name = f"arm{os.getpid()}"
    pl, pf = free_port(), free_port()
    eps = [f"tcp/127.0.0.1:{p}" for p in (pl, pf)]
    # The page is what is tested, not the loops: 250 Hz and normal scheduling (see test_dashboard).
    sets = ["--set", "live.realtime='off'", "--set", "leader.period=0.004", "--set", "follower.period=0.004"]
    s = ["--session", name, "--config", "arm-wall", *sets, "--link", "direct"]
    frec = tmp_path / "follower.rec"
    procs = [
        start("leader", "--listen", eps[0], *s),
        start("follower", "--listen", eps[1], "--connect", eps[0], *s, "--record", str(frec)),
    ]
    try:
        port = free_port()
        conn = [a for ep in eps for a in ("--connect", ep)]
        procs.append(start("dashboard", "--session", name, "--port", str(port), *conn))
        poll(lambda: (r := rows(frec)) is not None and r["fresh"][-100:].all(), 60, "teleoperation")
        model = load_model(ArmParams())
        tip = model.geom("tip").id
        page = open_page(browser, f"http://127.0.0.1:{port}/")
        scene = ",".join(f"'{TIP.format(model.geom(g).id)}'" for g in ("wall", "block"))
        seen = []
        for viewport in ({"width": 1600, "height": 1000}, {"width": 1280, "height": 800}):
            page.set_viewport_size(viewport)
            for _ in range(4):
                got = arm_on_page(page, READ % scene, TIP.format(tip))
                assert got is not None, f"{viewport}: no arm on the page"
                assert got["height_px"] >= 300, f"{viewport}: the arm is {got['height_px']:.0f} px tall"
                seen.append(np.array(got["tip"]))
                page.wait_for_timeout(1500)
        rec = rows(frec)
        assert rec is not None and "arm_q" in rec
        data = mujoco.MjData(model)
        drawn_from = []
        for q in rec["arm_q"]:  # the tip where each recorded tick put it, in the dashboard's frame
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            drawn_from.append(FOLLOWER_ORIGIN + data.geom_xpos[tip])
        recorded = np.array(drawn_from)
        for p in seen:  # every pose the page showed is one the follower recorded
            assert np.linalg.norm(recorded - p, axis=1).min() < 1e-6, p
        span = np.ptp(np.array(seen)[:, 0])
        assert span > 0.005, f"the arm on the page moved {span * 1e3:.1f} mm along x"  # it follows the leader
    finally:
        for p in reversed(procs):
            stop(p)
