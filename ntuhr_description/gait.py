"""Walking pattern generation: ZMP preview control, ZMP reference, swing feet, feasibility.

Pure core (numpy + scipy, no ROS). It implements the biped pattern generator of

    S. Kajita, F. Kanehiro, K. Kaneko, K. Fujiwara, K. Harada, K. Yokoi, H. Hirukawa,
    "Biped walking pattern generation by using preview control of zero-moment point",
    ICRA 2003, pp. 1620-1626,

on the cart-table model: the CoM moves at a constant height ``z_c`` and its ZMP is
``p = c - (z_c / g) * c''``. The jerk of the CoM is the input of a discrete linear system
``x[k+1] = A x[k] + B u[k]``, ``p[k] = C x[k]`` with ``x = (c, c', c'')`` per horizontal axis.
An optimal preview servo (Katayama et al. 1985) minimises
``sum Qe * (p - p_ref)^2 + R * du^2`` over an augmented incremental system; its gains come from
the discrete algebraic Riccati equation (``scipy.linalg.solve_discrete_are``):
``u[k] = -Gi * sum_{i<=k} (p[i] - p_ref[i]) - Gx x[k] - sum_{j=1..N} Gd[j] p_ref[k+j]``.

Conventions: footsteps are sole centres on the floor in the ``map`` (world) frame, x forward,
y left, yaw counter-clockwise [rad] (REP 103). Time is sampled on a fixed grid of ``dt_s``; one
sample of every array below is one control tick.

A step ``i`` of a pattern moves the foot ``steps[i].side`` to ``steps[i]``. It is a double
support phase (a fraction ``double_support_ratio`` of the period: both feet on the floor, the
ZMP reference moving linearly from where it was to the centre of the stance foot) followed by a
single support phase (the ZMP reference on the stance sole, the swing foot lifted on a sine
arch and carried to its target with a smooth min-jerk blend in x, y and yaw). After the last
step a final double support moves the ZMP to the middle of the two feet and holds it there
while the CoM settles. The start of every double support is a *safe point*: both feet are
down, which is where a new plan may replace the rest of the current one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
import scipy.linalg

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import Footstep
from ntuhr_description.errors import InfeasibleFootstep
from ntuhr_description.feet import WALKER_SOLE_CLEARANCE_M, FootstepLimits, sole_corners, soles_gap

GRAVITY_M_S2 = 9.80665

# Support codes per tick of a pattern.
DOUBLE_SUPPORT = 0
LEFT_SUPPORT = 1  # the left foot carries the robot, the right one swings
RIGHT_SUPPORT = 2


def _require_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} = {value} must be finite and {bound}")


# --------------------------------------------------------------------------------------
# Preview control
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PreviewConfig:
    """Parameters of the ZMP preview servo.

    dt_s : sampling period [s] (5 ms: one control tick at 200 Hz).
    horizon_s : preview horizon [s]; the controller looks this far into the ZMP reference.
    com_height_m : height of the CoM above the floor in the cart-table model [m].
    q_e : weight on the ZMP tracking error; r : weight on the jerk increment.
    """

    dt_s: float = 0.005
    horizon_s: float = 1.2
    com_height_m: float = 0.245
    q_e: float = 1.0
    r: float = 1e-6
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        for name in ("dt_s", "horizon_s", "com_height_m", "q_e", "r", "gravity_m_s2"):
            _require_positive(name, float(getattr(self, name)))
        if self.horizon_s < 2 * self.dt_s:
            raise ValueError(f"horizon_s {self.horizon_s} must span at least two samples of {self.dt_s} s")

    @property
    def horizon_ticks(self) -> int:
        return int(round(self.horizon_s / self.dt_s))


@dataclass(frozen=True)
class PreviewGains:
    """Gains of the preview servo (see the module docstring for the control law)."""

    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3,)
    C: np.ndarray  # (3,)
    gi: float
    gx: np.ndarray  # (3,)
    gd: np.ndarray  # (N,) preview gains on p_ref[k+1 .. k+N]


@lru_cache(maxsize=16)
def preview_gains(cfg: PreviewConfig) -> PreviewGains:
    """Compute the preview servo gains for ``cfg`` (cached: configs are frozen and hashable)."""
    dt, zc, g = cfg.dt_s, cfg.com_height_m, cfg.gravity_m_s2
    A = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6.0, dt * dt / 2.0, dt])
    C = np.array([1.0, 0.0, -zc / g])
    # Augmented incremental system X = (p, dx) with p the ZMP and dx = x[k] - x[k-1].
    At = np.zeros((4, 4))
    At[0, 0] = 1.0
    At[0, 1:] = C @ A
    At[1:, 1:] = A
    Bt = np.concatenate([[C @ B], B]).reshape(4, 1)
    It = np.array([[1.0], [0.0], [0.0], [0.0]])
    Q = np.zeros((4, 4))
    Q[0, 0] = cfg.q_e
    R = np.array([[cfg.r]])
    P = scipy.linalg.solve_discrete_are(At, Bt, Q, R)
    inv = 1.0 / float(R[0, 0] + (Bt.T @ P @ Bt)[0, 0])
    K = inv * (Bt.T @ P @ At)  # (1, 4)
    gi = float(K[0, 0])
    gx = K[0, 1:].copy()
    Ac = At - Bt @ K
    n = cfg.horizon_ticks
    gd = np.empty(n)
    gd[0] = -gi
    X = -Ac.T @ P @ It
    for j in range(1, n):
        gd[j] = inv * float((Bt.T @ X)[0, 0])
        X = Ac.T @ X
    # The reference is held constant beyond the horizon, so the (geometric) tail of the
    # infinite preview sum belongs to the last gain; without it a robot standing still away
    # from the origin is not an equilibrium of the servo (the truncated gains leave an offset).
    gd[-1] += inv * float((Bt.T @ np.linalg.solve(np.eye(4) - Ac.T, X))[0, 0])
    return PreviewGains(A=A, B=B, C=C, gi=gi, gx=gx, gd=gd)


@dataclass(frozen=True)
class PreviewState:
    """State of the preview servo for the two horizontal axes.

    com : (3, 2) array, rows (position [m], velocity [m/s], acceleration [m/s^2]), columns (x, y).
    error_sum : (2,) accumulated ZMP error [m] (the servo's integral term).
    """

    com: np.ndarray
    error_sum: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        com = np.array(self.com, dtype=float)
        err = np.array(self.error_sum, dtype=float)
        if com.shape != (3, 2) or err.shape != (2,):
            raise ValueError(f"preview state needs com (3, 2) and error_sum (2,), got {com.shape}, {err.shape}")
        if not (np.all(np.isfinite(com)) and np.all(np.isfinite(err))):
            raise ValueError("preview state is not finite")
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "error_sum", err)

    @classmethod
    def at_rest(cls, x: float, y: float) -> PreviewState:
        com = np.zeros((3, 2))
        com[0] = (x, y)
        return cls(com=com)


@dataclass(frozen=True)
class PreviewResult:
    """CoM trajectory from :func:`run_preview`.

    com : (N, 3, 2) state per tick (position, velocity, acceleration) x (x, y), the state
        *at* tick k, before the input of tick k is applied.
    zmp : (N, 2) cart-table ZMP of that state [m].
    states : the servo state at every tick (so that a plan can be cut and resumed there);
        ``states[k]`` is the state at tick k, ``final`` the one after the last tick.
    """

    com: np.ndarray
    zmp: np.ndarray
    error_sums: np.ndarray  # (N, 2) integral term at tick k, before tick k's error is added
    final: PreviewState

    def state_at(self, k: int) -> PreviewState:
        return PreviewState(com=self.com[k], error_sum=self.error_sums[k])


def run_preview(zmp_ref: np.ndarray, state0: PreviewState, cfg: PreviewConfig) -> PreviewResult:
    """Run the preview servo along a ZMP reference.

    Parameters
    ----------
    zmp_ref : (N, 2) float array [m]
        ZMP reference per tick; it is extended with its last sample for the preview beyond N.
    state0 : PreviewState
        Servo state at tick 0.
    cfg : PreviewConfig

    Returns
    -------
    PreviewResult
    """
    ref = np.asarray(zmp_ref, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] == 0:
        raise ValueError(f"zmp_ref must be an (N, 2) array, got shape {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise ValueError("zmp_ref is not finite")
    gains = preview_gains(cfg)
    n_prev = cfg.horizon_ticks
    n = ref.shape[0]
    padded = np.concatenate([ref, np.repeat(ref[-1:], n_prev + 1, axis=0)])
    # The preview term for every tick at once: sum_j gd[j] * ref[k + 1 + j].
    windows = np.lib.stride_tricks.sliding_window_view(padded[1:], n_prev, axis=0)[:n]
    preview_term = windows @ gains.gd  # (N, 2)
    A, B, C, gi, gx = gains.A, gains.B, gains.C, gains.gi, gains.gx
    x = state0.com.copy()
    err = state0.error_sum.copy()
    com = np.empty((n, 3, 2))
    errs = np.empty((n, 2))
    zmp = np.empty((n, 2))
    for k in range(n):
        com[k] = x
        errs[k] = err
        p = C @ x
        zmp[k] = p
        err = err + (p - ref[k])
        u = -gi * err - gx @ x - preview_term[k]
        x = A @ x + np.outer(B, u)
    return PreviewResult(com=com, zmp=zmp, error_sums=errs, final=PreviewState(com=x, error_sum=err))


def cart_table_zmp(com: np.ndarray, com_acc: np.ndarray, com_height_m: float,
                   gravity_m_s2: float = GRAVITY_M_S2) -> np.ndarray:
    """ZMP [m] of a CoM at constant height: ``p = c - z_c / g * c''`` (arrays broadcast)."""
    return np.asarray(com) - com_height_m / gravity_m_s2 * np.asarray(com_acc)


# --------------------------------------------------------------------------------------
# Footstep timing, ZMP reference and swing feet
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GaitConfig:
    """Timing and foot motion of the walking pattern.

    step_period_s : duration of one step (double + single support) [s].
    double_support_ratio : fraction of the period with both feet down, ZMP moving (0..0.9).
    swing_height_m : apex of the swing foot's sine arch [m].
    swing_bulge_m : how far the swing path bows out, away from the stance foot [m].
    start_hold_s : when starting from standing, time the ZMP reference stays put before the
        first shift [s], so the previewing servo can start the CoM's sway smoothly (without
        it the first ticks ask for a ZMP far outside the feet).
    initial_shift_s : duration of the first double support when starting from standing [s].
    final_shift_s : duration of the last double support, ZMP to the middle of the feet [s].
    settle_s : time the ZMP is held in the middle after the last step [s].
    dt_s : tick [s]; must match the preview controller's.
    """

    step_period_s: float = 0.4
    double_support_ratio: float = 0.2
    swing_height_m: float = 0.02
    swing_bulge_m: float = 0.0
    start_hold_s: float = 0.6
    initial_shift_s: float = 0.2
    final_shift_s: float = 0.2
    settle_s: float = 1.0
    dt_s: float = 0.005

    def __post_init__(self) -> None:
        for name in ("step_period_s", "dt_s", "initial_shift_s", "final_shift_s"):
            _require_positive(name, float(getattr(self, name)))
        _require_positive("swing_height_m", float(self.swing_height_m), allow_zero=True)
        _require_positive("settle_s", float(self.settle_s), allow_zero=True)
        _require_positive("swing_bulge_m", float(self.swing_bulge_m), allow_zero=True)
        if self.swing_bulge_m > 0.05:
            raise ValueError(f"swing_bulge_m {self.swing_bulge_m} m must not exceed 0.05 m")
        _require_positive("start_hold_s", float(self.start_hold_s), allow_zero=True)
        if not (0.0 < self.double_support_ratio < 0.9):
            raise ValueError(f"double_support_ratio {self.double_support_ratio} must lie in (0, 0.9)")
        if self.swing_height_m > 0.1:
            raise ValueError(f"swing_height_m {self.swing_height_m} m is beyond a 0.45 m robot's reach")
        ds, ss = self.ticks(self.double_support_s), self.ticks(self.single_support_s)
        if ds < 1 or ss < 2:
            raise ValueError(
                f"step_period_s {self.step_period_s} s at dt {self.dt_s} s leaves {ds} double- and "
                f"{ss} single-support ticks; need at least 1 and 2"
            )

    @property
    def double_support_s(self) -> float:
        return self.step_period_s * self.double_support_ratio

    @property
    def single_support_s(self) -> float:
        return self.step_period_s - self.double_support_s

    def ticks(self, seconds: float) -> int:
        return int(round(seconds / self.dt_s))


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Min-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of a phase s in [0, 1] (zero velocity and
    acceleration at both ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _pose(step: Footstep) -> np.ndarray:
    return np.array([step.x, step.y, step.yaw], dtype=float)


def swing_path(start: np.ndarray, end: np.ndarray, stance: np.ndarray, s: np.ndarray,
               bulge_m: float) -> np.ndarray:
    """(K, 3) swing-foot (x, y, yaw) at phases ``s`` (K,) in [0, 1].

    A min-jerk blend from ``start`` to ``end`` in x, y and yaw, optionally bowed outwards,
    away from the ``stance`` sole's centre line, by ``bulge_m * sin(pi s)`` (more clearance
    while the feet pass; off by default: the lateral swing costs landing accuracy open loop,
    4.2 vs 2.7 mm mean on a 0.15 rad/step arc with 1 cm)."""
    s = np.asarray(s, dtype=float)
    b = min_jerk(s)[:, None]
    xy = start[:2] + b * (end[:2] - start[:2])
    # (turning the sole faster than it travels was tried: the reaction on the stance foot
    # makes it slip in yaw, 9 mm mean landing error open loop on a 0.15 rad/step arc vs 2.7)
    yaw = start[2] + b[:, 0] * wrap_angle(end[2] - start[2])
    if bulge_m > 0:
        c, sn = math.cos(stance[2]), math.sin(stance[2])
        side = np.sign(-sn * (start[0] + end[0] - 2 * stance[0]) + c * (start[1] + end[1] - 2 * stance[1]))
        xy = xy + (bulge_m * side * np.sin(np.pi * s))[:, None] * np.array([-sn, c])
    return np.column_stack([xy, yaw])


@dataclass(frozen=True)
class GaitPattern:
    """A walking pattern sampled at every tick (all arrays have N rows).

    zmp_ref : (N, 2) ZMP reference [m].
    feet : dict side -> (N, 4) sole pose (x, y, z, yaw) [m, rad]; z is the lift above the floor.
    support : (N,) int8, DOUBLE_SUPPORT / LEFT_SUPPORT / RIGHT_SUPPORT.
    step_index : (N,) int, index into ``steps`` of the step under way (its double support
        and swing); -1 during the start hold, len(steps) during the final double support.
    safe_ticks : ticks at which both feet are down and a new plan may take over (the start of
        each double support, and the end).
    landing_ticks : (len(steps),) tick at which each step's foot touches down.
    steps : the footsteps walked, in order.
    """

    zmp_ref: np.ndarray
    feet: Mapping[str, np.ndarray]
    support: np.ndarray
    step_index: np.ndarray
    safe_ticks: tuple[int, ...]
    landing_ticks: tuple[int, ...]
    steps: tuple[Footstep, ...]
    dt_s: float

    @property
    def n_ticks(self) -> int:
        return int(self.zmp_ref.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_ticks * self.dt_s

    @cached_property
    def _phases(self) -> tuple[np.ndarray, np.ndarray]:
        ds = self.support == DOUBLE_SUPPORT
        change = np.ones(self.n_ticks, dtype=bool)
        change[1:] = (self.step_index[1:] != self.step_index[:-1]) | (ds[1:] != ds[:-1])
        starts = np.flatnonzero(change)
        lengths = np.diff(np.append(starts, self.n_ticks))
        return np.repeat(starts, lengths), np.repeat(lengths, lengths)

    def phase(self, k: int) -> tuple[int, int]:
        """(first tick, length) of the phase tick ``k`` lies in: the double support of its
        step (the start hold, the final shift and settling count as one each) or its swing.
        Computed once per pattern: the controller asks at every tick."""
        start, length = self._phases
        return int(start[k]), int(length[k])


class _PatternBuilder:
    """The chunks of a :class:`GaitPattern`, appended phase by phase (see :func:`build_pattern`)."""

    def __init__(self, feet0: Mapping[str, Footstep], cfg: GaitConfig, zmp0: np.ndarray | None) -> None:
        self.cfg = cfg
        self.feet = {side: _pose(feet0[side]) for side in ("left", "right")}  # (x, y, yaw), unwrapped
        left, right = self.feet["left"], self.feet["right"]
        self.zmp = (np.array([(left[0] + right[0]) / 2, (left[1] + right[1]) / 2]) if zmp0 is None
                    else np.asarray(zmp0, dtype=float).reshape(2))
        self.tick = 0
        self.zmp_chunks: list[np.ndarray] = []
        self.feet_chunks: dict[str, list[np.ndarray]] = {"left": [], "right": []}
        self.support_chunks: list[np.ndarray] = []
        self.index_chunks: list[np.ndarray] = []
        self.safe: list[int] = []
        self.landings: list[int] = []

    def _foot_held(self, side: str, n: int) -> np.ndarray:
        p = self.feet[side]
        return np.tile([p[0], p[1], 0.0, p[2]], (n, 1))

    def _append(self, zmp: np.ndarray, feet: Mapping[str, np.ndarray], support: int, index: int) -> None:
        n = len(zmp)
        self.zmp_chunks.append(zmp)
        for side in ("left", "right"):
            self.feet_chunks[side].append(feet[side])
        self.support_chunks.append(np.full(n, support, dtype=np.int8))
        self.index_chunks.append(np.full(n, index))
        self.tick += n

    def hold(self, n: int, index: int) -> None:
        """Both feet down, the ZMP where it is, for ``n`` ticks."""
        held = {side: self._foot_held(side, n) for side in ("left", "right")}
        self._append(np.tile(self.zmp, (n, 1)), held, DOUBLE_SUPPORT, index)

    def shift(self, target: np.ndarray, n: int, index: int) -> None:
        """Double support: the ZMP moves linearly onto ``target`` (sample i of n reaches it at i = n)."""
        s = (np.arange(1, n + 1) / n)[:, None]
        held = {side: self._foot_held(side, n) for side in ("left", "right")}
        self._append(self.zmp + s * (target - self.zmp), held, DOUBLE_SUPPORT, index)
        self.zmp = np.asarray(target, dtype=float)

    def swing(self, step: Footstep, n: int, index: int) -> None:
        """Single support: the ZMP on the stance sole, the swing foot arches onto ``step``."""
        cfg, swing = self.cfg, step.side
        stance = "right" if swing == "left" else "left"
        start, end = self.feet[swing], _pose(step)
        s = np.arange(1, n + 1) / n
        path = swing_path(start, end, self.feet[stance], s, cfg.swing_bulge_m)
        z = cfg.swing_height_m * np.sin(np.pi * s)
        feet = {swing: np.column_stack([path[:, :2], z, path[:, 2]]), stance: self._foot_held(stance, n)}
        self._append(np.tile(self.zmp, (n, 1)), feet, LEFT_SUPPORT if stance == "left" else RIGHT_SUPPORT, index)
        self.feet[swing] = np.array([end[0], end[1], start[2] + wrap_angle(end[2] - start[2])])
        self.landings.append(self.tick - 1)

    def pattern(self, steps: Sequence[Footstep]) -> GaitPattern:
        return GaitPattern(
            zmp_ref=np.concatenate(self.zmp_chunks),
            feet={side: np.concatenate(self.feet_chunks[side]) for side in ("left", "right")},
            support=np.concatenate(self.support_chunks),
            step_index=np.concatenate(self.index_chunks),
            safe_ticks=tuple(self.safe),
            landing_ticks=tuple(self.landings),
            steps=tuple(steps),
            dt_s=self.cfg.dt_s,
        )


def build_pattern(
    feet0: Mapping[str, Footstep],
    steps: Sequence[Footstep],
    cfg: GaitConfig,
    *,
    zmp0: np.ndarray | None = None,
    from_rest: bool = True,
) -> GaitPattern:
    """Sample the ZMP reference and both feet's trajectories for a footstep sequence.

    Parameters
    ----------
    feet0 : {"left": Footstep, "right": Footstep}
        Where the feet stand at tick 0 (both down).
    steps : sequence of Footstep
        The steps to walk, in order (sides usually alternate; check them first with
        :func:`check_footsteps`). May be empty: the pattern then only moves the ZMP to the
        middle of the feet and holds it.
    cfg : GaitConfig
    zmp0 : (2,) array, optional
        ZMP reference at tick 0 (default: the middle of the feet).
    from_rest : bool
        The CoM is at rest at tick 0 (the first double support lasts ``initial_shift_s``).

    The phases, in order: a start hold (from rest, with steps); per step a double support
    shifting the ZMP onto the stance sole, then the single support swinging the foot; a
    final double support shifting the ZMP to the middle of the feet, and a settling hold.
    The ticks where a new plan may take over (``safe_ticks``) are each step's start and
    the final shift's.
    """
    b = _PatternBuilder(feet0, cfg, zmp0)
    n_start = cfg.ticks(cfg.start_hold_s) if (from_rest and steps) else 0
    if n_start:
        b.safe.append(0)
        b.hold(n_start, -1)
    for i, step in enumerate(steps):
        stance = "right" if step.side == "left" else "left"
        b.safe.append(b.tick)
        n_shift = cfg.ticks(cfg.initial_shift_s) if (i == 0 and from_rest) else cfg.ticks(cfg.double_support_s)
        b.shift(b.feet[stance][:2].copy(), max(n_shift, 1), i)
        b.swing(step, cfg.ticks(cfg.single_support_s), i)
    b.safe.append(b.tick)
    middle = (b.feet["left"][:2] + b.feet["right"][:2]) / 2.0
    n_final = cfg.ticks(cfg.final_shift_s) if steps else max(cfg.ticks(cfg.final_shift_s), 1)
    b.shift(middle, max(n_final, 1), len(steps))
    n_hold = cfg.ticks(cfg.settle_s)
    if n_hold:
        b.hold(n_hold, len(steps))
    return b.pattern(steps)


# --------------------------------------------------------------------------------------
# Feasibility
# --------------------------------------------------------------------------------------


def relative_pose(stance: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(dx, dy, dyaw) of ``target`` in the frame of ``stance`` (both (x, y, yaw))."""
    c, s = math.cos(stance[2]), math.sin(stance[2])
    dx, dy = target[0] - stance[0], target[1] - stance[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(target[2] - stance[2])])


def check_footsteps(
    feet0: Mapping[str, Footstep],
    steps: Sequence[Footstep],
    limits: FootstepLimits = FootstepLimits(),
    *,
    swing_samples: int = 17,
    swing_bulge_m: float = 0.0,
) -> None:
    """Raise :class:`InfeasibleFootstep` with the reason if the robot cannot walk ``steps``.

    Checked for every step, against the stance foot it is taken from: sides alternate; the
    turn is within ``max_turn_rad``; the swing foot lands on its own side of the stance foot
    (no crossing); a side step is led by the foot on the side of travel; reach forward,
    backward and sideways; the soles keep ``WALKER_SOLE_CLEARANCE_M`` from each other at landing and along
    the swing (sampled at ``swing_samples`` phases of the path the pattern uses, bowed out by
    ``swing_bulge_m``: pass ``GaitConfig.swing_bulge_m``).
    """
    feet = {side: _pose(feet0[side]) for side in ("left", "right")}
    L, W, gap_min = limits.sole_length_m, limits.sole_width_m, WALKER_SOLE_CLEARANCE_M
    g0 = soles_gap(*sole_corners([feet["left"], feet["right"]], L, W))
    if g0 < gap_min:
        raise InfeasibleFootstep(f"the start stance has the soles {g0 * 1000:.1f} mm apart (overlapping)")
    rel0 = relative_pose(feet["right"], feet["left"])
    if rel0[1] <= 0:
        raise InfeasibleFootstep(
            f"the start stance is crossed: the left sole is not left of the right sole "
            f"({rel0[1] * 1000:.0f} mm to its left)"
        )
    previous_side: str | None = None
    for i, step in enumerate(steps):
        swing = step.side
        stance = "right" if swing == "left" else "left"
        sign = 1.0 if swing == "left" else -1.0  # +y of the stance frame points to the swing side
        where = f"footstep {i} ({swing}, x={step.x:.3f}, y={step.y:.3f}, yaw={step.yaw:.2f})"
        if swing == previous_side:
            raise InfeasibleFootstep(f"{where}: two {swing} steps in a row; sides must alternate")
        previous_side = swing
        target = _pose(step)
        dx, dy, dyaw = relative_pose(feet[stance], target)
        dy_side = sign * dy
        if abs(dyaw) > limits.max_turn_rad + 1e-9:
            raise InfeasibleFootstep(
                f"{where}: turns {abs(dyaw):.2f} rad from the stance foot, sharper than the "
                f"{limits.max_turn_rad:.2f} rad limit"
            )
        if dy_side <= 0.0:
            raise InfeasibleFootstep(
                f"{where}: crosses over the stance foot ({abs(dy) * 1000:.0f} mm on the "
                f"{stance} side of the {stance} sole)"
            )
        # A swing foot that moves sideways towards the stance foot and lands closer than the
        # width limit is a side step led by the wrong foot.
        start_rel = relative_pose(feet[stance], feet[swing])
        moved_in = sign * (start_rel[1] - dy)  # > 0: moved towards the stance foot
        if dy_side < limits.min_width_m and moved_in > 1e-3:
            travel = "right" if swing == "left" else "left"
            raise InfeasibleFootstep(
                f"{where}: moves {moved_in * 1000:.0f} mm towards the stance foot and lands "
                f"{dy_side * 1000:.0f} mm from it (min {limits.min_width_m * 1000:.0f} mm): a side "
                f"step to the {travel} must be led by the {travel} foot"
            )
        if dy_side < limits.min_width_m:
            raise InfeasibleFootstep(
                f"{where}: lands {dy_side * 1000:.0f} mm beside the stance foot, closer than "
                f"{limits.min_width_m * 1000:.0f} mm (the feet would overlap)"
            )
        if dy_side > limits.max_width_m:
            raise InfeasibleFootstep(
                f"{where}: lands {dy_side * 1000:.0f} mm beside the stance foot, beyond the "
                f"legs' reach of {limits.max_width_m * 1000:.0f} mm"
            )
        if dx > limits.max_forward_m or -dx > limits.max_backward_m:
            direction, lim = ("forward", limits.max_forward_m) if dx > 0 else ("backward", limits.max_backward_m)
            raise InfeasibleFootstep(
                f"{where}: lands {abs(dx) * 1000:.0f} mm {direction} of the stance foot, beyond "
                f"the legs' reach of {lim * 1000:.0f} mm"
            )
        start = feet[swing]
        phases = np.linspace(0.0, 1.0, swing_samples)[1:][::-1]  # the landing first
        for s, pose in zip(phases, swing_path(start, target, feet[stance], phases, swing_bulge_m), strict=True):
            gap = soles_gap(*sole_corners([feet[stance], pose], L, W))
            if gap < gap_min:
                when = "at landing" if s == 1.0 else f"during the swing (phase {s:.2f})"
                what = (f"overlap by {-gap * 1000:.1f} mm" if gap < 0
                        else f"come within {gap * 1000:.1f} mm of each other")
                raise InfeasibleFootstep(
                    f"{where}: the soles {what} {when} (clearance {gap_min * 1000:.0f} mm)"
                )
        feet[swing] = np.array([target[0], target[1], start[2] + wrap_angle(target[2] - start[2])])
