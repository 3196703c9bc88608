"""The dashboard in a real headless Chromium (Playwright, Debian's /usr/bin/chromium),
against the real leader, follower and netem proxy over Zenoh on loopback."""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from tbps_teleop.runtime.auth import Authenticator, seal_request
from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.link import zenoh_config

from .conftest import ROOT
from .live import finish, free_port, poll, rows, start, stop

CHROMIUM = "/usr/bin/chromium"
pytestmark = [
    pytest.mark.live,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian chromium (.ci/run installs it)"),
]
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
UPLOTS = "() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(v => v.chart)"


class Session:
    """leader + follower + netem + dashboard(s) of one session."""

    def __init__(self, tmp: Path, name: str) -> None:
        self.name = name
        self.z: zenoh.Session | None = None
        pl, pf, pn = free_port(), free_port(), free_port()
        self.eps = [f"tcp/127.0.0.1:{p}" for p in (pl, pf, pn)]
        # These tests read the page, not the loops' timing: normal scheduling and 250/200 Hz
        # loops. On two cores three 1 kHz processes (SCHED_FIFO or not) take most of the CPU
        # and the software-rendered page falls behind the telemetry it is sent.
        s = ["--session", name]
        rt = ["--set", "live.realtime='off'", "--set", "leader.period=0.004", "--set", "follower.period=0.005"]
        self.lrec = tmp / "leader.rec"
        self.procs = [
            start("leader", "--listen", self.eps[0], *s, *rt, "--link", "proxy", "--record", str(self.lrec)),
            start("follower", "--listen", self.eps[1], "--connect", self.eps[0], *s, *rt, "--link", "proxy"),
            start("netem", "--listen", self.eps[2], "--connect", self.eps[0], "--connect", self.eps[1], *s,
                  "--realtime", "off"),
        ]  # fmt: skip

    def dashboard(self, *extra: str) -> str:
        port = free_port()
        conn = [a for ep in self.eps for a in ("--connect", ep)]
        self.procs.append(start("dashboard", "--session", self.name, "--port", str(port), *conn, *extra))
        return f"http://127.0.0.1:{port}/"

    def netem(self, update: dict[str, Any] | None = None) -> dict[str, Any]:
        """The proxy's settings and statistics, from its queryable (after ``update``)."""
        if self.z is None:
            self.z = zenoh.open(zenoh_config((), self.eps))
        for _ in range(50):
            req = seal_request(Authenticator(self.name), "netem", {"update": update} if update else {})
            for reply in self.z.get(f"teleop/{self.name}/netem/config", payload=req, timeout=10.0):
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_bytes())
            time.sleep(0.1)
        raise AssertionError("no netem reply")

    def close(self) -> None:
        if self.z is not None:
            self.z.close()
        for p in reversed(self.procs):
            stop(p)


#: A shared session and the URL of its dashboard.
Viewed = tuple[Session, str]


def running(tmp: Path, name: str) -> Iterator[Session]:
    s = Session(tmp, name)
    try:
        poll(lambda: (r := rows(s.lrec)) is not None and r["fresh"][-300:].all(), 60, "teleoperation")
        yield s
    finally:
        s.close()


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Session]:
    """A session of its own, for a test that changes the proxy or the hand."""
    yield from running(tmp_path, f"dash{os.getpid()}")


@pytest.fixture(scope="class")
def viewed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewed]:
    """One session and its dashboard's URL, shared by the tests that only read the page
    (each opens a page of its own)."""
    for s in running(tmp_path_factory.mktemp("viewed"), f"view{os.getpid()}"):
        yield s, s.dashboard()


@pytest.fixture
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


def open_page(browser: Any, url: str, viewport: dict[str, int] | None = None) -> Any:
    page = browser.new_page(viewport=viewport or {"width": 1600, "height": 1000}, accept_downloads=True)
    page.set_default_timeout(90_000)  # software WebGL on 2 shared cores makes every action slow
    deadline = time.monotonic() + 90
    while True:  # the dashboard process may still be starting its server
        try:
            page.goto(url)
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)
    page.wait_for_function(f"() => ({UPLOTS})().length >= 3")  # the first tab's plots (the 90 s default)
    return page


def show_tab(page: Any, tab: str) -> None:
    """Open the plots panel's tab ``tab`` (its plots mount when shown)."""
    from tbps_teleop.dashboard.plots import TABS

    page.get_by_role("tab", name=tab, exact=True).first.click(force=True)
    first = next(iter(TABS[tab]))
    poll(lambda: plot(page, first) is not None, 60, f"tab {tab}")


def plot(page: Any, title: str) -> dict[str, Any]:
    """Data of the plot titled ``title``: {"x": [...], "series": {label: [...]}}."""
    return page.evaluate(
        f"""(title) => {{
            const c = ({UPLOTS})().find(c => c.root.textContent.startsWith(title));
            if (!c) return null;
            const out = {{x: Array.from(c.data[0]), series: {{}}}};
            c.series.slice(1).forEach((s, i) => out.series[s.label] = Array.from(c.data[i + 1]));
            return out;
        }}""",
        title,
    )


def press(page: Any, name: str) -> None:
    """Activate the button ``name`` from the keyboard (focus, Enter), as a user can;
    the 3D canvas layer may sit above the panel for pointer events in headless mode."""
    btn = page.get_by_role("button", name=name)
    btn.focus()
    page.keyboard.press("Enter")


def field(page: Any, label: str) -> Any:
    """The visible input in the row of the control labelled ``label``."""
    row = f"//label[normalize-space()='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
    return page.locator(f"xpath={row}//input[not(@type='hidden')]").first


def set_number(page: Any, label: str, value: float) -> None:
    """Type ``value`` into the number box of the slider labelled ``label``."""
    field(page, label).fill(str(value))  # the number box sends its value on input


def x_views(page: Any) -> list[dict[str, Any]]:
    """Per visible plot: its x scale (``min``, ``max``, s) and its data's x extent (``lo``, ``hi``)."""
    return page.evaluate(
        f"""() => ({UPLOTS})().filter(c => c.root.offsetParent !== null && c.data[0].length > 1).map(c => ({{
            title: c.root.textContent.slice(0, 30), min: c.scales.x.min, max: c.scales.x.max,
            lo: c.data[0][0], hi: c.data[0][c.data[0].length - 1]}}))"""
    )


def visible_box(page: Any, title: str) -> dict[str, float] | None:
    """The on-screen box of the plot titled ``title`` (px), if it is drawn and visible."""
    return page.evaluate(
        f"""(title) => {{
            const c = ({UPLOTS})().find(c => c.root.textContent.startsWith(title));
            if (!c) return null;
            const r = c.root.getBoundingClientRect();
            if (r.width === 0 || r.height === 0 || c.root.offsetParent === null) return null;
            return {{x: r.x, y: r.y, w: r.width, h: r.height}};
        }}""",
        title,
    )


class TestPagesOfOneSession:
    """Pages opened one after the other on one session and its dashboard (the last test
    changes the dashboard's window); the session stops when the class ends."""

    def test_page_connects_and_plots_receive_new_data(self, viewed: Viewed, browser: Any) -> None:
        page = open_page(browser, viewed[1])
        show_tab(page, "Energy & force")
        title = "Leader energies over the window"
        first = poll(lambda: (p := plot(page, title)) and len(p["x"]) > 50 and p, 60, "leader energies")
        later = poll(
            lambda: (p := plot(page, title)) and p["series"]["Ê_hand"] != first["series"]["Ê_hand"] and p,
            60,
            "new samples",
        )
        hand = np.array(later["series"]["Ê_hand"])
        # What flowed in the window: from 0 at its start (the first drawn point is at most one
        # decimation step, 50 ms, later), never decreasing.
        assert 0.0 <= hand[0] <= 0.02 * hand[-1] and np.all(np.diff(hand) >= -1e-12)
        show_tab(page, "Motion")
        pos = plot(page, "Position")
        assert np.ptp(np.array(pos["series"]["leader x0"], dtype=float)) > 0.1
        show_tab(page, "Stabilizer")
        margins = plot(page, "Margins")
        assert min(margins["series"]["leader margin"] + margins["series"]["follower margin"]) >= -1e-9
        assert set(margins["series"]["0"]) == {0.0}  # the zero line
        if os.environ.get("TELEOP_SCREENSHOTS"):  # refresh the README's pictures
            page.keyboard.press("Escape")
            time.sleep(2.0)
            show_tab(page, "Stabilizer")
            time.sleep(2.0)
            page.screenshot(path=str(ROOT / "docs" / "dashboard.png"))
            page.get_by_role("tab", name="Status").click(force=True)
            time.sleep(1.0)
            page.screenshot(path=str(ROOT / "docs" / "dashboard-status.png"))

    @pytest.mark.parametrize("size", [(1600, 1000), (1280, 800)], ids=["1600x1000", "1280x800"])
    def test_every_plot_is_visible_and_readable_at_both_window_sizes(
        self, viewed: Viewed, browser: Any, size: tuple[int, int]
    ) -> None:
        """Each tab of the plots panel shows all its plots inside the window, each at least
        400 × 120 px; the tracking plot keeps a millimetre-scale span."""
        from tbps_teleop.dashboard.plots import MIN_SPAN, TABS

        w, h = size
        page = open_page(browser, viewed[1], viewport={"width": w, "height": h})
        poll(lambda: (p := plot(page, "Margins")) and len(p["x"]) > 50, 60, "data")
        for tab, plots in TABS.items():
            show_tab(page, tab)
            for title in plots:

                def laid_out(
                    t: str = title,
                ) -> dict[str, float] | None:  # a freshly mounted plot may be narrow for a frame
                    b = visible_box(page, t)
                    return b if b is not None and b["w"] >= 400 and b["h"] >= 120 else None

                box = poll(laid_out, 60, f"{tab} / {title} drawn at 400 × 120 px or more")
                assert box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["w"] <= w and box["y"] + box["h"] <= h, (
                    title,
                    box,
                )
            if os.environ.get("TELEOP_SCREENSHOTS") and size == (1600, 1000):
                time.sleep(1.0)
                slug = tab.lower().replace(" & ", "-").replace(" ", "-")
                page.screenshot(path=str(ROOT / "docs" / f"dashboard-{slug}.png"))
        show_tab(page, "Motion")  # remounted: its scales follow its data on a later animation frame

        def span() -> float | None:
            if not ((p := plot(page, "Tracking")) and len(p["x"]) > 50):
                return None
            y = page.evaluate(f"""() => {{ const c = ({UPLOTS})().find(c => c.root.textContent.startsWith("Tracking"));
                                          return [c.scales.y.min, c.scales.y.max]; }}""")
            return y[1] - y[0] if y[1] - y[0] >= MIN_SPAN["Tracking (m)"] - 1e-12 else None

        poll(span, 60, "the tracking plot drawn over at least its minimum span")

    def test_csv_download_contains_the_window(self, viewed: Viewed, browser: Any) -> None:
        page = open_page(browser, viewed[1])
        show_tab(page, "Motion")
        poll(lambda: (p := plot(page, "Position")) and len(p["x"]) > 1 and p["x"][0] < -5.0, 60, "5 s of data")
        with page.expect_download() as dl:
            press(page, "Download CSV of the window")
        text = Path(dl.value.path()).read_text()
        lines = text.strip().splitlines()
        header = lines[0].split(",")
        # The names of every flat table (docs/formats.md): per-DoF series carry their axis.
        assert header[0] == "t_s" and "leader.x0[0]" in header and "follower.x3[0]" in header
        assert "leader.margin[0]" in header and "leader.gain" in header and "follower.fresh" in header
        t = np.array([float(x.split(",")[0]) for x in lines[1:]])
        # Every leader sample of the window (100 Hz telemetry), not the plots' decimated points.
        assert len(t) > 450 and t.min() >= -10.0 - 0.05 and t.max() <= 0.0 and t.min() < -4.5

    def test_plots_show_the_window_after_tab_switches_and_a_window_change(self, viewed: Viewed, browser: Any) -> None:
        """A plot updated while its tab was hidden shows the last ``window`` seconds as soon as
        its tab is shown again (its x scale is ``[−window, 0]``, over its data), and the
        window dropdown changes every plot's range (the last of the shared session's tests:
        the window is the dashboard's, not the page's)."""
        from tbps_teleop.dashboard.plots import TABS

        page = open_page(browser, viewed[1])
        poll(lambda: (p := plot(page, "Margins")) and len(p["x"]) > 50, 60, "data")

        def on_window(window: float, n_plots: int) -> list[dict[str, Any]] | None:
            views = x_views(page)
            ok = len(views) == n_plots and all(
                abs(v["min"] + window) < 1e-9 and abs(v["max"]) < 1e-9 and v["lo"] < v["max"] and v["hi"] > v["min"]
                for v in views
            )
            return views if ok else None

        for tab in [*TABS, *TABS]:  # every tab shown twice, each time after the others updated hidden
            show_tab(page, tab)
            poll(lambda t=tab: on_window(10.0, len(TABS[t])), 10, f"{tab}: every plot on [-10 s, 0] over its data")
        field(page, "Window (s)").click(force=True)
        page.get_by_role("option", name="30", exact=True).click(force=True)
        last = list(TABS)[-1]
        poll(lambda: on_window(30.0, len(TABS[last])), 30, "every plot on [-30 s, 0] after the window change")


def test_netem_control_changes_the_proxy_and_the_round_trip_follows(session: Session, browser: Any) -> None:
    jitter = {"dist": "uniform", "scale": 0.002}
    session.netem({"l2f": {"delay": {"base": 0.07, "jitter": jitter}}})
    page = open_page(browser, session.dashboard())
    poll(lambda: page.get_by_text("l2f delay (ms)").count() > 0, 60, "netem controls")
    # The sliders show what the proxy runs, and follow it when it is changed elsewhere.
    poll(lambda: float(field(page, "l2f delay (ms)").input_value()) == 70, 60, "slider at the running delay")
    assert float(field(page, "l2f jitter σ (ms)").input_value()) == 2
    session.netem({"l2f": {"delay": {"base": 0.09}}})
    poll(lambda: float(field(page, "l2f delay (ms)").input_value()) == 90, 60, "slider following the proxy")
    # A slider changes only what it shows: the jitter's distribution stays.
    set_number(page, "l2f delay (ms)", 150)
    set_number(page, "f2l delay (ms)", 150)
    poll(lambda: session.netem()["settings"]["f2l"]["delay"]["base"] == 0.15, 60, "proxy delay changed")
    assert session.netem()["settings"]["l2f"]["delay"]["base"] == 0.15
    assert session.netem()["settings"]["l2f"]["delay"]["jitter"] == {**jitter, "corr": 0.0, "path": None}
    session.netem({"l2f": {"delay": {"jitter": {"dist": "none", "scale": 0.0}}}})
    t_change = time.monotonic()

    def rtt_after() -> float | None:
        r = rows(session.lrec)
        if r is None:
            return None
        late = r["wall"] > t_change + 1.0
        return float(np.nanmedian(r["rtt"][late])) if late.sum() > 300 else None

    rtt = poll(rtt_after, 60, "round trip after the change")
    assert 0.300 <= rtt < 0.300 + 0.015  # one tick of each side (4 ms, 5 ms), transport and processing on top
    show_tab(page, "Network")
    net = poll(
        lambda: (p := plot(page, "Round trip")) and p["series"]["round trip"][-1] > 290 and p,
        60,
        "the page's round-trip plot (ms)",
    )
    assert net["series"]["round trip"][-1] < 320
    delay = poll(
        lambda: (p := plot(page, "One-way delay")) and p["series"]["l2f configured"][-1] == 150 and p,
        60,
        "configured delay (ms)",
    )
    measured = np.array(delay["series"]["l2f measured"][-20:])
    assert abs(float(np.median(measured)) - 150) < 5  # the follower's measured one-way delay follows


def test_gizmo_drives_the_leader(session: Session, browser: Any) -> None:
    page = open_page(browser, session.dashboard())
    box = page.get_by_label("Hand follows the gizmo")
    box.focus()
    page.keyboard.press("Space")  # toggles the Mantine checkbox as a user's keyboard would
    poll(lambda: box.is_checked(), 60, "checkbox on")
    target = [0.8, 0.0, 0.0]  # relative to the leader's origin in the scene (0, 1, 0)
    page.evaluate(
        """(p) => window.__viserMutable.sendMessage({type: "TransformControlsUpdateMessage", name: "/gizmo",
                     wxyz: [1, 0, 0, 0], position: p, owner: ""})""",
        [target[0], 1.0 + target[1], target[2]],
    )
    t0 = time.monotonic()

    def settled() -> bool:
        r = rows(session.lrec)
        if r is None:
            return False
        # f* of tick k pulls from where the hand was after tick k − 1.
        w = r["wall"][1:] > t0 + 1.5
        spring = 200 * (0.8 - r["x0"][:-1, 0])
        return w.sum() > 500 and bool(np.all(np.abs(r["f_star"][1:, 0] - spring)[w] < 1e-6))

    poll(settled, 60, "the hand pulled by the gizmo's virtual spring")
    r = rows(session.lrec)
    assert r is not None
    # The scripted sines are gone: the hand moved towards the target, held by the spring
    # against its own stiffness and the rendered environment force.
    assert r["x0"][-1, 0] > 0.3


def test_token_is_enforced_when_bound_publicly(session: Session, browser: Any, tmp_path: Path) -> None:
    port = free_port()
    conn = [a for ep in session.eps for a in ("--connect", ep)]
    cmd = [*command(), "dashboard", "--host", "0.0.0.0", "--port", str(port), "--session", session.name, *conn]
    env = {k: v for k, v in os.environ.items() if k != "TELEOP_TOKEN"}
    bad = subprocess.run(cmd, capture_output=True, text=True, timeout=30, cwd=ROOT, env=env)
    assert bad.returncode == 2 and "--token-file" in bad.stderr
    token = tmp_path / "token"
    token.write_text("s3cret\n")  # from a file, never the command line (visible in ps)
    session.procs.append(
        start(
            "dashboard",
            "--host",
            "0.0.0.0",
            "--port",
            str(port),
            "--token-file",
            str(token),
            "--session",
            session.name,
            *conn,
        )
    )
    page = open_page(browser, f"http://127.0.0.1:{port}/")
    poll(lambda: page.get_by_text("Unlock controls").count() > 0, 60, "unlock button")
    slider = page.locator(
        "xpath=//label[normalize-space()='l2f delay (ms)']/ancestor::div"
        "[contains(@class,'mantine-Flex-root')][1]//*[@role='slider']"
    )
    assert slider.first.get_attribute("aria-disabled") == "true"  # read-only viewing stays open
    assert len(plot(page, "Margins")["x"]) >= 1
    field(page, "Token").fill("wrong")
    press(page, "Unlock controls")
    poll(lambda: page.get_by_text("Wrong token").count() > 0, 60, "refusal")
    assert session.netem()["settings"]["l2f"]["delay"]["base"] == 0.0
    field(page, "Token").fill("s3cret")
    press(page, "Unlock controls")
    poll(lambda: slider.first.get_attribute("aria-disabled") == "false", 60, "controls unlocked")
    set_number(page, "l2f delay (ms)", 40)
    poll(lambda: session.netem()["settings"]["l2f"]["delay"]["base"] == 0.04, 60, "change accepted")


def test_replay_plays_pauses_and_scrubs_recordings(tmp_path: Path, browser: Any) -> None:
    """``teleop dashboard --replay DIR`` plays a leader and follower recording with no
    Zenoh: the plots fill, pausing holds them, and moving the time slider redraws the
    window that ends at the chosen time (the newest drawn x0 is the recorded sample there).
    Two directories are overlaid, one per stabilizer."""
    from tbps_teleop.runtime.recording import load

    procs = []
    for run, stab in (("a", "tbps2"), ("b", "tdpa-cf")):  # two recorded sessions, at once
        (tmp_path / run).mkdir()
        port = free_port()
        s = ["--session", f"rep{run}{os.getpid()}", "--duration", "10", "--stabilizer", stab]
        d, ep = tmp_path / run, f"tcp/127.0.0.1:{port}"
        procs += [
            start("leader", *s, "--listen", ep, "--record", str(d / "leader.rec")),
            start("follower", *s, "--connect", ep, "--record", str(d / "follower.rec")),
        ]
    for p in procs:
        assert finish(p)[0] == 0
    bad = subprocess.run(
        [*command(), "dashboard", "--replay", str(tmp_path / "none.rec")],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=ROOT,
    )
    assert bad.returncode == 2 and "none.rec" in bad.stderr
    web = free_port()
    # A quarter of real time: 40 s of playing, however long the page takes to draw.
    dash = start("dashboard", "--port", str(web), "--replay", str(tmp_path / "a"), "--speed", "0.25")
    try:
        page = open_page(browser, f"http://127.0.0.1:{web}/")
        title = f"teleop replay repa{os.getpid()} (tbps2)"  # the recorded session and its stabilizer
        poll(lambda: title in page.locator("body").inner_text(), 60, "the replay's title")
        show_tab(page, "Motion")
        first = poll(lambda: (p := plot(page, "Position")) and len(p["x"]) > 20 and p, 60, "replayed samples")
        poll(lambda: plot(page, "Position")["series"]["leader x0"] != first["series"]["leader x0"], 60, "playing")
        page.get_by_role("tab", name="Replay", exact=True).first.click(force=True)
        box = page.get_by_label("Play")
        box.focus()
        page.keyboard.press("Space")  # pause
        poll(lambda: not box.is_checked(), 60, "paused")
        set_number(page, "Time (s)", 2)
        L = load(tmp_path / "a" / "leader.rec")
        t = L["wall"][::10] - min(L["wall"][0], load(tmp_path / "a" / "follower.rec")["wall"][0])
        want = float(L["x0"][::10, 0][t <= 2.0 + 1e-9][-1])
        poll(lambda: plot(page, "Position")["series"]["leader x0"][-1] == want, 60, "the window ending at 2 s")
        held = plot(page, "Position")
        if os.environ.get("TELEOP_SCREENSHOTS"):
            page.screenshot(path=str(ROOT / "docs" / "dashboard-replay.png"))
        # Paused, the window moves only with the slider: to 3 s and back redraws exactly the
        # window ending at 2 s again (playing, it would have moved on).
        set_number(page, "Time (s)", 3)
        poll(lambda: plot(page, "Position")["series"]["leader x0"][-1] != want, 60, "the window ending at 3 s")
        set_number(page, "Time (s)", 2)
        poll(lambda: plot(page, "Position")["series"]["leader x0"] == held["series"]["leader x0"], 60, "held at 2 s")
        assert not box.is_checked()
    finally:
        stop(dash)
    web = free_port()
    dash = start("dashboard", "--port", str(web), "--replay", str(tmp_path / "a"), str(tmp_path / "b"))
    try:
        page = open_page(browser, f"http://127.0.0.1:{web}/")
        # Each session's margin turns positive once its link is up: how far into the replay
        # that is depends on when each pair connected, so wait for both.
        both = poll(
            lambda: (
                (p := plot(page, "Margins"))
                and len(p["x"]) > 20
                and max(p["series"]["tdpa-cf leader margin"]) > 0
                and max(p["series"]["tbps2 leader margin"]) > 0
                and p
            ),
            60,
            "two replayed sessions, each with a positive leader margin",
        )
        assert set(both["series"]) >= {"tbps2 leader margin", "tdpa-cf leader margin"}
    finally:
        stop(dash)


def test_compare_mode_overlays_both_stabilizers_and_controls_reach_both_proxies(tmp_path: Path, browser: Any) -> None:
    """``teleop demo --compare tbps2,tdpa-cf``: two pairs, two proxies; each plot shows both
    stabilizers (one colour each), and a network control changes both proxies."""
    from tbps_teleop.runtime.auth import load_key, write_key_file

    key_file = write_key_file(tmp_path / "cmp.key")
    port = free_port()
    name = f"cmp{os.getpid()}"
    base = 27000 + (os.getpid() % 1000) * 20  # not the standard 7447: a user's own demo may hold it
    demo = subprocess.Popen(
        [
            *command(),
            "demo",
            "--compare",
            "tbps2,tdpa-cf",
            "--session",
            name,
            "--port",
            str(port),
            "--key-file",
            str(key_file),
            "--zenoh-port",
            str(base),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    eps = [f"tcp/127.0.0.1:{base + d}" for d in (0, 1, 2, 10, 11, 12)]
    try:
        page = open_page(browser, f"http://127.0.0.1:{port}/")
        margins = poll(
            lambda: (
                (p := plot(page, "Margins"))
                and len(p["x"]) > 50
                and max(p["series"]["tdpa-cf leader margin"]) > 0
                and p
            ),
            45,
            "both pairs plotted (on two cores the demo runs them at 250 / 200 Hz: docs/benchmarks.md)",
        )
        assert max(margins["series"]["tbps2 leader margin"]) > 0
        colors = page.evaluate(f"""() => ({UPLOTS})().find(c => c.root.textContent.startsWith("Margins"))
                                         .series.slice(1).map(s => [s.label, s._stroke || s.stroke()])""")
        stroke = {label: c for label, c in colors}
        assert stroke["tbps2 leader margin"] == stroke["tbps2 follower margin"] != stroke["tdpa-cf leader margin"]
        if os.environ.get("TELEOP_SCREENSHOTS"):
            show_tab(page, "Motion")
            time.sleep(2.0)
            page.screenshot(path=str(ROOT / "docs" / "dashboard-compare.png"))
            show_tab(page, "Stabilizer")
        box = field(page, "l2f delay (ms)")
        poll(lambda: box.count() > 0, 30, "the page's netem controls")
        box.focus(timeout=30_000)  # typed as a user would
        page.keyboard.press("Control+A")
        page.keyboard.type("150")
        key = load_key(str(key_file))
        with zenoh.open(zenoh_config((), eps)) as z:

            def base(session: str) -> float | None:
                req = seal_request(Authenticator(session, key), "netem", {})  # type: ignore[arg-type]
                for r in z.get(f"teleop/{session}/netem/config", payload=req, timeout=10.0):
                    if r.ok is not None:
                        return float(json.loads(r.ok.payload.to_bytes())["settings"]["l2f"]["delay"]["base"])
                return None

            poll(lambda: base(name) == 0.15 and base(f"{name}-b") == 0.15, 30, "both proxies at 150 ms")
    finally:
        demo.send_signal(2)
        out, err = demo.communicate(timeout=30)
    assert demo.returncode == 0, err
    if len(os.sched_getaffinity(0)) < 4:  # a small machine: said at start
        assert "both pairs run at 250 / 200 Hz instead of 1000 / 800 Hz" in out
