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
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import viser
import zenoh

from tbps_teleop.core.config import ConfigError
from tbps_teleop.dashboard.buffers import Store
from tbps_teleop.dashboard.controls import ClientState, Controls
from tbps_teleop.dashboard.ingest import Ingest
from tbps_teleop.dashboard.plots import (
    COMPARE,
    PLOTS,
    PLOTS_WIDTH,
    PLOTS_WIDTH_NARROW,
    TABS,
    WINDOWS,
    Frame,
    Plots,
    compare_specs,
    window_csv,
)
from tbps_teleop.dashboard.replay import Replay, recordings, stabilizer_of, title_of
from tbps_teleop.dashboard.scene import Scene
from tbps_teleop.dashboard.status import StatusView
from tbps_teleop.runtime.args import entry_parser
from tbps_teleop.runtime.auth import Authenticator, add_key_args, session_auth
from tbps_teleop.runtime.link import Keys, add_zenoh_args, endpoints, open_session, session_config
from tbps_teleop.runtime.signals import stop_on_signals, wait_until_stopped

#: Environment variable holding the control token (alternative to ``--token-file``).
ENV_TOKEN = "TELEOP_TOKEN"
#: Frames per 3D-scene update (software WebGL renders each change).
SCENE_EVERY = 3
#: The replay speeds offered, multiples of real time.
SPEEDS = ("0.25", "0.5", "1", "2", "4")


class Dashboard:
    """The app: zenoh in (:class:`~tbps_teleop.dashboard.ingest.Ingest`), the store
    (:class:`~tbps_teleop.dashboard.buffers.Store`), viser out (the plots, the 3D
    scene and the status text), and the controls each page may send
    (:class:`~tbps_teleop.dashboard.controls.Controls`); a render loop at ``rate`` Hz
    draws a frame while a page is open.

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
        names: The two sessions' legend names when compared.
        speed: Replay speed at start, a multiple of real time.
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
        speed: float = 1.0,
    ) -> None:
        self.session, self.keys, self.server, self.rate = session, keys, server, rate
        auth = auth if auth is not None else Authenticator(keys.session)
        sessions = [(keys, auth)] + ([(compare, Authenticator(compare.session, auth.key))] if compare else [])
        self.store = Store()
        watched = lambda: bool(server.get_clients())  # noqa: E731
        self.player = Replay(self.store, replay, COMPARE, watched) if replay is not None else None
        if self.player is not None:
            self.player.speed = speed
        compared = compare is not None or (replay is not None and len(replay) == 2)
        specs = {t: compare_specs(ss, names) if compared else ss for t, ss in PLOTS.items()}
        self.paused = False
        self.axis = 0
        self.updates = 0
        self.update_hz = 0.0
        self.running = True
        self.seen = -1  # samples in the store at the last frame drawn
        self.plots = Plots(server.gui, specs, compared, names)
        self.scene = Scene(server, self.on_gizmo)
        self.controls = Controls(
            self.store,
            session,
            sessions,
            token,
            self.scene.target,
            lambda: window_csv(self.store, self.plots.window, time.monotonic()),
        )
        self.ingest = Ingest(
            self.store,
            {"": sessions[0][1], COMPARE: sessions[-1][1]},
            lambda: bool(self.controls.clients),
            self.notify_all,
            keys.session,
        )
        self.status = self.build_gui()
        self.token_alive = None
        if session is not None:
            session.declare_subscriber(keys.telemetry("*"), self.ingest.on_telemetry)
            session.liveliness().declare_subscriber(keys.alive("*"), self.ingest.on_alive, history=True)
            self.token_alive = session.liveliness().declare_token(keys.alive("dashboard"))
            if compare is not None:
                session.declare_subscriber(compare.telemetry("*"), lambda s: self.ingest.on_telemetry(s, COMPARE))
        if self.player is None:
            server.on_client_connect(self.on_connect)
        server.on_client_disconnect(lambda c: self.controls.clients.pop(c.client_id, None))
        self.thread = threading.Thread(target=self.loop, name="dashboard-update", daemon=True)
        self.thread.start()

    def on_gizmo(self, event: Any) -> None:
        """The gizmo moved (the scene calls this once it is built)."""
        self.controls.gizmo_moved(event)

    def on_connect(self, client: viser.ClientHandle) -> None:
        """A page opened: decode what arrived unwatched, then give it its controls."""
        self.scene.on_connect(client)
        state: list[ClientState] = []
        self.ingest.page_opened(lambda: state.append(self.controls.add_page(client)))
        self.controls.build(client, state[0])

    def notify_all(self, title: str, body: str, color: str = "blue") -> None:
        """A notice on every open page."""
        for c in self.server.get_clients().values():
            with contextlib.suppress(Exception):  # a client that just left
                c.add_notification(title=title, body=body, color=color, auto_close_seconds=5.0)  # type: ignore[arg-type]

    def build_gui(self) -> StatusView:
        """The plots docked left, one tab each of :data:`TABS`; on the right the view
        options, the statistics, the status and (replaying) the player."""
        gui = self.server.gui
        gui.configure_theme(control_width="medium", show_logo=False)
        panel = gui.add_panel()  # the plots: the main surface, docked left
        for tab, plots in TABS.items():
            with panel.add_tab(tab):
                for title in plots:
                    self.plots.add(title)
        panel.dock_left()
        panel.set_width(PLOTS_WIDTH)
        self.plots_panel = panel
        gui.main_panel.dock_right()  # view options, status and controls on the right
        tabs = gui.add_tab_group()
        with tabs.add_tab("View"):
            pause = gui.add_checkbox("Pause", False)
            pause.on_update(lambda _: setattr(self, "paused", pause.value))
            win = gui.add_dropdown("Window (s)", WINDOWS, initial_value="10")
            win.on_update(lambda _: self.plots.set_window(self.server, float(win.value)))
            axis = gui.add_dropdown("Axis", ("0", "1", "2", "3", "4", "5"), initial_value="0")
            axis.on_update(lambda _: setattr(self, "axis", int(axis.value)))
            scene = gui.add_checkbox("3D view", True)
            scene.on_update(lambda _: self.scene.show(scene.value))
            wide = gui.add_checkbox("Wide 3D view", False, hint="narrower plots, more room for the 3D view")
            wide.on_update(lambda _: self.plots_panel.set_width(PLOTS_WIDTH_NARROW if wide.value else PLOTS_WIDTH))
            self.wide_view = wide
            drift = gui.add_number("Drift alert (m)", 0.05, min=0.0, step=0.01)
            names = [f"{t} / {s[0]}" for t, ss in PLOTS.items() for s in ss if s[3] != "zero"]
            stat_dd = gui.add_dropdown("Statistics of", names, initial_value=names[0])
            stats_md = gui.add_markdown("")
        with tabs.add_tab("Status"):
            status_md = gui.add_markdown("waiting for telemetry…")
        replay_md = None
        if self.player is not None:
            with tabs.add_tab("Replay"):
                replay_md = self.build_replay(self.player)
        status = StatusView(status_md, stats_md, stat_dd, replay_md, self.notify_all)
        drift.on_update(lambda _: setattr(status, "drift_alert", float(drift.value)))
        return status

    def build_replay(self, player: Replay) -> Any:
        """Play/pause, speed and a time slider for ``player``; returns its markdown."""
        gui = self.server.gui
        play = gui.add_checkbox("Play", True)
        play.on_update(lambda _: setattr(player, "playing", bool(play.value)))
        speed = gui.add_dropdown("Speed", SPEEDS, initial_value=f"{player.speed:g}")
        speed.on_update(lambda _: setattr(player, "speed", float(speed.value)))
        slider = gui.add_slider("Time (s)", 0.0, max(player.duration, 0.1), 0.1, 0.0)
        slider.on_update(lambda _: player.seek(float(slider.value)))
        return gui.add_markdown("")

    def loop(self) -> None:
        """Draw a frame every ``1 / rate`` s while a page is open and not paused."""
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
                self.controls.follow_netem()
            except Exception as e:  # keep drawing whatever one frame did
                print(f"teleop dashboard: update error: {e!r}", file=sys.stderr)
            n_rate += 1
            if time.monotonic() - t_rate >= 1.0:
                self.update_hz = n_rate / (time.monotonic() - t_rate)
                t_rate, n_rate = time.monotonic(), 0

    def update(self) -> None:
        """Push one frame: plots, scene, status, statistics, alerts (skipped if no
        telemetry arrived since the last frame: nothing would change but the x axis)."""
        seen = sum(r.n for r in list(self.store.rings.values()))
        if seen == self.seen:
            return
        self.seen = seen
        frame = Frame(self.store, time.monotonic(), self.plots.window, self.axis)
        frames = self.plots.frames(frame)
        with self.server.atomic():
            self.plots.push(frames)
            if self.updates % SCENE_EVERY == 0 and self.scene.on:
                had_arm = self.scene.arm is not None
                self.scene.draw(frame, dict(self.store.meta))
                if self.scene.arm is not None and not had_arm:  # the arm needs room: the wide view
                    self.wide_view.value = True
                    self.plots_panel.set_width(PLOTS_WIDTH_NARROW)
        self.updates += 1
        if self.updates % max(1, int(self.rate / 2)) == 0:
            footer = (
                f"Dashboard update rate: **{self.update_hz:.1f} Hz**, window {self.plots.window:g} s, "
                f"session `{self.keys.session}`, telemetry refused (bad tag): {self.ingest.refused}"
            )
            presence = {role: self.ingest.presence.state(role) for role in self.ingest.presence.roles()}
            self.status.draw(frame, dict(self.store.meta), presence, footer, self.player)

    def close(self) -> None:
        """Stop the render loop, the player and the liveliness token."""
        self.running = False
        self.thread.join(timeout=2.0)
        if self.player is not None:
            self.player.close()
        if self.token_alive is not None:
            self.token_alive.undeclare()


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


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop dashboard`` on ``p``."""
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
    p.add_argument("--speed", choices=SPEEDS, default="1", help="replay speed at start (a multiple of real time)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="do not print the URL")
    p.set_defaults(func=cmd_dashboard)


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
    conf = session_config(args, (), connect)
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
        server.gui.set_panel_label(f"teleop {args.session}" if replay is None else f"teleop {title_of(replay)}")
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
            speed=float(args.speed),
        )  # type: ignore[arg-type]
        if not args.quiet:
            print(f"teleop dashboard: http://{args.host}:{server.get_port()}/ (session {args.session!r})", flush=True)
        wait_until_stopped(stop, args.duration)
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
    p = entry_parser("teleop-dashboard", __doc__ or "")
    add_args(p)
    args = p.parse_args(argv)
    try:
        return cmd_dashboard(args)
    except ConfigError as e:
        print(f"teleop dashboard: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
