"""Device models: the operator's hand, exogenous force profiles, the follower robot
and its environments. Every model is n-DoF (last array axis), SI units, batchable
(leading axes), and free of clocks and I/O: the caller passes the period.

Sign conventions: a positive force on the operator (``f0``) opposes positive hand
motion; a positive environment force ``f3`` opposes positive robot motion, so
``f3·v3 > 0`` means the robot delivers energy to the environment.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from tbps_teleop.core.compiler import Array, kernel
from tbps_teleop.core.stabilizers.base import maximum, minimum

# --------------------------------------------------------------------------- operator


@dataclass(frozen=True)
class OperatorParams:
    """Operator hand admittance ``Z_h⁻¹ = s/(m s² + b s + k)`` (paper Table I).

    Attributes:
        mass: Hand mass ``m``, kg.
        damping: Hand damping ``b``, Ns/m.
        stiffness: Hand stiffness ``k``, N/m.
    """

    mass: float = 0.5
    damping: float = 50.0
    stiffness: float = 10.0


class OperatorState(NamedTuple):
    """Hand position ``x0`` (m) and velocity ``v0`` (m/s), shaped ``(..., dof)``."""

    x: Array
    v: Array


def operator_init(shape: tuple[int, ...]) -> OperatorState:
    """The hand at rest at the origin."""
    return OperatorState(np.zeros(shape), np.zeros(shape))


@kernel
def hand_element(
    mass: float, damping: float, stiffness: float, x: float, v: float, f_star: float, f0: float, dt: float
) -> tuple[float, float]:
    """One period ``dt`` (s) of the hand ``m·a0 + b·v0 + k·x0 = f* − f0`` for one element:
    position (m) and velocity (m/s) after it (:func:`operator_step`)."""
    v = (v + dt * (f_star - f0 - stiffness * x) / mass) / (1.0 + dt * damping / mass)
    return x + dt * v, v


@kernel
def end_stop(x: float, v: float, reach: float) -> tuple[float, float]:
    """A device's mechanical end stops at ``±reach`` (m from the workspace centre): a
    handle driven past one stops on it (position held there, velocity zero); ``reach =
    inf`` is no stop (and changes nothing, to the bit)."""
    if x > reach:
        return reach, 0.0
    if x < -reach:
        return -reach, 0.0
    return x, v


@kernel
def hand_batch(
    mass: float,
    damping: float,
    stiffness: float,
    x: Array,
    v: Array,
    f_star: Array,
    f0: Array,
    dt: float,
    reach: float,
    out: Array,
) -> None:
    """:func:`hand_element` then :func:`end_stop` over flat arrays; ``out`` is ``(2, n)``:
    position, velocity."""
    for i in range(x.shape[0]):
        xi, vi = hand_element(mass, damping, stiffness, x[i], v[i], f_star[i], f0[i], dt)
        out[0, i], out[1, i] = end_stop(xi, vi, reach)


def operator_step(p: OperatorParams, s: OperatorState, f_star: Array, f0: Array, dt: float) -> OperatorState:
    """Integrate ``m·a0 + b·v0 + k·x0 = f* − f0`` over one period ``dt`` (s).

    Semi-implicit Euler with the damping taken implicitly, unconditionally stable for
    ``b ≥ 0``::

        v' = (v + dt·(f* − f0 − k·x)/m) / (1 + dt·b/m),   x' = x + dt·v'

    Args:
        f_star: Exogenous (muscle) force ``f*``, N.
        f0: Force rendered by the device, N (positive opposes positive motion).
    """
    b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (s.x, s.v, f_star, f0)))
    flat = [np.ascontiguousarray(a).reshape(-1) for a in b]
    out = np.empty((2, flat[0].size))
    hand_batch(p.mass, p.damping, p.stiffness, *flat, float(dt), math.inf, out)
    return OperatorState(out[0].reshape(b[0].shape), out[1].reshape(b[0].shape))


# --------------------------------------------------------------------------- forces

ForceKind = Literal["sines", "square", "impulse", "axes", "presses", "trace", "zero"]


@dataclass(frozen=True)
class ForceProfile:
    """Exogenous operator force ``f*(t)``, N.

    Kinds (``A`` = ``amplitude``):

    * ``sines``: ``A·(sin(0.5 t) + cos(5 t))`` (paper Table I, ``A = 100 N``); axis
      ``i`` of an n-DoF hand is shifted by ``i·π/3`` in phase.
    * ``square``: aperiodic square wave ``±A``, each level held for a duration drawn
      uniformly in ``[hold_min, hold_max]`` s from ``seed`` (independent per axis).
    * ``impulse``: ``A`` on every axis for ``width`` s starting at ``start`` s, else 0.
    * ``axes``: the Sec. V sequence: ``segment`` s per axis in ``order`` (indices of
      X, Y, Z, rot X, rot Y, rot Z), each a sine ``A·sin(2π·frequency·t)``; others zero.
    * ``presses``: reach, press and withdraw, repeatedly, on the first axis: from
      ``start`` s, every ``segment`` s a press of ``width`` s, ``A`` held between
      raised-cosine edges of ``width/4`` each; 0 between presses and on the other axes.
    * ``trace``: columns ``t, f_0 .. f_{dof−1}`` from ``path`` (``.csv`` or ``.npy``),
      linearly interpolated, held outside the recorded span.
    * ``zero``: no force.
    """

    kind: ForceKind = "sines"
    amplitude: float = 100.0
    hold_min: float = 1.0
    hold_max: float = 4.0
    seed: int = 0
    start: float = 1.0
    width: float = 0.1
    segment: float = 10.0
    frequency: float = 0.5
    order: tuple[int, ...] = (0, 1, 2, 3, 4)
    path: str | None = None

    def __call__(self, t: Array | float, dof: int) -> Array:
        """Force at times ``t`` (s): shape ``(*t.shape, dof)``."""
        t = np.asarray(t, dtype=float)
        tt = t[..., None]
        a = self.amplitude
        if self.kind == "sines":
            ph = np.arange(dof) * (math.pi / 3.0)
            return a * (np.sin(0.5 * tt + ph) + np.cos(5.0 * tt + ph))
        if self.kind == "square":
            return np.stack([self._square(t, axis) for axis in range(dof)], axis=-1)
        if self.kind == "impulse":
            on = (tt >= self.start) & (tt < self.start + self.width)
            return np.where(on, a, 0.0) * np.ones(dof)
        if self.kind == "axes":
            out = np.zeros((*t.shape, dof))
            seg = np.floor(t / self.segment).astype(int)
            wave = a * np.sin(2.0 * math.pi * self.frequency * t)
            for i, axis in enumerate(self.order):
                if axis < dof:
                    out[..., axis] = np.where(seg == i, wave, 0.0)
            return out
        if self.kind == "presses":
            out = np.zeros((*t.shape, dof))
            tau = np.mod(t - self.start, self.segment)
            edge = self.width / 4.0
            up = np.clip(tau / edge, 0.0, 1.0)
            down = np.clip((self.width - tau) / edge, 0.0, 1.0)
            shape = 0.5 - 0.5 * np.cos(np.pi * np.minimum(up, down))
            out[..., 0] = np.where((t >= self.start) & (tau < self.width), a * shape, 0.0)
            return out
        if self.kind == "trace":
            data = load_trace(self.path)
            if data.shape[1] - 1 < dof:
                raise ValueError(f"force trace {self.path} has {data.shape[1] - 1} axes, need {dof}")
            cols = [np.interp(t, data[:, 0], data[:, 1 + i]) for i in range(dof)]
            return np.stack(cols, axis=-1)
        if self.kind == "zero":
            return np.zeros((*t.shape, dof))
        raise ValueError(f"unknown force kind {self.kind!r}")

    def at_ticks(self, k0: int, n: int, period: float, dof: int) -> Array:
        """Force at ticks ``k0 … k0 + n − 1`` of a side ticking every ``period`` s, ``(n,
        dof)``: ``f*(k·period)``, the tick times the simulator and a live leader share (to
        the bit: a time an ulp apart gives a force an ulp apart, which the PCs amplify)."""
        return self((k0 + np.arange(n)) * period, dof)

    def _square(self, t: Array, axis: int) -> Array:
        t_end = float(np.max(t, initial=0.0)) + self.hold_max
        need = int(t_end / max(self.hold_min, 1e-6)) + 2
        # Cached, and grown in powers of two: a live leader asks one tick at a time.
        edges = _square_edges(self.seed, axis, self.hold_min, self.hold_max, 1 << max(need - 1, 1).bit_length())
        level = np.searchsorted(edges, t, side="right") - 1
        return np.where(level % 2 == 0, self.amplitude, -self.amplitude)


@functools.lru_cache(maxsize=64)
def _square_edges(seed: int, axis: int, hold_min: float, hold_max: float, n: int) -> Array:
    """Switching times (s) of one axis of the aperiodic square wave: its first ``n`` holds.

    The uniform draws of a seeded generator are prefix-stable, so a longer table only
    appends edges; the wave at any time is the same whatever ``n``.
    """
    rng = np.random.default_rng([seed, axis])
    edges = np.concatenate([[0.0], np.cumsum(rng.uniform(hold_min, hold_max, n))])
    edges.setflags(write=False)
    return edges


def load_trace(path: str | None) -> Array:
    """A 2-D float table from ``path`` (``.npy`` or comma/space separated text).

    Read once per file version (path, mtime, size): a live tick or a netem decision may
    ask for it every time. The returned array is read-only.
    """
    if path is None:
        raise ValueError("trace needs a path")
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"trace file not found: {p}")
    st = p.stat()
    return _read_trace(str(p.resolve()), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=32)
def _read_trace(path: str, mtime_ns: int, size: int) -> Array:
    p = Path(path)
    data = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None)
    data = np.atleast_2d(np.asarray(data, dtype=float))
    if data.shape[0] < 2 or data.shape[1] < 2 or not np.all(np.diff(data[:, 0]) > 0):
        raise ValueError(f"trace {p}: need >= 2 rows, >= 2 columns and increasing times in column 0")
    data.setflags(write=False)
    return data


# --------------------------------------------------------------------------- environment

EnvKind = Literal["spring_damper", "wall", "free", "operator"]


@dataclass(frozen=True)
class EnvironmentParams:
    """The follower's environment, ``f3`` as a function of robot motion.

    Kinds:

    * ``spring_damper``: ``f3 = K_e·x3 + B_e·v3 + M_e·a3`` (paper Table I: ``Z_e =
      B_e + 80/s``, read as ``K_e = 80 N/m``). Any sign of ``B_e``: ``B_e < 0`` is an
      assistive (active) environment.
    * ``wall``: a stiff unilateral wall at ``position`` (m) on every axis:
      ``f3 = max(K_e·δ + B_e·v3, 0)`` while penetrating ``δ = x3 − position > 0``, else 0
      (a wall pushes, never pulls).
    * ``free``: ``f3 = 0``.
    * ``operator``: a second operator resisting at the follower: a hand impedance
      ``f3 = K_e·(x3 − a) + B_e·v3`` about an anchor ``a`` that yields towards ``x3``
      with time constant ``yield_tau`` (s), so resistance is felt mostly in motion.

    Attributes:
        kind: One of the kinds above.
        stiffness: ``K_e``, N/m.
        damping: ``B_e``, Ns/m.
        mass: ``M_e``, kg (``spring_damper`` only; ``a3`` is the backward difference).
        position: Wall position, m.
        yield_tau: Anchor time constant of ``operator``, s.
    """

    kind: EnvKind = "spring_damper"
    stiffness: float = 80.0
    damping: float = 12.0
    mass: float = 0.0
    position: float = 0.5
    yield_tau: float = 2.0


class RobotState(NamedTuple):
    """Velocity-controlled follower robot and environment state, ``(..., dof)``.

    Attributes:
        x: Robot position ``x3``, m.
        v: Velocity applied over the last period ``v3``, m/s.
        v_prev: The one before, m/s (for ``a3``).
        anchor: Anchor of the ``operator`` environment, m.
    """

    x: Array
    v: Array
    v_prev: Array
    anchor: Array


def robot_init(shape: tuple[int, ...]) -> RobotState:
    """The robot at rest at the origin."""
    return RobotState(*(np.zeros(shape) for _ in RobotState._fields))


#: Environment kinds by code, as the compiled kernels take them.
ENV_KINDS: tuple[str, ...] = ("spring_damper", "wall", "free", "operator")


@kernel
def env_force(
    kind: int,
    stiffness: float,
    damping: float,
    mass: float,
    position: float,
    x: float,
    v: float,
    v_prev: float,
    anchor: float,
    dt: float,
) -> float:
    """Measured environment force ``f3`` (N) of one element at the start of a follower
    tick (kinds by :data:`ENV_KINDS` code; equations in :class:`EnvironmentParams`)."""
    if kind == 0:
        f = stiffness * x + damping * v
        return f if mass == 0.0 else f + mass * ((v - v_prev) / dt)
    if kind == 1:
        depth = x - position
        return maximum(stiffness * depth + damping * v, 0.0) if depth > 0 else 0.0
    if kind == 3:
        return stiffness * (x - anchor) + damping * v
    return 0.0


@kernel
def env_step(
    kind: int, yield_tau: float, x: float, v: float, anchor: float, v3: float, dt: float
) -> tuple[float, float, float, float]:
    """Apply the commanded velocity ``v3`` (m/s) to one element for one period (ideal
    tracking): ``(x3, v3, v_prev, anchor)`` after it (m, m/s, m/s, m)."""
    x = x + dt * v3
    if kind == 3:
        anchor = anchor + (x - anchor) * minimum(1.0, dt / yield_tau)
    return x, v3, v, anchor


@kernel
def env_force_batch(kind: int, p: Array, s: Array, dt: float, out: Array) -> None:
    """:func:`env_force` over flat arrays: ``p`` is ``(4, n)`` (stiffness, damping, mass,
    position), ``s`` the robot state ``(4, n)`` (:class:`RobotState` order)."""
    for i in range(out.shape[0]):
        out[i] = env_force(kind, p[0, i], p[1, i], p[2, i], p[3, i], s[0, i], s[1, i], s[2, i], s[3, i], dt)


@kernel
def env_step_batch(kind: int, yield_tau: float, s: Array, v3: Array, dt: float, out: Array) -> None:
    """:func:`env_step` over flat arrays: ``s`` and ``out`` are robot states ``(4, n)``."""
    for i in range(v3.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i] = env_step(kind, yield_tau, s[0, i], s[1, i], s[3, i], v3[i], dt)


@dataclass(frozen=True)
class Environment:
    """Batched environment: like :class:`EnvironmentParams`, with array parameters.

    ``stiffness``, ``damping``, ``mass``, ``position`` broadcast against the robot
    state (e.g. shape ``(batch, 1)`` for one value per trial).
    """

    kind: EnvKind
    stiffness: Array | float
    damping: Array | float
    mass: Array | float
    position: Array | float
    yield_tau: float = 2.0

    @classmethod
    def stack(cls, params: list[EnvironmentParams]) -> Environment:
        """One batched environment from per-trial parameters (same ``kind``)."""
        kinds = {p.kind for p in params}
        if len(kinds) != 1:
            raise ValueError(f"a batch needs one environment kind, got {sorted(kinds)}")
        taus = {p.yield_tau for p in params}
        if len(taus) != 1:
            raise ValueError("a batch needs one environment yield_tau")

        def col(name: str) -> Array:
            return np.array([getattr(p, name) for p in params], dtype=float)[:, None]

        return cls(
            kind=params[0].kind,
            stiffness=col("stiffness"),
            damping=col("damping"),
            mass=col("mass"),
            position=col("position"),
            yield_tau=params[0].yield_tau,
        )

    @functools.cached_property
    def code(self) -> int:
        """The kind's code (:data:`ENV_KINDS`)."""
        if self.kind not in ENV_KINDS:
            raise ValueError(f"unknown environment kind {self.kind!r}")
        return ENV_KINDS.index(self.kind)

    def params(self, shape: tuple[int, ...]) -> Array:
        """``stiffness, damping, mass, position`` broadcast to ``shape``, ``(4, *shape)``."""
        return np.stack(
            [
                np.broadcast_to(np.asarray(a, dtype=np.float64), shape)
                for a in (self.stiffness, self.damping, self.mass, self.position)
            ]
        )

    def force(self, s: RobotState, dt: float) -> Array:
        """Measured environment force ``f3`` (N) at the start of a follower tick."""
        shape = np.shape(s.x)
        st = np.stack([np.broadcast_to(a, shape) for a in s]).reshape(4, -1)
        out = np.empty(st.shape[1])
        env_force_batch(self.code, self.params(shape).reshape(4, -1), np.ascontiguousarray(st), float(dt), out)
        return out.reshape(shape)

    def step(self, s: RobotState, v3: Array, dt: float) -> RobotState:
        """Apply the commanded velocity ``v3`` (m/s) for one period (ideal tracking)."""
        shape = np.shape(s.x)
        st = np.ascontiguousarray(np.stack([np.broadcast_to(a, shape) for a in s]).reshape(4, -1))
        out = np.empty_like(st)
        v = np.ascontiguousarray(np.broadcast_to(np.asarray(v3, dtype=np.float64), shape)).reshape(-1)
        env_step_batch(self.code, self.yield_tau, st, v, float(dt), out)
        return RobotState(*(r.reshape(shape) for r in out))
