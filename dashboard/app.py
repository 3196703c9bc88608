"""``teleop dashboard``: a viser web app for a live teleoperation session.

It only needs Zenoh: it subscribes to ``teleop/S/telemetry/*`` and the liveliness
tokens, plots from fixed-size ring buffers at ``--rate`` Hz whatever the control rate,
draws the leader handle and follower end effector in 3D, and sends exactly two kinds of
commands, each on its own key: netem settings (the proxy's queryable) and the gizmo
target of the simulated hand (``teleop/S/leader/target``).

Bound to 127.0.0.1 by default. With ``--host 0.0.0.0`` every control that changes the
running system needs the control token (from ``--token-file`` or ``$TELEOP_TOKEN``,
typed once per browser in "Unlock"); viewing stays open.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import secrets
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import viser
import viser.uplot as up
import zenoh
from tbps_teleop.dashboard.buffers import Store
from tbps_teleop.dashboard.replay import Replay, recordings, stabilizer_of

from tbps_teleop.core.config import ConfigError
from tbps_teleop.core.stabilizers import COLORS as STABILIZER_COLORS
from tbps_teleop.runtime.args import entry_parser
from tbps_teleop.runtime.auth import Authenticator, add_key_args, open_telemetry, seal_request, session_auth
from tbps_teleop.runtime.link import Keys, add_zenoh_args, endpoints, open_session, zenoh_config
from tbps_teleop.runtime.signals import stop_on_signals

#: Environment variable holding the control token (alternative to ``--token-file``).
ENV_TOKEN = "TELEOP_TOKEN"
WINDOWS = ("5", "10", "30", "60")
#: Seconds of telemetry kept undecoded while no page is open (the longest window).
BACKLOG_S = 60.0
MAX_POINTS = 200  # per series per frame
SCENE_EVERY = 3  # frames per 3D-scene update (software WebGL renders each change)
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")
ZERO = "#999999"
#: Width of the docked plots panel, px: the main surface at 1600 × 1000 and 1280 × 800.
PLOTS_WIDTH = 860
#: Height of one plot, px: three per tab fit a 800 px tall window.
PLOT_HEIGHT = 165
#: The plots, by tab: title → [(label, role, field, kind)]. Kinds: ``dof`` the selected
#: axis; ``all`` the first three axes; ``window`` the selected axis rebased to 0 at the
#: window's start (a cumulative energy shown as what flowed within the window); ``zero``
#: a reference line at 0.
TABS: dict[str, dict[str, list[tuple[str, str, str, str]]]] = {
    "Stabilizer": {
        "Margins (J)": [
            ("leader margin", "leader", "margin", "dof"),
            ("follower margin", "follower", "margin", "dof"),
            ("0", "", "", "zero"),
        ],
        "Leader PC force f_Lc = α·v0 (N)": [("f_Lc", "leader", "f_lc", "dof"), ("0", "", "", "zero")],
        "Follower PC velocity v_Fc (m/s)": [("v_Fc", "follower", "v_fc", "dof"), ("0", "", "", "zero")],
    },
    "Energy & force": {
        "Force (N)": [
            ("f*", "leader", "f_star", "dof"),
            ("f1", "leader", "f1", "dof"),
            ("f0", "leader", "f0", "dof"),
            ("f3", "follower", "f3", "dof"),
        ],
        "Leader energies over the window (J)": [
            ("E1in", "leader", "e1_in", "window"),
            ("E1out", "leader", "e1_out", "window"),
            ("E_Lc", "leader", "e_lc", "window"),
            ("Ê_hand", "leader", "e_hand", "window"),
            ("E_ret rx", "leader", "e_ret_rx", "window"),
        ],
        "Follower energies over the window (J)": [
            ("E2out", "follower", "e2_out", "window"),
            ("E_Fc", "follower", "e_fc", "window"),
            ("E_ret", "follower", "e_ret", "window"),
        ],
    },
    "Motion": {
        "Position (m)": [
            ("leader x0", "leader", "x0", "dof"),
            ("leader as received", "follower", "x0_rx", "dof"),
            ("follower", "follower", "xr", "dof"),
            ("desired x2", "follower", "x2", "dof"),
        ],
        "Tracking (m)": [
            ("true error x0,rx − x3", "follower", "tracking_error", "dof"),
            ("paper drift x2 − x3", "follower", "drift", "dof"),
            ("0", "", "", "zero"),
        ],
        "Velocity (m/s)": [
            ("v0", "leader", "v0", "dof"),
            ("v2", "follower", "v2", "dof"),
            ("v3", "follower", "v3", "dof"),
        ],
    },
    "Network": {
        "One-way delay (ms)": [
            ("l2f configured", "netem", "l2f_configured_delay_ms", "dof"),
            ("f2l configured", "netem", "f2l_configured_delay_ms", "dof"),
            ("l2f measured", "follower", "rx_latency_ms", "dof"),
            ("f2l measured", "leader", "rx_latency_ms", "dof"),
        ],
        "Round trip (ms)": [("round trip", "leader", "rtt_ms", "dof")],
        "Loss (%)": [("l2f", "netem", "l2f_loss_pct", "dof"), ("f2l", "netem", "f2l_loss_pct", "dof")],
    },
}
#: Every plot, title → series (the tabs flattened).
PLOTS = {title: series for plots in TABS.values() for title, series in plots.items()}
#: Suffix of the compared session's roles in the buffers (``leader:b``, ...).
COMPARE = ":b"
#: Dash patterns of the series within one session of a compare view (its colour is the stabilizer's).
DASHES: tuple[list[int], ...] = ([], [6, 3], [2, 2], [8, 2, 2, 2], [1, 3])


def compare_specs(series: list[tuple[str, str, str, str]], names: tuple[str, str]) -> list[tuple[str, str, str, str]]:
    """A plot's series for two sessions side by side: each labelled with its stabilizer,
    the second session's roles suffixed :data:`COMPARE`; one zero line."""
    out = []
    for suffix, name in zip(("", COMPARE), names, strict=True):
        out += [
            (f"{name} {label}", f"{role}{suffix}", field, kind) for label, role, field, kind in series if kind != "zero"
        ]
    return out + [s for s in series if s[3] == "zero"]


#: Smallest y span drawn, per plot (units of the plot): millimetres stay visible as such.
MIN_SPAN = {
    "Tracking (m)": 0.002,
    "Margins (J)": 0.01,
    "Follower PC velocity v_Fc (m/s)": 0.01,
    "Leader PC force f_Lc = α·v0 (N)": 0.5,
    "Loss (%)": 1.0,
}


#: The netem sliders of each direction: key → (label, min, max, step), in ms, Hz or %.
NETEM_SLIDERS: dict[str, tuple[str, float, float, float]] = {
    "delay": ("delay (ms)", 0, 500, 1),
    "jitter": ("jitter σ (ms)", 0, 50, 0.5),
    "amp": ("sine amplitude (ms)", 0, 200, 1),
    "freq": ("sine frequency (Hz)", 0.01, 5.0, 0.01),
    "loss": ("loss (%)", 0, 50, 0.5),
}


def netem_controls(settings: dict[str, Any] | None, d: str) -> dict[str, float]:
    """Slider values (:data:`NETEM_SLIDERS` units, within each slider's range) showing
    direction ``d`` of the proxy's settings (``teleop netem`` layout); zeros where there
    is nothing to show."""
    link = (settings or {}).get(d) or {}
    delay, loss = link.get("delay") or {}, link.get("loss") or {}
    jitter = delay.get("jitter") or {}
    sine = delay.get("kind") == "sine"
    values = {
        "delay": 1e3 * float(delay.get("base", 0.0)),
        "jitter": 1e3 * float(jitter.get("scale", 0.0)) if jitter.get("dist", "none") != "none" else 0.0,
        "amp": 1e3 * float(delay.get("amplitude", 0.0)) if sine else 0.0,
        "freq": float(delay.get("frequency", 0.16)),
        "loss": 100 * float(loss.get("p", 0.0)) if loss.get("kind") == "bernoulli" else 0.0,
    }
    return {key: min(max(v, NETEM_SLIDERS[key][1]), NETEM_SLIDERS[key][2]) for key, v in values.items()}


def netem_update(key: str, value: float, settings: dict[str, Any] | None, d: str) -> dict[str, Any]:
    """The partial netem update of direction ``d`` for slider ``key`` set to ``value``
    (:data:`NETEM_SLIDERS` units); what the slider does not show is left as it runs
    (``settings``: the proxy's, to keep a jitter's distribution)."""
    if key == "delay":
        return {"delay": {"base": value / 1e3}}
    if key == "jitter":
        dist = (((settings or {}).get(d) or {}).get("delay") or {}).get("jitter", {}).get("dist", "none")
        return {
            "delay": {
                "jitter": {
                    "dist": (dist if dist != "none" else "normal") if value > 0 else "none",
                    "scale": value / 1e3,
                }
            }
        }
    if key == "amp":
        return {"delay": {"kind": "sine" if value > 0 else "constant", "amplitude": value / 1e3}}
    if key == "freq":
        return {"delay": {"frequency": value}}
    if key == "loss":
        return {"loss": {"kind": "bernoulli" if value > 0 else "none", "p": value / 100}}
    raise ValueError(f"unknown netem control {key!r}")


@dataclass
class ClientState:
    """Per-browser state: whether it typed the token; its netem sliders (direction →
    key → handle), the proxy settings they last showed, and when this browser last
    moved one (monotonic s)."""

    unlocked: bool
    netem: dict[str, dict[str, Any]] = field(default_factory=dict)
    shown: dict[str, Any] | None = None
    touched: float = -math.inf


#: After a browser moves a netem slider, s during which its sliders are not reset from
#: the proxy's statistics (which lag the change by up to one statistics period).
NETEM_HOLD_S = 2.0


class Dashboard:
    """The app: zenoh in, viser out.

    Args:
        session: Open zenoh session (``None`` when replaying).
        keys: Session keys.
        server: viser server.
        token: Control token (None: controls open, which ``--host`` forbids when public).
        rate: Plot update rate, Hz.
        auth: Signs the controls sent (gizmo target, netem requests).
        replay: One or two recorded sessions to play instead of live telemetry
            (:mod:`tbps_teleop.dashboard.replay`); two are overlaid as in compare mode.
        compare: A second session to overlay (``teleop demo --compare``): its plots share
            the axes, one colour per stabilizer, and the network controls reach both proxies.
    """

    def __init__(
        self,
        session: zenoh.Session | None,
        keys: Keys,
        server: viser.ViserServer,
        token: str | None,
        rate: float = 25.0,
        auth: Authenticator | None = None,
        replay: list[dict[str, dict[str, Any]]] | None = None,
        compare: Keys | None = None,
        names: tuple[str, str] = ("A", "B"),
    ) -> None:
        self.session, self.keys, self.server, self.token = session, keys, server, token
        self.auth = auth if auth is not None else Authenticator(keys.session)
        self.rate = rate
        self.store = Store()
        self.alive: dict[str, bool] = {}
        self.clients: dict[int, ClientState] = {}
        self.lock = threading.Lock()
        self.paused = False
        self.window = 10.0
        self.axis = 0
        self.updates = 0
        self.update_hz = 0.0
        self.last_alert: dict[str, float] = {}
        self.drift_alert = 0.05
        self.running = True
        self._frame: dict[str, object] = {}  # per-frame cache of the role windows
        # Telemetry bytes kept undecoded while no page is open: (arrival s, suffix, bytes).
        self._backlog: deque[tuple[float, str, bytes]] = deque()
        self._backlog_lock = threading.Lock()
        self.player = Replay(self.store, replay, COMPARE) if replay is not None else None
        self.compare = compare
        self.compared = compare is not None or (replay is not None and len(replay) == 2)
        self.names = names
        self.sessions = [(keys, self.auth)] + (
            [(compare, Authenticator(compare.session, self.auth.key))] if compare is not None else []
        )
        self.telemetry_refused = 0  # telemetry messages whose tag failed (dropped)
        self.specs = {t: compare_specs(ss, names) if self.compared else ss for t, ss in PLOTS.items()}
        self._build_gui()
        self._build_scene()
        self.token_alive = None
        if session is not None:
            session.declare_subscriber(keys.telemetry("*"), self._on_telemetry)
            session.liveliness().declare_subscriber(keys.alive("*"), self._on_alive, history=True)
            self.target_pub = session.declare_publisher(keys.target())
            self.token_alive = session.liveliness().declare_token(keys.alive("dashboard"))
            if compare is not None:
                session.declare_subscriber(compare.telemetry("*"), lambda s: self._on_telemetry(s, COMPARE))
        if self.player is None:
            server.on_client_connect(self._on_connect)
        server.on_client_disconnect(lambda c: self.clients.pop(c.client_id, None))
        self.thread = threading.Thread(target=self._loop, name="dashboard-update", daemon=True)
        self.thread.start()

    # ----------------------------------------------------------------- inputs
    def _on_telemetry(self, sample: zenoh.Sample, suffix: str = "") -> None:
        """A telemetry batch: decoded into the buffers while a page is open; kept as bytes
        (the last :data:`BACKLOG_S` s) while none is, and decoded when one opens."""
        data, now = sample.payload.to_bytes(), time.monotonic()
        with self._backlog_lock:
            if not self.clients:
                self._backlog.append((now, suffix, data))
                while self._backlog and self._backlog[0][0] < now - BACKLOG_S:
                    self._backlog.popleft()
                return
        self._decode(data, suffix, now)

    def _decode(self, data: bytes, suffix: str, arrival: float) -> None:
        msg = open_telemetry(self.sessions[1 if suffix else 0][1], data)
        if msg is None:  # forged, another session's or key's, malformed: counted, never shown
            self.telemetry_refused += 1
            return
        try:
            if msg.get("role") == "netem":
                self.store.add_netem(msg, arrival, role="netem" + suffix)
            else:
                self.store.add_batch({**msg, "role": f"{msg['role']}{suffix}"}, arrival)
        except Exception:  # foreign or malformed telemetry never stops the dashboard
            return

    def _drain_backlog_locked(self) -> None:
        """Decode what arrived while no page was open, in order, at its arrival times
        (the caller holds ``_backlog_lock``)."""
        for arrival, suffix, data in self._backlog:
            self._decode(data, suffix, arrival)
        self._backlog.clear()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        role = str(sample.key_expr).rsplit("/", 1)[-1]
        up_now = sample.kind == zenoh.SampleKind.PUT
        was = self.alive.get(role)
        self.alive[role] = up_now
        if was and not up_now:
            self.notify_all(f"{role} disappeared", f"The {role} of session {self.keys.session!r} is gone.", "red")
        elif up_now and was is False:
            self.notify_all(f"{role} is back", f"The {role} rejoined the session.", "green")

    def notify_all(self, title: str, body: str, color: str = "blue") -> None:
        for c in self.server.get_clients().values():
            with contextlib.suppress(Exception):  # a client that just left
                c.add_notification(title=title, body=body, color=color, auto_close_seconds=5.0)  # type: ignore[arg-type]

    # ----------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="medium", show_logo=False)
        self.plots: dict[str, Any] = {}
        panel = gui.add_panel()  # the plots: the main surface, docked left
        for tab, plots in TABS.items():
            with panel.add_tab(tab):
                for title in plots:
                    self.plots[title] = self._add_plot(title, self.specs[title])
        panel.dock_left()
        panel.set_width(PLOTS_WIDTH)
        gui.main_panel.dock_right()  # view options, status and controls on the right
        tabs = gui.add_tab_group()
        with tabs.add_tab("View"):
            self.pause = gui.add_checkbox("Pause", False)
            self.pause.on_update(lambda _: setattr(self, "paused", self.pause.value))
            self.win = gui.add_dropdown("Window (s)", WINDOWS, initial_value="10")
            self.win.on_update(lambda _: self.set_window(float(self.win.value)))
            self.axis_dd = gui.add_dropdown("Axis", ("0", "1", "2", "3", "4", "5"), initial_value="0")
            self.axis_dd.on_update(lambda _: setattr(self, "axis", int(self.axis_dd.value)))
            self.scene_cb = gui.add_checkbox("3D view", True)
            self.scene_cb.on_update(lambda _: self._show_scene(self.scene_cb.value))
            self.drift_thr = gui.add_number("Drift alert (m)", 0.05, min=0.0, step=0.01)
            self.drift_thr.on_update(lambda _: setattr(self, "drift_alert", float(self.drift_thr.value)))
            names = [f"{t} / {s[0]}" for t, ss in PLOTS.items() for s in ss if s[3] != "zero"]
            self.stat_dd = gui.add_dropdown("Statistics of", names, initial_value=names[0])
            self.stats_md = gui.add_markdown("")
        with tabs.add_tab("Status"):
            self.status_md = gui.add_markdown("waiting for telemetry…")
        if self.player is not None:
            with tabs.add_tab("Replay"):
                self._build_replay(self.player)

    def _build_replay(self, player: Replay) -> None:
        """Play/pause, speed and a time slider for :attr:`player`."""
        gui = self.server.gui
        play = gui.add_checkbox("Play", True)
        play.on_update(lambda _: setattr(player, "playing", bool(play.value)))
        speed = gui.add_dropdown("Speed", ("0.25", "0.5", "1", "2", "4"), initial_value="1")
        speed.on_update(lambda _: setattr(player, "speed", float(speed.value)))
        self.replay_time = gui.add_slider("Time (s)", 0.0, max(player.duration, 0.1), 0.1, 0.0)
        self.replay_time.on_update(lambda _: player.seek(float(self.replay_time.value)))
        self.replay_md = gui.add_markdown("")

    def _add_plot(self, title: str, series: list[tuple[str, str, str, str]]) -> Any:
        ser = [up.Series(label="t (s)")]
        per = sum(1 for s in series if s[3] != "zero") // 2  # series per session, compare mode
        for i, (label, role, _, kind) in enumerate(series):
            if kind == "zero":
                ser.append(up.Series(label=label, stroke=ZERO, width=1, dash=[4, 4]))
            elif self.compared:  # one colour per stabilizer, a dash per quantity
                color = stabilizer_color(self.names[1 if role.endswith(COMPARE) else 0])
                ser.append(up.Series(label=label, stroke=color, width=1.5, dash=DASHES[(i % per) % len(DASHES)]))
            else:
                ser.append(up.Series(label=label, stroke=COLORS[i % len(COLORS)], width=1.5))
        if title in MIN_SPAN:  # see span_series
            ser.append(up.Series(label=" ", stroke="rgba(0,0,0,0)", width=0))
        empty = tuple(np.zeros(1) for _ in ser)
        return self.server.gui.add_uplot(
            empty, tuple(ser), title=title, scales=self._x_scale(), legend=up.Legend(live=False), height=PLOT_HEIGHT
        )

    def _x_scale(self) -> dict[str, up.Scale]:
        """The plots' x axis: seconds before now, ``[−window, 0]`` fixed. (An x range that
        follows the data is kept by the page relative to the data's extent, and a plot
        that updates while its tab is hidden has no extent: its range drifts off the data
        and the lines stay blank after the tab is shown again.)"""
        return {"x": up.Scale(time=False, auto=False, range=(-self.window, 0.0))}

    def set_window(self, seconds: float) -> None:
        """Show the last ``seconds`` of telemetry in every plot."""
        self.window = seconds
        scales = self._x_scale()
        with self.server.atomic():
            for plot in self.plots.values():
                plot.scales = scales

    def _on_connect(self, client: viser.ClientHandle) -> None:
        public = self.token is not None
        state = ClientState(unlocked=not public)
        with self._backlog_lock:  # the first page: decode what arrived unwatched, then decode live
            self._drain_backlog_locked()
            self.clients[client.client_id] = state
        g = client.gui
        with g.add_folder("Controls"):
            if public:
                tok = g.add_text("Token", "", hint="this dashboard's control token (--token-file, $TELEOP_TOKEN)")
                unlock = g.add_button("Unlock controls")
            csv = g.add_button("Download CSV of the window")
            csv.on_click(lambda e: self._send_csv(e.client))
            with g.add_folder("Network (netem)"):
                ctl: dict[str, Any] = {}
                running = self.netem_settings()
                for d, name in (("l2f", "leader → follower"), ("f2l", "follower → leader")):
                    g.add_markdown(f"**{name}**")
                    now = netem_controls(running, d)  # the proxy's running settings, as slider values
                    ctl[d] = {
                        key: g.add_slider(f"{d} {label}", lo, hi, step, now[key], disabled=public)
                        for key, (label, lo, hi, step) in NETEM_SLIDERS.items()
                    }
                    for key, h in ctl[d].items():
                        h.on_update(lambda e, d=d, key=key, h=h: self._send_netem(e.client, d, key, h.value))
                state.netem, state.shown = ctl, running
                blackout = g.add_button("Blackout 0.5 s", color="red", disabled=public)
                blackout.on_click(lambda e: self._query(e.client, {"blackout": {"duration": 0.5}}))
            with g.add_folder("Drive the leader"):
                drive = g.add_checkbox("Hand follows the gizmo", False, disabled=public)
                stiff = g.add_slider("Virtual spring (N/m)", 10, 1000, 10, 200, disabled=public)
                drive.on_update(lambda e: self._send_target(e.client, drive.value, stiff.value))
                stiff.on_update(lambda e: self._send_target(e.client, drive.value, stiff.value))
        controls = [h for d in ctl.values() for h in d.values()] + [blackout, drive, stiff]
        if public:

            def on_unlock(e: viser.GuiEvent) -> None:
                if e.client is None:
                    return
                if secrets.compare_digest(tok.value, self.token or ""):
                    state.unlocked = True
                    for h in controls:
                        h.disabled = False
                    e.client.add_notification(title="Controls unlocked", body="", color="green", auto_close_seconds=3.0)
                else:
                    e.client.add_notification(
                        title="Wrong token", body="Controls stay locked.", color="red", auto_close_seconds=3.0
                    )

            unlock.on_click(on_unlock)

    def allowed(self, client: viser.ClientHandle | None) -> bool:
        """Server-side check of every control action (a locked client is refused)."""
        if client is None:
            return False
        st = self.clients.get(client.client_id)
        ok = st is not None and st.unlocked
        if not ok:
            client.add_notification(
                title="Locked", body="Enter the token to change the system.", color="red", auto_close_seconds=3.0
            )
        return ok

    def netem_settings(self) -> dict[str, Any] | None:
        """The proxy's running settings, from its latest statistics message (None: none yet)."""
        with self.store.lock:
            meta = self.store.meta.get("netem")
        return meta.get("settings") if isinstance(meta, dict) else None

    def _send_netem(self, client: viser.ClientHandle | None, d: str, key: str, value: float) -> None:
        """One slider moved: change only what it shows (the rest of the proxy's settings stay)."""
        if client is None:  # set by the server (following the proxy), not by a user
            return
        st = self.clients.get(client.client_id)
        if st is not None:
            st.touched = time.monotonic()
        self._query(client, {d: netem_update(key, value, self.netem_settings(), d)})

    def _follow_netem(self) -> None:
        """Set every page's netem sliders to the proxy's running settings when they change
        (a CLI ``teleop netem set``, a scenario event, another page), except on a page
        whose user moved one in the last :data:`NETEM_HOLD_S` s."""
        running = self.netem_settings()
        if running is None:
            return
        now = time.monotonic()
        for st in list(self.clients.values()):
            if not st.netem or st.shown == running or now - st.touched < NETEM_HOLD_S:
                continue
            for d, handles in st.netem.items():
                for key, value in netem_controls(running, d).items():
                    handles[key].value = value
            st.shown = running

    def _query(self, client: viser.ClientHandle | None, update: dict[str, Any]) -> None:
        if not self.allowed(client):
            return
        assert client is not None
        replies = []
        for keys, auth in self.sessions:  # compare mode: both proxies get the same settings
            try:
                replies += list(
                    self.session.get(
                        f"teleop/{keys.session}/netem/config",
                        payload=seal_request(auth, "netem", {"update": update}),
                        timeout=2.0,
                    )
                )
            except Exception as e:
                client.add_notification(title="netem", body=str(e), color="red", auto_close_seconds=4.0)
                return
        if not replies:
            client.add_notification(
                title="No netem proxy",
                body="Is teleop netem running in this session?",
                color="yellow",
                auto_close_seconds=4.0,
            )
        for r in replies:
            if r.err is not None:
                body = json.loads(r.err.payload.to_bytes()).get("error", "refused")
                client.add_notification(title="Setting refused", body=body, color="red", auto_close_seconds=5.0)

    def _send_target(self, client: viser.ClientHandle | None, enabled: bool, stiffness: float) -> None:
        if not self.allowed(client):
            return
        self.drive = {"enabled": bool(enabled), "k": float(stiffness)}
        self._publish_target()

    def _publish_target(self) -> None:
        drive = getattr(self, "drive", {"enabled": False, "k": 200.0})
        pos = np.asarray(self.gizmo.position, dtype=float) - self.leader_origin
        body = msgpack.packb({"v": 2, "x": pos.tolist(), **drive, "ts": time.time()})
        self.target_pub.put(self.auth.seal("target", body))

    def _send_csv(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            return
        client.send_file_download("teleop-window.csv", self.window_csv().encode(), save_immediately=True)

    def window_csv(self) -> str:
        """The current window of every leader and follower series, one row per leader sample
        (``t_s``: s before now); follower series are interpolated onto the leader's times.
        Columns are named as in every flat table: ``leader.margin``, ``leader.x0[0]``."""
        now = time.monotonic()
        start = now - self.window
        rings = {role: self.store.ring(role) for role in ("leader", "follower")}
        tl, lf = rings["leader"].window(start)
        tf, ff = rings["follower"].window(start)
        cols: dict[str, np.ndarray] = {"t_s": tl - now}
        for prefix, t, fields in (("leader", tl, lf), ("follower", tf, ff)):
            vector = rings[prefix].per_dof
            for name, v in sorted(fields.items()):
                for i in range(v.shape[1]):  # the flat-table names of docs/formats.md
                    col = f"{prefix}.{name}" + (f"[{i}]" if name in vector or v.shape[1] > 1 else "")
                    cols[col] = v[:, i] if prefix == "leader" else _interp(tl, t, v[:, i])
        out = io.StringIO()
        out.write(",".join(cols) + "\n")
        for row in zip(*cols.values(), strict=True):
            out.write(",".join(f"{x:.9g}" for x in row) + "\n")
        return out.getvalue()

    # ----------------------------------------------------------------- scene
    def _build_scene(self) -> None:
        sc = self.server.scene
        self.server.initial_camera.position = (0.0, -5.0, 4.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.leader_origin = np.array([0.0, 1.0, 0.0])
        self.follower_origin = np.array([0.0, -1.0, 0.0])
        sc.add_grid("/grid", width=12, height=6, cell_size=0.5)
        sc.add_label("/leader_label", "leader", position=tuple(self.leader_origin + np.array([0, 0.4, 0])))
        sc.add_label("/follower_label", "follower", position=tuple(self.follower_origin + np.array([0, -0.4, 0])))
        sc.add_box(
            "/env_anchor", color=(120, 120, 120), dimensions=(0.1, 0.1, 0.3), position=tuple(self.follower_origin)
        )
        self.wall = sc.add_box(
            "/env_wall",
            color=(90, 90, 90),
            dimensions=(0.02, 0.8, 0.8),
            position=tuple(self.follower_origin),
            visible=False,
        )
        self.handle = sc.add_icosphere(
            "/leader_handle", radius=0.12, color=(31, 119, 180), position=tuple(self.leader_origin)
        )
        self.effector = sc.add_icosphere(
            "/follower_effector", radius=0.12, color=(44, 160, 44), position=tuple(self.follower_origin)
        )
        self.desired = sc.add_icosphere(
            "/follower_desired", radius=0.08, color=(200, 200, 200), opacity=0.5, position=tuple(self.follower_origin)
        )
        self.trail_n = 60
        self.trail = sc.add_line_segments(
            "/follower_trail", np.zeros((self.trail_n, 2, 3)), colors=(44, 160, 44), thickness=0.01
        )
        self.received = sc.add_icosphere(
            "/leader_as_received", radius=0.08, color=(31, 119, 180), opacity=0.4, position=tuple(self.follower_origin)
        )
        self.gizmo = sc.add_transform_controls(
            "/gizmo", scale=0.5, position=tuple(self.leader_origin), disable_rotations=True
        )
        self.scene_nodes = [self.handle, self.effector, self.desired, self.received, self.trail, self.gizmo]

        @self.gizmo.on_update
        def _(e: Any) -> None:
            if getattr(self, "drive", {}).get("enabled") and self.allowed(e.client):
                self._publish_target()

    # ----------------------------------------------------------------- update loop
    def _loop(self) -> None:
        period = 1.0 / self.rate
        t_next = time.monotonic()
        t_rate, n_rate = time.monotonic(), 0
        while self.running:
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                t_next = time.monotonic()
            if self.paused or not self.server.get_clients():  # nobody watches: nothing to draw
                continue
            try:
                self.update()
                self._follow_netem()
            except Exception as e:  # keep drawing whatever one frame did
                print(f"teleop dashboard: update error: {e!r}", file=sys.stderr)
            n_rate += 1
            if time.monotonic() - t_rate >= 1.0:
                self.update_hz = n_rate / (time.monotonic() - t_rate)
                t_rate, n_rate = time.monotonic(), 0

    def role_window(self, role: str, start: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The samples of ``role`` since ``start``, copied once per frame (see :meth:`update`)."""
        cache = self._frame
        if cache.get("start") != start:
            cache.clear()
            cache["start"] = start
        win = cache.get(role)
        if win is None:
            win = cache[role] = self.store.ring(role).window(start)
        return win  # type: ignore[return-value]

    def series(self, role: str, name: str, kind: str, start: float) -> tuple[np.ndarray, np.ndarray]:
        """Times (s, dashboard clock) and values of one plotted series since ``start``
        (see :data:`TABS` for the kinds)."""
        if kind == "zero":
            return np.zeros(0), np.zeros((0, 1))
        t, f = self.role_window(role, start)
        v = f.get(name)
        if v is None or len(t) == 0:
            return t, np.zeros((len(t), 1))
        if kind == "all":
            return t, v[:, :3]
        a = min(self.axis, v.shape[1] - 1)
        col = v[:, a : a + 1]
        return (t, col - col[0]) if kind == "window" else (t, col)

    @staticmethod
    def span_series(title: str, ys: list[np.ndarray]) -> np.ndarray | None:
        """An invisible series that keeps the plot's y range at least :data:`MIN_SPAN` wide
        around the data (uPlot ranges on the data it is given; the scale itself is not
        changed, which would rebuild the chart)."""
        span = MIN_SPAN.get(title)
        if span is None or not ys:
            return None
        vals = np.concatenate(ys)
        vals = vals[np.isfinite(vals)]
        mid = float((vals.min() + vals.max()) / 2) if len(vals) else 0.0
        out = np.full(len(ys[0]), mid)
        i = len(out) // 2  # mid-window: always inside the x range uPlot ranges y over
        out[i] = mid - span / 2
        out[min(i + 1, len(out) - 1)] = mid + span / 2 if len(out) > 1 else mid
        return out

    def update(self) -> None:
        """Push one frame: plots, scene, status, statistics, alerts (skipped if no
        telemetry arrived since the last frame: nothing would change but the x axis)."""
        seen = sum(r.n for r in list(self.store.rings.values()))
        if seen == getattr(self, "_seen", -1):
            return
        self._seen = seen
        now = time.monotonic()
        start = now - self.window
        frames = {}
        for title, series in self.specs.items():
            base_t = None
            cols = []
            for _label, role, name, kind in series:
                t, v = self.series(role, name, kind, start)
                if base_t is None:
                    base_t = t
                cols.append((t, v))
            assert base_t is not None
            if len(base_t) == 0:
                continue
            if len(base_t) > MAX_POINTS:  # bound what each frame sends; always keep the newest sample
                base_t = base_t[:: -math.ceil(len(base_t) / MAX_POINTS)][::-1]
            ys = []
            for t, v in cols:
                for i in range(v.shape[1]):
                    ys.append(_interp(base_t, t, v[:, i]))
            n_ser = len(self.plots[title].series) - 1
            while len(ys) < n_ser:
                ys.append(np.full(len(base_t), np.nan))
            # uPlot cannot range NaN: missing samples are drawn as 0 (e.g. the margin of a side
            # without a PC), gaps before a series' first sample hold its first value.
            if title in MIN_SPAN:
                n_ser -= 1
            data = [np.nan_to_num(y, nan=0.0) for y in ys[:n_ser]]
            pad = self.span_series(title, data)
            frames[title] = (base_t - now, *data, *([pad] if pad is not None else []))
        with self.server.atomic():
            for title, data in frames.items():
                self.plots[title].data = tuple(np.ascontiguousarray(d, dtype=np.float64) for d in data)
            if self.updates % SCENE_EVERY == 0 and getattr(self, "scene_on", True):
                self._update_scene(start)
        self.updates += 1
        if self.updates % max(1, int(self.rate / 2)) == 0:
            self._update_text(start)

    def _show_scene(self, on: bool) -> None:
        """Show or hide the moving parts of the 3D view (hidden, it costs no rendering)."""
        self.scene_on = on
        for node in self.scene_nodes:
            node.visible = on

    def _update_scene(self, start: float) -> None:
        _, lf = self.role_window("leader", start)
        _, ff = self.role_window("follower", start)
        if "x0" in lf and len(lf["x0"]):
            self.handle.position = tuple(self.leader_origin + _xyz(lf["x0"][-1]))
            active = len(lf.get("alpha", [])) and np.any(lf["alpha"][-1] > 0)
            self.handle.color = (214, 39, 40) if active else (31, 119, 180)
        if "xr" in ff and len(ff["xr"]):
            pts = np.array([self.follower_origin + _xyz(x) for x in ff["xr"][-self.trail_n - 1 :]])
            self.effector.position = tuple(pts[-1])
            self.desired.position = tuple(self.follower_origin + _xyz(ff["x2"][-1]))
            if "x0_rx" in ff and np.isfinite(ff["x0_rx"][-1]).all():  # the leader as the follower sees it
                self.received.position = tuple(self.follower_origin + _xyz(ff["x0_rx"][-1]))
            active = len(ff.get("v_fc", [])) and np.any(ff["v_fc"][-1] != 0)
            self.effector.color = (214, 39, 40) if active else (44, 160, 44)
            if len(pts) >= 2:
                seg = np.stack([pts[:-1], pts[1:]], axis=1)
                pad = np.repeat(seg[:1], self.trail_n - len(seg), axis=0) if len(seg) < self.trail_n else seg[:0]
                self.trail.points = np.concatenate([pad, seg[-self.trail_n :]]).astype(np.float32)
        env = (self.store.meta.get("follower") or {}).get("environment")
        if isinstance(env, dict) and env.get("kind") == "wall" and not self.wall.visible:
            self.wall.position = tuple(self.follower_origin + np.array([float(env.get("position", 0.0)), 0.0, 0.0]))
            self.wall.visible = True

    def _update_text(self, start: float) -> None:
        meta = dict(self.store.meta)
        lines = [
            "| process | alive | stabilizer | rate | ticks | p99 lateness | rx / lost / late / dup / bad |",
            "|---|---|---|---|---|---|---|",
        ]
        for role in ("leader", "follower", "netem", "dashboard"):
            m = meta.get(role, {})
            loop = m.get("loop") or {}
            link = m.get("link") or {}
            rate = f"{1 / m['dt']:.0f} Hz" if m.get("dt") else ""
            p99 = f"{loop['lateness_p99_s'] * 1e3:.2f} ms" if "lateness_p99_s" in loop else ""
            counts = ("accepted", "lost", "stale", "duplicate", "malformed")
            lk = " / ".join(str(link.get(c, "")) for c in counts) if link else ""
            lines.append(
                f"| {role} | {'yes' if self.alive.get(role) else 'no'} | {m.get('stabilizer', '')} | {rate} "
                f"| {m.get('ticks', '')} | {p99} | {lk} |"
            )
        lines.append(
            f"\nDashboard update rate: **{self.update_hz:.1f} Hz**, window {self.window:g} s, "
            f"session `{self.keys.session}`, telemetry refused (bad tag): "
            f"{self.telemetry_refused}"
        )
        if self.player is not None:
            p = self.player
            state = "playing" if p.playing and p.cursor < p.duration else "paused"
            self.replay_md.content = f"**{p.cursor:.1f} s** of {p.duration:.1f} s, {state}, ×{p.speed:g}"
        self.status_md.content = "\n".join(lines)
        # Statistics of the chosen series.
        title, label = self.stat_dd.value.split(" / ", 1)
        spec = next(s for s in PLOTS[title] if s[0] == label)
        _, v = self.series(spec[1], spec[2], spec[3], start)
        v = v[np.isfinite(v)]
        if len(v):
            self.stats_md.content = (
                f"**{label}** over {self.window:g} s: min {v.min():.4g}, max {v.max():.4g}, "
                f"mean {v.mean():.4g}, RMS {math.sqrt(float(np.mean(v * v))):.4g}"
            )
        # Alerts: a negative margin, drift above the threshold (at most one per 5 s each).
        _, lf = self.role_window("leader", start)
        _, ff = self.role_window("follower", start)
        if "margin" in lf and len(lf["margin"]) and np.nanmin(lf["margin"][-10:]) < -1e-9:
            self._alert("margin", "Leader margin negative", "The leader invariant went below zero.")
        if "drift" in ff and len(ff["drift"]) and np.nanmax(np.abs(ff["drift"][-1])) > self.drift_alert:
            self._alert(
                "drift",
                "Drift above threshold",
                f"|Δx| = {np.nanmax(np.abs(ff['drift'][-1])):.3f} m > {self.drift_alert:g} m",
            )

    def _alert(self, key: str, title: str, body: str) -> None:
        now = time.monotonic()
        if now - self.last_alert.get(key, -math.inf) >= 5.0:
            self.last_alert[key] = now
            self.notify_all(title, body, "yellow")

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=2.0)
        if self.player is not None:
            self.player.close()
        if self.token_alive is not None:
            self.token_alive.undeclare()


def stabilizer_color(name: str) -> str:
    """The plot colour of a stabilizer, as in the study figures (:data:`tbps_teleop.core.stabilizers.COLORS`)."""
    return STABILIZER_COLORS.get(name, "#17becf")


def _interp(t_out: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    if len(t) == 0:
        return np.full(len(t_out), np.nan)
    if len(t) == 1:
        return np.full(len(t_out), v[0])
    return np.interp(t_out, t, v, left=v[0], right=v[-1])


def _xyz(x: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    n = min(3, len(x))
    out[:n] = x[:n]
    return out


def load_token(path: str | None) -> str | None:
    """The control token: the first line of ``path`` if given, else ``$TELEOP_TOKEN``
    (never a command-line value: those are visible in ``ps``); None if neither.

    Raises:
        ConfigError: unreadable or empty token file (names the file).
    """
    if path is None:
        return os.environ.get(ENV_TOKEN) or None
    try:
        text = Path(path).read_text().strip()
    except OSError as e:
        raise ConfigError(f"--token-file {path}: {e.strerror or e}") from None
    if not text:
        raise ConfigError(f"--token-file {path}: empty (write the token on its first line)")
    return text.splitlines()[0].strip()


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or entry_parser("teleop-dashboard", __doc__ or "")
    p.add_argument("--session", default="default", help="session name")
    p.add_argument("--host", default="127.0.0.1", help="bind address (0.0.0.0: public, needs a control token)")
    p.add_argument("--port", type=int, default=8080, help="HTTP port (0: any free port)")
    p.add_argument(
        "--token-file",
        metavar="FILE",
        help=f"file holding the token that controls need when bound publicly (or ${ENV_TOKEN})",
    )
    p.add_argument("--rate", type=float, default=25.0, help="plot update rate, Hz (20-30)")
    add_zenoh_args(p, listen=False)
    add_key_args(p)
    p.add_argument(
        "--compare", metavar="SESSION", help="overlay a second session (teleop demo --compare); controls reach both"
    )
    p.add_argument("--names", metavar="A,B", help="legend names of the two sessions (default: their stabilizers)")
    p.add_argument(
        "--replay",
        nargs="+",
        metavar="PATH",
        help="play recordings instead of live telemetry (no Zenoh): --record files, or a directory "
        "with leader.rec / follower.rec; two directories are overlaid to compare",
    )
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="do not print the URL")
    p.set_defaults(func=cmd_dashboard)
    return p


def cmd_dashboard(args: argparse.Namespace) -> int:
    public = args.host not in ("127.0.0.1", "localhost", "::1")
    token = load_token(args.token_file)
    if public and not token:
        raise ConfigError(
            f"--host {args.host} is public: give a control token (--token-file FILE or ${ENV_TOKEN}) "
            "so that only you can change the system"
        )
    if not 1.0 <= args.rate <= 60.0:
        raise ConfigError(f"--rate {args.rate}: must be in [1, 60] Hz")
    keys = Keys(args.session)
    replay = recordings(args.replay) if args.replay else None  # checked before anything starts
    _, connect = endpoints("dashboard", args)  # an observer: connects, never listens
    conf = zenoh_config((), connect, args.zenoh_config)
    auth = session_auth(args, keys.session, connect) if replay is None else None
    stop, restore_signals = stop_on_signals()
    session = server = dash = None
    try:
        if replay is None:
            session = open_session(conf)
        try:
            server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
        except OSError as e:
            raise ConfigError(f"--port {args.port}: {e.strerror or e}") from None
        server.gui.set_panel_label(f"teleop {args.session}")
        if args.names:
            names = tuple(args.names.split(","))
        elif replay is not None:
            names = tuple(stabilizer_of(r) for r in replay) + ("",) * (2 - len(replay))
            if len(replay) == 2 and names[0] == names[1]:
                names = (f"{names[0]} (1)", f"{names[1]} (2)")
        else:
            names = (args.session, args.compare or "")
        if len(names) != 2:
            raise ConfigError(f"--names {args.names}: give two names, A,B")
        dash = Dashboard(
            session,
            keys,
            server,
            token if public else None,
            rate=args.rate,
            auth=auth,
            replay=replay,
            compare=Keys(args.compare) if args.compare else None,
            names=names,
        )  # type: ignore[arg-type]
        if not args.quiet:
            print(f"teleop dashboard: http://{args.host}:{server.get_port()}/ (session {args.session!r})", flush=True)
        end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while not stop.wait(0.2) and time.monotonic() < end:
            pass
    finally:
        if dash is not None:
            dash.close()
        if server is not None:
            server.stop()
        if session is not None:
            session.close()
        restore_signals()
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return cmd_dashboard(args)
    except ConfigError as e:
        print(f"teleop dashboard: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
