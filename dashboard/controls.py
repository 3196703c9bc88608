"""What the dashboard sends: netem settings (the proxy's queryable) and the gizmo target
of the simulated hand, each on its own key, signed; and who may send them.

Bound publicly (``--host`` not loopback), every control needs the control token, typed
once per browser in "Unlock"; the check is made on the server for every action
(:meth:`Controls.allowed`). Viewing, and the CSV of the window, stay open.
"""

from __future__ import annotations

import json
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
import viser
import zenoh

from tbps_teleop.dashboard.buffers import Store
from tbps_teleop.runtime.auth import Authenticator, seal_request
from tbps_teleop.runtime.link import Keys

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


class Controls:
    """Each page's controls and what they send.

    Args:
        store: The buffers (the proxy's running settings come from its statistics).
        session: The Zenoh session (None when replaying: nothing is sent).
        sessions: The sessions controlled, with their authenticators (compare mode: two;
            the network controls reach both proxies).
        token: The control token (None: controls open).
        target: The gizmo's position in the leader's frame, m.
        csv: The CSV of the current window.
    """

    def __init__(
        self,
        store: Store,
        session: zenoh.Session | None,
        sessions: list[tuple[Keys, Authenticator]],
        token: str | None,
        target: Callable[[], np.ndarray],
        csv: Callable[[], str],
    ) -> None:
        self.store, self.session, self.sessions, self.token = store, session, sessions, token
        self.target, self.csv = target, csv
        self.clients: dict[int, ClientState] = {}
        self.drive: dict[str, Any] = {"enabled": False, "k": 200.0}
        keys, self.auth = sessions[0]
        self.target_pub = session.declare_publisher(keys.target()) if session is not None else None

    def add_page(self, client: viser.ClientHandle) -> ClientState:
        """The state of a new page (locked when a token is required)."""
        state = ClientState(unlocked=self.token is None)
        self.clients[client.client_id] = state
        return state

    def build(self, client: viser.ClientHandle, state: ClientState) -> None:
        """The page's controls: CSV, the netem sliders of each direction (at the proxy's
        running settings), blackout, the gizmo drive; with a token, the unlock box."""
        public = self.token is not None
        g = client.gui
        with g.add_folder("Controls"):
            if public:
                tok = g.add_text("Token", "", hint="this dashboard's control token (--token-file, $TELEOP_TOKEN)")
                unlock = g.add_button("Unlock controls")
            csv = g.add_button("Download CSV of the window")
            csv.on_click(lambda e: self.send_csv(e.client))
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
                        h.on_update(lambda e, d=d, key=key, h=h: self.send_netem(e.client, d, key, h.value))
                state.netem, state.shown = ctl, running
                blackout = g.add_button("Blackout 0.5 s", color="red", disabled=public)
                blackout.on_click(lambda e: self.query(e.client, {"blackout": {"duration": 0.5}}))
            with g.add_folder("Drive the leader"):
                drive = g.add_checkbox("Hand follows the gizmo", False, disabled=public)
                stiff = g.add_slider("Virtual spring (N/m)", 10, 1000, 10, 200, disabled=public)
                drive.on_update(lambda e: self.send_target(e.client, drive.value, stiff.value))
                stiff.on_update(lambda e: self.send_target(e.client, drive.value, stiff.value))
        if not public:
            return
        controls = [h for d in ctl.values() for h in d.values()] + [blackout, drive, stiff]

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

    def send_netem(self, client: viser.ClientHandle | None, d: str, key: str, value: float) -> None:
        """One slider moved: change only what it shows (the rest of the proxy's settings stay)."""
        if client is None:  # set by the server (following the proxy), not by a user
            return
        st = self.clients.get(client.client_id)
        if st is not None:
            st.touched = time.monotonic()
        self.query(client, {d: netem_update(key, value, self.netem_settings(), d)})

    def follow_netem(self) -> None:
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

    def query(self, client: viser.ClientHandle | None, update: dict[str, Any]) -> None:
        """Send ``update`` to every controlled session's proxy and show its answer."""
        if not self.allowed(client) or self.session is None:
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

    def send_target(self, client: viser.ClientHandle | None, enabled: bool, stiffness: float) -> None:
        """The drive box or spring moved: publish the target with the new settings."""
        if not self.allowed(client):
            return
        self.drive = {"enabled": bool(enabled), "k": float(stiffness)}
        self.publish_target()

    def gizmo_moved(self, event: Any) -> None:
        """The gizmo was dragged: publish the target while the drive is on."""
        if self.drive["enabled"] and self.allowed(event.client):
            self.publish_target()

    def publish_target(self) -> None:
        """The gizmo target (m, leader frame) and the drive settings, signed, on the
        leader's target key."""
        if self.target_pub is None:
            return
        body = msgpack.packb({"v": 2, "x": self.target().tolist(), **self.drive, "ts": time.time()})
        self.target_pub.put(self.auth.seal("target", body))

    def send_csv(self, client: viser.ClientHandle | None) -> None:
        """Download the window's CSV in ``client``'s browser."""
        if client is None:
            return
        client.send_file_download("teleop-window.csv", self.csv().encode(), save_immediately=True)
