"""The dashboard's plots: which series each tab shows, one frame's samples, and the
data each plot draws.

A plot's x axis is seconds before now, ``[−window, 0]``; each frame sends at most
:data:`MAX_POINTS` samples per series, interpolated onto the first series' times.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
import viser
import viser.uplot as up

from tbps_teleop.core.stabilizers import COLORS as STABILIZER_COLORS
from tbps_teleop.dashboard.buffers import Store

#: The window choices, s.
WINDOWS = ("5", "10", "30", "60")
MAX_POINTS = 200  # per series per frame
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")
ZERO = "#999999"
#: Width of the docked plots panel, px: the main surface at 1600 × 1000 and 1280 × 800.
PLOTS_WIDTH = 860
#: Width of the plots panel in the wide 3D view (the default with the arm), px.
PLOTS_WIDTH_NARROW = 460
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


class Frame:
    """One frame's view of the store: each role's samples of the last ``window`` s before
    ``now`` (dashboard clock), copied once however many plots read them.

    Args:
        store: The telemetry buffers.
        now: The frame's time, s (monotonic).
        window: Its length, s.
        axis: The selected degree of freedom.
    """

    def __init__(self, store: Store, now: float, window: float, axis: int = 0) -> None:
        self.store, self.now, self.window, self.axis = store, now, window, axis
        self.start = now - window
        self.cache: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}

    def role(self, role: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Times (s) and fields of ``role`` since the window's start."""
        win = self.cache.get(role)
        if win is None:
            win = self.cache[role] = self.store.ring(role).window(self.start)
        return win

    def series(self, role: str, name: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """Times (s, dashboard clock) and values of one plotted series (see :data:`TABS`
        for the kinds)."""
        if kind == "zero":
            return np.zeros(0), np.zeros((0, 1))
        t, f = self.role(role)
        v = f.get(name)
        if v is None or len(t) == 0:
            return t, np.zeros((len(t), 1))
        if kind == "all":
            return t, v[:, :3]
        a = min(self.axis, v.shape[1] - 1)
        col = v[:, a : a + 1]
        return (t, col - col[0]) if kind == "window" else (t, col)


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


class Plots:
    """The plot handles, by title, and what each frame sends them.

    Args:
        gui: The server's GUI API (the plots are added inside the caller's tab).
        specs: Title → series of each plot (:data:`PLOTS`, or :func:`compare_specs` of it).
        compared: Two sessions overlaid: one colour per stabilizer, a dash per quantity.
        names: The two sessions' names (their stabilizers) when compared.
    """

    def __init__(
        self, gui: Any, specs: dict[str, list[tuple[str, str, str, str]]], compared: bool, names: tuple[str, str]
    ) -> None:
        self.gui, self.specs, self.compared, self.names = gui, specs, compared, names
        self.window = 10.0
        self.handles: dict[str, Any] = {}

    def add(self, title: str) -> None:
        """Add the plot ``title`` where the GUI is (a tab of the plots panel)."""
        series = self.specs[title]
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
        self.handles[title] = self.gui.add_uplot(
            empty, tuple(ser), title=title, scales=self.x_scale(), legend=up.Legend(live=False), height=PLOT_HEIGHT
        )

    def x_scale(self) -> dict[str, up.Scale]:
        """The plots' x axis: seconds before now, ``[−window, 0]`` fixed. (An x range that
        follows the data is kept by the page relative to the data's extent, and a plot
        that updates while its tab is hidden has no extent: its range drifts off the data
        and the lines stay blank after the tab is shown again.)"""
        return {"x": up.Scale(time=False, auto=False, range=(-self.window, 0.0))}

    def set_window(self, server: viser.ViserServer, seconds: float) -> None:
        """Show the last ``seconds`` of telemetry in every plot."""
        self.window = seconds
        scales = self.x_scale()
        with server.atomic():
            for plot in self.handles.values():
                plot.scales = scales

    def frames(self, frame: Frame) -> dict[str, tuple[np.ndarray, ...]]:
        """Each plot's data for this frame: x (s before the frame's time) and one column
        per series; plots without samples are left out."""
        now = frame.now
        out = {}
        for title, series in self.specs.items():
            cols = [frame.series(role, name, kind) for _label, role, name, kind in series]
            base_t = cols[0][0]
            if len(base_t) == 0:
                continue
            if len(base_t) > MAX_POINTS:  # bound what each frame sends; always keep the newest sample
                base_t = base_t[:: -math.ceil(len(base_t) / MAX_POINTS)][::-1]
            ys = [interp(base_t, t, v[:, i]) for t, v in cols for i in range(v.shape[1])]
            n_ser = len(self.handles[title].series) - 1
            while len(ys) < n_ser:
                ys.append(np.full(len(base_t), np.nan))
            # uPlot cannot range NaN: missing samples are drawn as 0 (e.g. the margin of a side
            # without a PC), gaps before a series' first sample hold its first value.
            if title in MIN_SPAN:
                n_ser -= 1
            data = [np.nan_to_num(y, nan=0.0) for y in ys[:n_ser]]
            pad = span_series(title, data)
            out[title] = (base_t - now, *data, *([pad] if pad is not None else []))
        return out

    def push(self, frames: dict[str, tuple[np.ndarray, ...]]) -> None:
        """Send the frames (call inside the server's ``atomic()``)."""
        for title, data in frames.items():
            self.handles[title].data = tuple(np.ascontiguousarray(d, dtype=np.float64) for d in data)


def window_csv(store: Store, seconds: float, now: float) -> str:
    """The last ``seconds`` of every leader and follower series, one row per leader sample
    (``t_s``: s before ``now``); follower series are interpolated onto the leader's times.
    Columns are named as in every flat table: ``leader.margin``, ``leader.x0[0]``."""
    start = now - seconds
    rings = {role: store.ring(role) for role in ("leader", "follower")}
    tl, lf = rings["leader"].window(start)
    tf, ff = rings["follower"].window(start)
    cols: dict[str, np.ndarray] = {"t_s": tl - now}
    for prefix, t, fields in (("leader", tl, lf), ("follower", tf, ff)):
        vector = rings[prefix].per_dof
        for name, v in sorted(fields.items()):
            for i in range(v.shape[1]):  # the flat-table names of docs/formats.md
                col = f"{prefix}.{name}" + (f"[{i}]" if name in vector or v.shape[1] > 1 else "")
                cols[col] = v[:, i] if prefix == "leader" else interp(tl, t, v[:, i])
    out = io.StringIO()
    out.write(",".join(cols) + "\n")
    for row in zip(*cols.values(), strict=True):
        out.write(",".join(f"{x:.9g}" for x in row) + "\n")
    return out.getvalue()


def stabilizer_color(name: str) -> str:
    """The plot colour of a stabilizer, as in the study figures (:data:`tbps_teleop.core.stabilizers.COLORS`)."""
    return STABILIZER_COLORS.get(name, "#17becf")


def interp(t_out: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` sampled at ``t`` onto ``t_out`` (held at both ends; NaN where ``t`` is empty)."""
    if len(t) == 0:
        return np.full(len(t_out), np.nan)
    if len(t) == 1:
        return np.full(len(t_out), v[0])
    return np.interp(t_out, t, v, left=v[0], right=v[-1])
