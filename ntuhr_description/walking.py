"""Walking controller: footsteps -> per-tick pelvis and sole targets -> leg IK -> joint targets.

Pure core (numpy; no pybullet, no rclpy). It turns a footstep plan into joint position
targets at a fixed control rate (one tick = ``GaitConfig.dt_s``, 5 ms = 200 Hz):

1. the plan is checked (:func:`ntuhr_description.gait.check_footsteps`) and re-anchored to
   where the robot stands (the contract of ``/footsteps``: the plan's first two footsteps are
   the stance it starts from);
2. the walking pattern (ZMP reference, swing-foot trajectories) is sampled per tick and the
   ZMP preview servo (Kajita et al. 2003) turns it into a CoM trajectory;
3. the pelvis is placed so that the *whole-body* CoM (forward kinematics of the full
   24-joint model with the leg angles of each tick) lies on the CoM reference: the
   fixed-point update ``pelvis += com_ref - com(pelvis, IK(pelvis, feet))``, iterated over
   all the plan's ticks at once (vectorised IK and CoM);
4. the analytic leg IK gives the 12 leg angles; an IK failure (reach, joint limit) anywhere
   along the plan rejects the whole plan with the step and the reason, *before* anything moves.

The whole plan is computed up front (~0.1 s for 20 steps), so a plan is either walkable to
its end or refused. A new plan replaces the rest of the current one at a safe point (the start
of a double support, both feet down), continuing the preview servo's state there, so the CoM
trajectory stays continuous.

The controller is open loop, like the gait measured in ``../shared/notes/pybullet-walking.md``
(position control at 200 Hz over 1 kHz physics).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import SIDES, Footstep, Pose2D
from ntuhr_description.errors import InfeasibleFootstep, KinematicsError
from ntuhr_description.feet import FootstepLimits
from ntuhr_description.gait import (
    DOUBLE_SUPPORT,
    GaitConfig,
    GaitPattern,
    PreviewConfig,
    PreviewResult,
    PreviewState,
    build_pattern,
    check_footsteps,
    min_jerk,
    run_preview,
)
from ntuhr_description.robot_model import RobotModel, invert, pose_xyz_rpy


@dataclass(frozen=True)
class WalkingConfig:
    """Parameters of the walking controller.

    pelvis_drop_m : the walking crouch, pelvis lowered from the straight-leg stance [m].
    stance_width_m : lateral distance of the sole centres when standing [m].
    gait : timing and swing of the pattern; limits : footstep feasibility.
    preview_horizon_s, q_e, r : the preview servo (Kajita 2003).
    com_iterations : fixed-point iterations of the whole-body CoM correction over the plan
        (all ticks at once; each shrinks the CoM error ~10-fold: 4 leave ~0.01 mm).
    anchor_tolerance_m / anchor_tolerance_rad : how far each foot of the plan's first pair may
        lie from the robot's and still be taken for its stance and re-anchored onto it.
    replace_margin_s : a new plan takes over at the first safe point at least this far ahead
        (time to compute it while the current one runs).
    landing_gain : closed loop only: fraction of each foot's landing error (measured once it
        carries the robot) that is pre-compensated on its next landings (an integral term
        against systematic slip and servo sag; 0 disables it).
    """

    pelvis_drop_m: float = 0.025
    stance_width_m: float = 0.08
    gait: GaitConfig = field(default_factory=GaitConfig)
    limits: FootstepLimits = field(default_factory=FootstepLimits)
    preview_horizon_s: float = 1.2
    q_e: float = 1.0
    r: float = 1e-6
    com_iterations: int = 4
    anchor_tolerance_m: float = 0.05
    anchor_tolerance_rad: float = 0.35
    replace_margin_s: float = 0.3
    landing_gain: float = 0.5

    def __post_init__(self) -> None:
        if not (0.0 <= self.landing_gain <= 1.5):
            raise ValueError(f"landing_gain {self.landing_gain} must lie in [0, 1.5]")
        for name in ("pelvis_drop_m", "anchor_tolerance_m", "anchor_tolerance_rad", "replace_margin_s"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v} must be finite and >= 0")
        if not (0.06 <= self.stance_width_m <= 0.2):
            raise ValueError(f"stance_width_m {self.stance_width_m} must lie in [0.06, 0.2] m")
        if not (1 <= self.com_iterations <= 20):
            raise ValueError(f"com_iterations {self.com_iterations} must lie in 1..20")
        # the preview servo's own checks
        PreviewConfig(dt_s=self.gait.dt_s, horizon_s=self.preview_horizon_s, q_e=self.q_e, r=self.r)

    def preview(self, com_height_m: float) -> PreviewConfig:
        return PreviewConfig(dt_s=self.gait.dt_s, horizon_s=self.preview_horizon_s,
                             com_height_m=com_height_m, q_e=self.q_e, r=self.r)


def _midframe(left: Footstep, right: Footstep) -> np.ndarray:
    """(x, y, yaw) of the frame half-way between two soles."""
    yaw = left.yaw + 0.5 * wrap_angle(right.yaw - left.yaw)
    return np.array([(left.x + right.x) / 2, (left.y + right.y) / 2, wrap_angle(yaw)])


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


def _inverse(a: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


def reanchor(
    plan: Sequence[Footstep],
    feet: Mapping[str, Footstep],
    *,
    tolerance_m: float,
    tolerance_rad: float,
    limits: FootstepLimits | None = None,
    swing_bulge_m: float = 0.0,
) -> tuple[list[Footstep], np.ndarray | None]:
    """The steps of a ``/footsteps`` plan, placed where the robot stands.

    The contract: a plan starts with the stance pair it was planned from (one left, one
    right). If each foot of that pair lies within the tolerance of the same foot of the robot
    (``feet``), the steps after it are moved by the rigid transform that takes the pair's
    mid-frame onto the robot's. A later pair of the plan may match instead (a plan made while
    the robot walked on): the closest pair within the tolerance wins and the plan is joined
    there. A plan that starts with a stance pair matching nothing is refused (walking that
    pair as steps would walk the robot back to where the plan was made). A plan without a
    stance pair (its first footstep already a step, as ``ntuhr_planning.footsteps`` generates
    them) is walked as it is, in map, if its steps can be taken from where the robot stands.

    Returns
    -------
    steps : the footsteps to walk, in map.
    offset : (3,) (dx, dy, dyaw) [m, rad] by which the plan was moved, or None if no pair of
        it matched the robot's stance.

    Raises
    ------
    InfeasibleFootstep : an empty plan, or neither form fits (the message gives both reasons).
    """
    if not plan:
        raise InfeasibleFootstep("the footstep plan is empty")
    # Candidate stance pairs: consecutive footsteps of opposite sides. The first pair is the
    # contract; a later one matches when the plan was made while the robot was walking and
    # it has moved on along a similar plan since.
    best: tuple[float, int] | None = None
    first_gap: tuple[float, float] | None = None
    for i in range(len(plan) - 1):
        a, b = plan[i], plan[i + 1]
        if a.side == b.side:
            continue
        pair = {a.side: a, b.side: b}
        dist = max(math.hypot(pair[s].x - feet[s].x, pair[s].y - feet[s].y) for s in SIDES)
        turn = max(abs(float(wrap_angle(pair[s].yaw - feet[s].yaw))) for s in SIDES)
        if i == 0:
            first_gap = (dist, turn)
        if dist <= tolerance_m and turn <= tolerance_rad and (best is None or dist < best[0]):
            best = (dist, i)
    if best is not None:
        i = best[1]
        pair = {plan[i].side: plan[i], plan[i + 1].side: plan[i + 1]}
        src = _midframe(pair["left"], pair["right"])
        dst = _midframe(feet["left"], feet["right"])
        T = _compose(dst, _inverse(src))
        steps = []
        for st in plan[i + 2:]:
            p = _compose(T, np.array([st.x, st.y, st.yaw]))
            steps.append(Footstep(st.side, float(p[0]), float(p[1]), float(wrap_angle(p[2]))))
        return steps, np.array([dst[0] - src[0], dst[1] - src[1], float(wrap_angle(dst[2] - src[2]))])
    if first_gap is not None:
        pair_reason = (
            f"its first pair lies {first_gap[0]:.3f} m / {first_gap[1]:.2f} rad from where the "
            f"robot stands (re-anchoring tolerance {tolerance_m:.3f} m / {tolerance_rad:.2f} rad)"
        )
    else:
        pair_reason = f"it does not start with a stance pair ({plan[0].side}, " + (
            f"{plan[1].side})" if len(plan) > 1 else "nothing else)")
    here = _midframe(feet["left"], feet["right"])
    if first_gap is not None and _stance_like(plan[0], plan[1]):
        # A stance pair somewhere else: a plan from another pose (or a stale one). Walking
        # its stance as steps would walk the robot back to where the plan was made.
        raise InfeasibleFootstep(
            f"the plan does not start where the robot stands (({here[0]:.3f}, {here[1]:.3f}, "
            f"{here[2]:.2f}) in map): {pair_reason}; plan again from the current pose"
        )
    limits = limits or FootstepLimits()
    try:
        check_footsteps(feet, plan[:1], limits, swing_bulge_m=swing_bulge_m)
    except InfeasibleFootstep as exc:
        raise InfeasibleFootstep(
            f"the plan does not start where the robot stands (({here[0]:.3f}, {here[1]:.3f}, "
            f"{here[2]:.2f}) in map): {pair_reason}, and its first step cannot be taken from "
            f"here: {exc}; plan again from the current pose"
        ) from None
    check_footsteps(feet, plan, limits, swing_bulge_m=swing_bulge_m)  # the plan as it is
    return list(plan), None


def _stance_like(a: Footstep, b: Footstep) -> bool:
    """Two footsteps side by side (as a standing pair), not one step ahead of the other."""
    if a.side == b.side:
        return False
    c, sn = math.cos(a.yaw), math.sin(a.yaw)
    dx = c * (b.x - a.x) + sn * (b.y - a.y)
    return abs(dx) <= 0.02 and abs(float(wrap_angle(b.yaw - a.yaw))) <= 0.1


@dataclass(frozen=True)
class WalkPlan:
    """A plan computed to its end, ready to be executed from ``start_tick``.

    All per-tick arrays have N rows; tick ``start_tick + k`` uses row k.

    leg_targets : (N, 12) leg joint targets [rad], ``WalkingController.leg_joints`` order.
    pelvis : (N, 4) pelvis (base_link) target pose x, y, z, yaw [m, rad] in map.
    com_ref : (N, 2) CoM reference [m]; zmp_ref : (N, 2) ZMP reference [m].
    pattern : the gait pattern (feet trajectories, support phases, safe and landing ticks,
        relative to ``start_tick``); preview : the servo's run (state at every tick).
    steps : the footsteps walked (re-anchored), in map; anchor_offset : (dx, dy, dyaw) by which
        the plan was moved onto the robot (None: the plan had no stance pair).
    """

    start_tick: int
    leg_targets: np.ndarray
    pelvis: np.ndarray
    com_ref: np.ndarray
    zmp_ref: np.ndarray
    pattern: GaitPattern
    preview: PreviewResult
    steps: tuple[Footstep, ...]
    anchor_offset: np.ndarray | None
    com_offset_end: np.ndarray  # (2,) pelvis - CoM at the last tick (warm start of the next plan)
    basis: WalkPlan | None = field(default=None, compare=False, repr=False)  # the plan it branches from
    rest_version: int = -1  # planned from standing: the standing state it starts from

    @property
    def n_ticks(self) -> int:
        return int(self.leg_targets.shape[0])

    @property
    def end_tick(self) -> int:
        return self.start_tick + self.n_ticks

    def landing_ticks(self) -> list[int]:
        """Absolute tick of each step's touch-down."""
        return [self.start_tick + t for t in self.pattern.landing_ticks]

    def final_feet(self) -> dict[str, Footstep]:
        out = {}
        for side in SIDES:
            x, y, _, yaw = self.pattern.feet[side][-1]
            out[side] = Footstep(side, float(x), float(y), float(wrap_angle(yaw)))
        return out


class WalkingController:
    """Footstep plans in, 12 leg joint targets per control tick out.

    Parameters
    ----------
    model : RobotModel (NTUHR-II by default in the callers).
    feet : {"left": Footstep, "right": Footstep}, optional
        Where the robot stands at tick 0, in map (default: at the origin, facing +x,
        ``stance_width_m`` apart).
    config : WalkingConfig
    upper_body : {joint: angle}, optional
        Posture of the non-leg joints, used in the whole-body CoM (default: the model's
        standing posture: arms down, head tilted down).

    Thread safety: :meth:`plan` is pure and may run in a worker thread while :meth:`step`
    runs the active plan; :meth:`execute` and :meth:`step` share a lock.
    """

    def __init__(
        self,
        model: RobotModel,
        feet: Mapping[str, Footstep] | None = None,
        config: WalkingConfig | None = None,
        upper_body: Mapping[str, float] | None = None,
    ) -> None:
        self.model = model
        self.config = config or WalkingConfig()
        cfg = self.config
        self.leg_joints: tuple[str, ...] = (
            *model.leg_joint_names("left"), *model.leg_joint_names("right"))
        self._leg_index = np.array([model.index[n] for n in self.leg_joints])
        posture = model.standing_posture(cfg.pelvis_drop_m)
        if upper_body:
            for name, v in upper_body.items():
                if name in self.leg_joints:
                    raise ValueError(f"upper_body names leg joint {name!r}; the controller owns the legs")
                if name not in model.index:
                    raise ValueError(f"upper_body names unknown joint {name!r}")
                posture[name] = float(v)
        self._q = model.q_vector(posture)
        self._prepare_com()
        if feet is None:
            w = cfg.stance_width_m / 2
            feet = {"left": Footstep("left", 0.0, w, 0.0), "right": Footstep("right", 0.0, -w, 0.0)}
        self._check_stance(feet)
        # The pelvis height above the floor in the walking crouch and the CoM height there.
        soles = model.sole_poses(posture)
        self.pelvis_height_m = float(-soles["left"][2, 3])
        com_local = model.center_of_mass(posture)
        self.com_height_m = float(self.pelvis_height_m + com_local[2])
        self.preview_config = cfg.preview(self.com_height_m)
        self._lock = threading.Lock()
        self._tick = 0
        self._active: WalkPlan | None = None
        self._pending: WalkPlan | None = None
        self._rest_version = 0  # bumped whenever the standing state changes
        self._plan_cost_s_per_tick = 0.0  # controller time spent per planned tick (EWMA)
        self._anchor: dict[str, np.ndarray] | None = None  # measured sole poses (closed loop)
        self._bias = {s: np.zeros(3) for s in SIDES}  # learnt landing offset, sole frame
        self.feedback_failures = 0  # ticks where the corrected targets had no IK solution
        # the standing state: feet, preview state, pelvis-CoM offset, last targets
        self._feet = dict(feet)
        mid = _midframe(feet["left"], feet["right"])
        self._rest_state = PreviewState.at_rest(float(mid[0]), float(mid[1]))
        self._rest_offset = -com_local[:2].copy()
        self._standing = self._standing_targets()

    # ---- public state ----------------------------------------------------------------------
    @property
    def tick(self) -> int:
        return self._tick

    @property
    def time_s(self) -> float:
        return self._tick * self.config.gait.dt_s

    @property
    def dt_s(self) -> float:
        return self.config.gait.dt_s

    @property
    def walking(self) -> bool:
        with self._lock:
            return self._active is not None or self._pending is not None

    @property
    def active_plan(self) -> WalkPlan | None:
        return self._active

    @property
    def feet(self) -> dict[str, Footstep]:
        """Where the feet stand when the active plan ends (now, if standing)."""
        with self._lock:
            plan = self._pending or self._active
            return plan.final_feet() if plan is not None else dict(self._feet)

    def next_switch(self) -> tuple[int, dict[str, Footstep]]:
        """(tick, feet): where a plan given now would take over, and the stance there (the
        pair a new ``/footsteps`` plan should start with)."""
        with self._lock:
            active, pending, now = self._active, self._pending, self._tick
        if active is None:
            return now, dict(self._feet)
        start = pending.start_tick if pending is not None else self._switch_point(active, now, None)
        if start >= active.end_tick:
            return start, active.final_feet()
        k = start - active.start_tick
        return start, {side: self._foot_at(active, side, k) for side in SIDES}

    def standing_targets(self) -> np.ndarray:
        """(12,) leg targets of the current standing stance (the crouch)."""
        return self._standing.copy()

    def joint_vector(self, leg_targets: np.ndarray | None = None) -> np.ndarray:
        """(dof,) targets of all joints in ``model.joint_names`` order: the given leg
        targets (default: the standing ones) and the upper-body posture."""
        q = self._q.copy()
        q[self._leg_index] = self._standing if leg_targets is None else leg_targets
        return q

    def set_upper_body(self, posture: Mapping[str, float]) -> None:
        """Change the non-leg posture used by :meth:`joint_vector` and by the CoM of plans
        computed from now on (ramp it: the robot tips over on a sudden posture change)."""
        q = self._q.copy()
        for name, v in posture.items():
            if name in self.leg_joints:
                raise ValueError(f"upper_body names leg joint {name!r}; the controller owns the legs")
            if name not in self.model.index:
                raise ValueError(f"upper_body names unknown joint {name!r}")
            q[self.model.index[name]] = float(v)
        self._q = q
        self._prepare_com()

    def full_posture(self, leg_targets: np.ndarray | None = None) -> dict[str, float]:
        """{joint: angle} of all joints: the given leg targets and the upper-body posture."""
        q = self._q.copy()
        q[self._leg_index] = self._standing if leg_targets is None else leg_targets
        return self.model.q_dict(q)

    def base_pose(self) -> np.ndarray:
        """(4, 4) pelvis (base_link) target in map at the current standing stance."""
        return self._base_T(self._standing_pelvis)

    def standing_base(self) -> Pose2D:
        """Planar pose (x, y, yaw) of the pelvis at the current standing stance (where to
        place the simulated robot so that its soles stand on ``feet``)."""
        p = self._standing_pelvis
        return Pose2D(float(p[0]), float(p[1]), float(p[3]))

    # ---- planning --------------------------------------------------------------------------
    def plan(self, footsteps: Sequence[Footstep], *, at_tick: int | None = None,
             margin_s: float | None = None) -> WalkPlan:
        """Check and compute a plan (``/footsteps`` form: the stance pair first).

        Standing, the plan starts now. Walking, it takes over at the first safe point at least
        ``replace_margin_s`` ahead (or at ``at_tick``, which must be a safe point), from the
        state the running plan has there; after the last safe point, at its end. A plan
        already queued is replaced. Raises :class:`InfeasibleFootstep` with the reason;
        changes nothing.
        """
        with self._lock:
            active, pending, now = self._active, self._pending, self._tick
            rest_version = self._rest_version
        if active is None:
            base, start = None, now
        elif pending is not None:
            base, start = active, pending.start_tick
        else:
            base, start = active, self._switch_point(active, now, at_tick, margin_s)
        if base is None or start >= base.end_tick:
            feet, state, offset = self._rest_from(base)
            zmp0 = _midframe(feet["left"], feet["right"])[:2]
            from_rest = True
        else:
            k = start - base.start_tick
            feet = {side: self._foot_at(base, side, k) for side in SIDES}
            state = base.preview.state_at(k)
            offset = base.pelvis[k, :2] - base.com_ref[k]
            zmp0 = base.zmp_ref[k]
            from_rest = False
        steps, anchor = reanchor(
            footsteps, feet, tolerance_m=self.config.anchor_tolerance_m,
            tolerance_rad=self.config.anchor_tolerance_rad, limits=self.config.limits,
            swing_bulge_m=self.config.gait.swing_bulge_m,
        )
        check_footsteps(feet, steps, self.config.limits, swing_bulge_m=self.config.gait.swing_bulge_m)
        pattern = build_pattern(feet, steps, self.config.gait, zmp0=zmp0, from_rest=from_rest)
        preview = run_preview(pattern.zmp_ref, state, self.preview_config)
        legs, pelvis, com_end = self._solve(pattern, preview, offset, steps)
        return WalkPlan(
            start_tick=start, leg_targets=legs, pelvis=pelvis, com_ref=preview.com[:, 0].copy(),
            zmp_ref=pattern.zmp_ref, pattern=pattern, preview=preview, steps=tuple(steps),
            anchor_offset=anchor, com_offset_end=com_end, basis=base,
            rest_version=rest_version if base is None else -1,
        )

    def execute(self, plan: WalkPlan) -> bool:
        """Run ``plan`` from its start tick (replacing any queued plan). False if that moment
        has passed or the plan it branches from is no longer the one running: plan again."""
        with self._lock:
            if plan.basis is not self._active:
                return False
            if plan.start_tick < self._tick:
                if not (plan.basis is None and plan.rest_version == self._rest_version):
                    return False
                # planned from standing, and the robot has kept standing still: start now
                plan = dataclasses.replace(plan, start_tick=self._tick)
            self._pending = plan
            if plan.start_tick == self._tick:
                self._activate_pending()
            return True

    def walk(self, footsteps: Sequence[Footstep], *, retries: int = 3) -> WalkPlan:
        """Plan and execute (planning again, further ahead, if the switch point passed while
        computing)."""
        g = self.config.gait
        ticks = (len(footsteps) * g.ticks(g.step_period_s) + g.ticks(g.start_hold_s)
                 + g.ticks(g.settle_s) + g.ticks(g.final_shift_s))
        # the switch point must lie beyond the time it takes to compute the plan, measured in
        # the controller's own (simulated) time on the previous plans
        margin = max(self.config.replace_margin_s, 1.5 * self._plan_cost_s_per_tick * ticks + 0.05)
        for _ in range(max(1, retries)):
            t0 = self.time_s
            plan = self.plan(footsteps, margin_s=margin)
            elapsed = self.time_s - t0
            cost = elapsed / max(plan.n_ticks, 1)
            self._plan_cost_s_per_tick = max(cost, 0.5 * self._plan_cost_s_per_tick + 0.5 * cost)
            if self.execute(plan):
                return plan
            margin = 2.0 * (margin + elapsed)
        raise InfeasibleFootstep("could not start the plan: the robot kept moving past the switch point")

    def stop(self) -> WalkPlan | None:
        """Stop at the next safe point (the feet are brought side by side there)."""
        with self._lock:
            active = self._active
            now = self._tick
        if active is None:
            return None
        start = self._switch_point(active, now, None)
        if start >= active.end_tick:
            return None  # already on its final stance
        k = start - active.start_tick
        feet = {side: self._foot_at(active, side, k) for side in SIDES}
        # the last foot that landed stays; the other one closes up beside it
        closing = []
        landed = [s for s, t in zip(active.steps, active.pattern.landing_ticks, strict=True) if t < k]
        if landed:
            stay = feet[landed[-1].side]
            other = "right" if stay.side == "left" else "left"
            w = self.config.stance_width_m * (1 if other == "left" else -1)
            closing = [Footstep(other, stay.x - w * math.sin(stay.yaw),
                                stay.y + w * math.cos(stay.yaw), stay.yaw)]
        return self.walk([feet["left"], feet["right"], *closing])

    # ---- stepping --------------------------------------------------------------------------
    def step(self, measured_soles: Mapping[str, Sequence[float]] | None = None) -> np.ndarray:
        """(12,) leg joint targets [rad] for the current tick; then advance one tick.

        measured_soles : {"left": (x, y, yaw), "right": ...}, optional
            Where the soles really are, in map (the simulator's or the odometry's). With it
            the controller closes the loop on foot placement: each foot's pose is taken when
            it touches down and held while it stands; the pelvis follows the stance foot's
            deviation from the plan (blended across each double support) and the swing foot
            is steered from where it really lifted off onto its planned footstep, so landing
            errors do not accumulate along the walk. Without it: the plan's joint targets,
            open loop.
        """
        with self._lock:
            if self._pending is not None and self._pending.start_tick <= self._tick:
                self._activate_pending()
            plan = self._active
            if plan is None:
                out = self._standing
                if measured_soles is not None and self._anchor is None:
                    self._anchor = {s: np.asarray(measured_soles[s], dtype=float)[:3].copy() for s in SIDES}
            else:
                k = self._tick - plan.start_tick
                out = plan.leg_targets[k]
                if measured_soles is not None:
                    out = self._closed_loop(plan, k, measured_soles, out)
                if k == plan.n_ticks - 1:
                    self._finish(plan)
                    self._standing = out.copy()
            self._tick += 1
            return out.copy()

    def _closed_loop(self, plan: WalkPlan, k: int, measured: Mapping[str, Sequence[float]],
                     nominal: np.ndarray) -> np.ndarray:
        pat = plan.pattern
        feet = {s: pat.feet[s][k] for s in SIDES}  # planned (x, y, z, yaw)
        meas = {s: np.asarray(measured[s], dtype=float)[:3] for s in SIDES}
        if self._anchor is None:
            self._anchor = {s: meas[s].copy() for s in SIDES}
        code = int(pat.support[k])
        planned = {s: np.array([feet[s][0], feet[s][1], feet[s][3]]) for s in SIDES}
        if code == DOUBLE_SUPPORT:
            # both feet down: follow them (a landed foot settles, and may slide, while the
            # weight comes onto it); they are held from the single support on
            for s in SIDES:
                self._anchor[s] = meas[s].copy()
        elif k > 0 and pat.support[k - 1] == DOUBLE_SUPPORT:
            # single support starts: the foot that landed last carries weight; learn its
            # landing error (in its own frame) for its next landings
            i = int(pat.step_index[k])
            if i >= 1 and self.config.landing_gain > 0:
                f = plan.steps[i - 1].side
                e = self._anchor[f] - planned[f]
                c, sn = math.cos(planned[f][2]), math.sin(planned[f][2])
                local = np.array([c * e[0] + sn * e[1], -sn * e[0] + c * e[1], float(wrap_angle(e[2]))])
                self._bias[f] = self._bias[f] + self.config.landing_gain * local
        corr = {s: _compose(self._anchor[s], _inverse(planned[s])) for s in SIDES}
        for c in corr.values():  # measured yaws are wrapped, planned ones unwrapped along the plan
            c[2] = wrap_angle(c[2])
        both = 0.5 * (corr["left"] + corr["right"])
        if code != DOUBLE_SUPPORT:
            stance = "left" if code == 1 else "right"
            C = corr[stance]
        else:
            # blend from the previous stance's correction to the next one's over the double support
            i = int(pat.step_index[k])
            prev = self._stance_of(plan, i - 1)
            nxt = self._stance_of(plan, i)
            c0 = corr[prev] if prev else both
            c1 = corr[nxt] if nxt else both
            k0, n = pat.phase(k)  # this double support
            b = float(min_jerk(np.array((k - k0 + 1) / n)))
            C = c0 + b * (c1 - c0)
        p = plan.pelvis[k]
        pw = _compose(C, np.array([p[0], p[1], p[3]]))
        base = pose_xyz_rpy(pw[0], pw[1], p[2], 0.0, 0.0, pw[2])
        targets: dict[str, np.ndarray] = {}
        for s in SIDES:
            f = feet[s]
            if f[2] > 0.0 or (code != DOUBLE_SUPPORT and s != stance):
                # swing: from the real lift-off pose onto the planned footstep
                k0, n = pat.phase(k)  # this swing
                b = float(min_jerk(np.array((k - k0 + 1) / n)))
                start_err = self._liftoff_error(plan, s, k0)
                c, sn = math.cos(f[3]), math.sin(f[3])
                bl = self._bias[s]
                bias = np.array([c * bl[0] - sn * bl[1], sn * bl[0] + c * bl[1], bl[2]])
                xyyaw = np.array([f[0], f[1], f[3]]) + (1.0 - b) * start_err - b * bias
                targets[s] = np.array([xyyaw[0], xyyaw[1], f[2], xyyaw[2]])
            else:
                a = self._anchor[s]
                targets[s] = np.array([a[0], a[1], 0.0, a[2]])
        try:
            return self._leg_ik(base, targets)
        except KinematicsError:
            self.feedback_failures += 1
            return nominal

    def _liftoff_error(self, plan: WalkPlan, side: str, k_lift: int) -> np.ndarray:
        """(dx, dy, dyaw) of the swing foot's real lift-off pose (held since it landed) from
        its planned one."""
        f = plan.pattern.feet[side][max(k_lift - 1, 0)]
        a = self._anchor[side]
        return np.array([a[0] - f[0], a[1] - f[1], float(wrap_angle(a[2] - f[3]))])

    @staticmethod
    def _stance_of(plan: WalkPlan, i: int) -> str | None:
        if 0 <= i < len(plan.steps):
            return "right" if plan.steps[i].side == "left" else "left"
        return None

    def support(self) -> str:
        """Support phase of the current tick: "double", "left" or "right"."""
        plan = self._active
        if plan is None:
            return "double"
        code = int(plan.pattern.support[min(self._tick - plan.start_tick, plan.n_ticks - 1)])
        return {DOUBLE_SUPPORT: "double", 1: "left", 2: "right"}[code]

    def remaining_steps(self) -> int:
        plan = self._active
        if plan is None:
            return 0
        k = min(self._tick - plan.start_tick, plan.n_ticks - 1)
        return int(sum(1 for t in plan.pattern.landing_ticks if t >= k))

    # ---- internals -------------------------------------------------------------------------
    def _activate_pending(self) -> None:
        self._active = self._pending
        self._pending = None

    def _finish(self, plan: WalkPlan) -> None:
        self._rest_version += 1
        self._feet = plan.final_feet()
        self._rest_state = plan.preview.final
        self._rest_offset = plan.com_offset_end.copy()
        self._standing = plan.leg_targets[-1].copy()
        self._standing_pelvis = plan.pelvis[-1].copy()
        self._active = None

    def _rest_from(self, plan: WalkPlan | None) -> tuple[dict[str, Footstep], PreviewState, np.ndarray]:
        if plan is None:
            return dict(self._feet), self._rest_state, np.asarray(self._rest_offset, dtype=float)
        return plan.final_feet(), plan.preview.final, np.asarray(plan.com_offset_end, dtype=float)

    def _switch_point(self, plan: WalkPlan, now: int, at_tick: int | None,
                      margin_s: float | None = None) -> int:
        safe = [plan.start_tick + t for t in plan.pattern.safe_ticks]
        if at_tick is not None:
            if at_tick not in safe and at_tick != plan.end_tick:
                raise ValueError(f"tick {at_tick} is not a safe point of the running plan")
            return at_tick
        margin_s = self.config.replace_margin_s if margin_s is None else margin_s
        margin = int(round(margin_s / self.dt_s))
        for t in safe:
            if now + margin <= t < plan.end_tick:
                return t
        return plan.end_tick

    @staticmethod
    def _foot_at(plan: WalkPlan, side: str, k: int) -> Footstep:
        x, y, _, yaw = plan.pattern.feet[side][k]
        return Footstep(side, float(x), float(y), float(wrap_angle(yaw)))

    @staticmethod
    def _check_stance(feet: Mapping[str, Footstep]) -> None:
        if set(feet) != set(SIDES):
            raise ValueError(f"feet must name 'left' and 'right', got {sorted(feet)}")
        check_footsteps(feet, [])

    def _base_T(self, pelvis: np.ndarray) -> np.ndarray:
        return pose_xyz_rpy(pelvis[0], pelvis[1], pelvis[2], 0.0, 0.0, pelvis[3])

    def _leg_ik(self, base_T: np.ndarray, feet: Mapping[str, np.ndarray]) -> np.ndarray:
        inv = invert(base_T)
        out = np.empty(12)
        for i, side in enumerate(SIDES):
            f = feet[side]
            sole = pose_xyz_rpy(f[0], f[1], f[2], 0.0, 0.0, f[3])
            out[6 * i:6 * i + 6] = self.model.leg_ik(side, inv @ sole)
        return out

    def _com_xy(self, base_T: np.ndarray, legs: np.ndarray) -> np.ndarray:
        return (base_T[:3, :3] @ self._com_local(legs) + base_T[:3, 3])[:2]

    def _prepare_com(self) -> None:
        """Split the whole-body CoM into the rigid upper body (fixed posture: computed once)
        and the two leg chains (evaluated per tick), equal to ``model.center_of_mass``."""
        model = self.model
        frames = model.forward_kinematics(self._q)
        self._leg_chains: list[list[tuple[object, int, float, np.ndarray]]] = []
        in_legs: set[str] = set()
        for side in SIDES:
            chain = model.chain(model.leg(side).sole_link)
            first = next(i for i, j in enumerate(chain) if j.movable)
            prefix = np.eye(4)
            for j in chain[:first]:
                prefix = prefix @ j.motion(0.0)
            entries = []
            for j in chain[first:]:
                lk = model.links[j.child]
                idx = self.leg_joints.index(j.name) if j.movable else -1
                entries.append((j, idx, lk.mass, lk.com))
                in_legs.add(j.child)
            self._leg_chains.append([(prefix, -1, 0.0, np.zeros(3)), *entries])
        m_up, acc = 0.0, np.zeros(3)
        for name, lk in model.links.items():
            if name not in in_legs and lk.mass > 0:
                T = frames[name]
                acc += lk.mass * (T[:3, :3] @ lk.com + T[:3, 3])
                m_up += lk.mass
        self._upper_moment = acc
        self._total_mass = model.total_mass

    def _com_local(self, legs: np.ndarray) -> np.ndarray:
        """(3,) whole-body CoM in base_link for leg angles ``legs`` (12,)."""
        acc = self._upper_moment.copy()
        for chain in self._leg_chains:
            T = chain[0][0]
            for j, idx, mass, com in chain[1:]:
                T = T @ j.motion(float(legs[idx]) if idx >= 0 else 0.0)
                if mass > 0:
                    acc += mass * (T[:3, :3] @ com + T[:3, 3])
        return acc / self._total_mass

    def _standing_targets(self) -> np.ndarray:
        feet = {s: np.array([f.x, f.y, 0.0, f.yaw]) for s, f in self._feet.items()}
        mid = _midframe(self._feet["left"], self._feet["right"])
        com = self._rest_state.com[0]
        pelvis = np.array([com[0] + self._rest_offset[0], com[1] + self._rest_offset[1],
                           self.pelvis_height_m, mid[2]])
        legs = self._leg_ik(self._base_T(pelvis), feet)
        for _ in range(3):  # once, standing: converge
            pelvis[:2] += com - self._com_xy(self._base_T(pelvis), legs)
            legs = self._leg_ik(self._base_T(pelvis), feet)
        self._standing_pelvis = pelvis
        self._rest_offset = pelvis[:2] - com
        return legs

    def _com_local_batch(self, legs: np.ndarray) -> np.ndarray:
        """(N, 3) whole-body CoM in base_link for leg angles ``legs`` (N, 12)."""
        n = legs.shape[0]
        acc = np.tile(self._upper_moment, (n, 1))
        for chain in self._leg_chains:
            R = np.tile(chain[0][0][:3, :3], (n, 1, 1))
            p = np.tile(chain[0][0][:3, 3], (n, 1))
            for j, idx, mass, com in chain[1:]:
                # T = T @ origin @ rot(axis, q)
                p = p + R @ j.origin[:3, 3]
                R = R @ j.origin[:3, :3]
                if idx >= 0:
                    R = R @ _axis_angle_batch(j.axis, legs[:, idx])
                if mass > 0:
                    acc += mass * (R @ com + p)
        return acc / self._total_mass

    def _solve(self, pattern: GaitPattern, preview: PreviewResult, offset0: np.ndarray,
               steps: Sequence[Footstep]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Leg targets and pelvis poses for every tick of a plan, all ticks at once.

        The pelvis - CoM offset is found by fixed-point iteration over the whole plan
        (``com_iterations`` times: pelvis = CoM_ref + offset, IK, whole-body CoM,
        offset += CoM_ref - CoM); then every tick's IK is checked against the legs' reach and
        the joint limits."""
        n = pattern.n_ticks
        com = preview.com[:, 0]
        fl, fr = pattern.feet["left"], pattern.feet["right"]
        yaw = fl[:, 3] + 0.5 * (fr[:, 3] - fl[:, 3])  # feet yaws are unwrapped along the plan
        Rb_T = _rot_z_batch(-yaw)  # base orientation, transposed (yaw only)
        offset = np.tile(np.asarray(offset0, dtype=float), (n, 1))
        z = self.pelvis_height_m
        feet = {"left": fl, "right": fr}
        R7 = {s: _rot_z_batch(feet[s][:, 3] - yaw) for s in SIDES}

        def ik(pel_xy: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
            legs = np.empty((n, 12))
            reach = {}
            for i, s in enumerate(SIDES):
                d = np.column_stack([feet[s][:, 0] - pel_xy[:, 0], feet[s][:, 1] - pel_xy[:, 1],
                                     feet[s][:, 2] - z])
                p7 = np.einsum("nij,nj->ni", Rb_T, d)
                legs[:, 6 * i:6 * i + 6], reach[s] = leg_ik_batch(self.model, s, R7[s], p7)
            return legs, reach

        for _ in range(self.config.com_iterations):
            pel = com + offset
            legs, _ = ik(pel)
            c_local = self._com_local_batch(legs)
            c_world = np.einsum("nji,nj->ni", Rb_T, c_local)[:, :2] + pel  # R_b @ c (R_b = Rb_T^T)
            offset = offset + (com - c_world)
        pel = com + offset
        legs, reach = ik(pel)
        self._check_reach(pattern, steps, legs, reach)
        pelvis = np.column_stack([pel, np.full(n, z), yaw])
        return legs, pelvis, offset[-1].copy()

    def _check_reach(self, pattern: GaitPattern, steps: Sequence[Footstep], legs: np.ndarray,
                     reach: Mapping[str, np.ndarray]) -> None:
        """Raise InfeasibleFootstep for the first tick out of the legs' reach or limits."""
        bad = np.zeros(pattern.n_ticks, dtype=bool)
        reasons: list[tuple[np.ndarray, Any]] = []
        for i, s in enumerate(SIDES):
            leg = self.model.leg(s)
            far = reach[s] > leg.thigh + leg.shank + 1e-9
            near = reach[s] < abs(leg.thigh - leg.shank) + 1e-6
            reasons.append((far, lambda k, s=s, leg=leg: (
                f"{s} sole out of reach: ankle {reach[s][k] * 1000:.1f} mm from the hip, the leg "
                f"reaches {(leg.thigh + leg.shank) * 1000:.1f} mm")))
            reasons.append((near, lambda k, s=s: f"{s} sole too close to the hip ({reach[s][k] * 1000:.1f} mm)"))
            for jn, name in enumerate(leg.joints):
                jt = self.model.joints[name]
                col = legs[:, 6 * i + jn]
                out = (col < jt.lower - 1e-9) | (col > jt.upper + 1e-9)
                reasons.append((out, lambda k, name=name, col=col, jt=jt: (
                    f"{name} = {col[k]:.3f} rad lies outside [{jt.lower:.3f}, {jt.upper:.3f}]")))
        for mask, _ in reasons:
            bad |= mask
        if not bad.any():
            return
        k = int(np.argmax(bad))
        why = next(text(k) for mask, text in reasons if mask[k])
        i = int(pattern.step_index[k])
        where = (f"footstep {i} ({steps[i].side}, x={steps[i].x:.3f}, y={steps[i].y:.3f}, "
                 f"yaw={steps[i].yaw:.2f})" if 0 <= i < len(steps) else "the final stance")
        raise InfeasibleFootstep(f"{where}: beyond the legs' reach at t = {k * self.dt_s:.2f} s into the plan: {why}")


# --------------------------------------------------------------------------------------
# batch kinematics: a whole plan at once
# --------------------------------------------------------------------------------------


def _rot_z_batch(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _axis_angle_batch(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations by ``angle`` (N,) about one unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    R = np.empty((len(angle), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    return R


def leg_ik_batch(model: RobotModel, side: str, R7: np.ndarray, p7: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leg IK for many sole poses at once: the closed form of :meth:`RobotModel.leg_ik`
    (Kajita et al., *Introduction to Humanoid Robotics*, sec. 2.5), vectorised.

    Parameters
    ----------
    R7 : (N, 3, 3) sole orientations in base_link; p7 : (N, 3) sole positions [m].

    Returns
    -------
    q : (N, 6) hip yaw, hip roll, hip pitch, knee, ankle pitch, ankle roll [rad].
    reach : (N,) ankle-to-hip distance [m] (the caller checks it against the leg's reach).
    """
    leg = model.leg(side)
    ankle = p7 + R7[:, :, 2] * leg.ankle_height
    r = np.einsum("nji,nj->ni", R7, leg.hip[None, :] - ankle)  # ankle -> hip, in the foot frame
    A, B = leg.thigh, leg.shank
    C = np.linalg.norm(r, axis=1)
    Cs = np.maximum(C, 1e-9)
    q5 = np.arccos(np.clip((C * C - A * A - B * B) / (2.0 * A * B), -1.0, 1.0))  # knee
    q6a = np.arcsin(np.clip((A / Cs) * np.sin(np.pi - q5), -1.0, 1.0))
    q7 = np.arctan2(r[:, 1], r[:, 2])  # ankle roll
    q7 = np.where(q7 > np.pi / 2, q7 - np.pi, np.where(q7 < -np.pi / 2, q7 + np.pi, q7))
    q6 = -np.arctan2(r[:, 0], np.where(r[:, 2] >= 0, 1.0, -1.0) * np.hypot(r[:, 1], r[:, 2])) - q6a
    R = R7 @ _axis_angle_batch(np.array([1.0, 0.0, 0.0]), -q7) @ _axis_angle_batch(
        np.array([0.0, 1.0, 0.0]), -q6 - q5)
    q2 = np.arctan2(-R[:, 0, 1], R[:, 1, 1])  # hip yaw
    q3 = np.arctan2(R[:, 2, 1], -R[:, 0, 1] * np.sin(q2) + R[:, 1, 1] * np.cos(q2))  # hip roll
    q4 = np.arctan2(-R[:, 2, 0], R[:, 2, 2])  # hip pitch
    return np.column_stack([q2, q3, q4, q5, q6, q7]), C


def scripted_footsteps(
    feet: Mapping[str, Footstep],
    n_steps: int,
    *,
    length_m: float = 0.06,
    turn_rad: float = 0.0,
    side_m: float = 0.0,
    width_m: float | None = None,
) -> list[Footstep]:
    """A ``/footsteps`` plan (stance pair first) of ``n_steps`` steps from ``feet``.

    Every step advances the path by ``length_m`` along its heading and turns it by
    ``turn_rad``; every step of the leading foot shifts it sideways by ``side_m`` (positive to
    the left; the other foot then closes up, so each foot moves ``side_m``). The soles sit
    ``width_m``/2 beside the path (default: the current stance width). The first swing foot is the one on
    the side of the turn / side step (the foot that must lead), the left one when straight;
    a last step brings the feet side by side.
    """
    if n_steps < 0:
        raise ValueError(f"n_steps {n_steps} must be >= 0")
    for name, v in (("length_m", length_m), ("turn_rad", turn_rad), ("side_m", side_m)):
        if not math.isfinite(v):
            raise ValueError(f"{name} = {v} must be finite")
    mid = _midframe(feet["left"], feet["right"])
    if width_m is None:
        width_m = math.hypot(feet["left"].x - feet["right"].x, feet["left"].y - feet["right"].y)
    lead = "right" if (side_m < 0 or (side_m == 0 and turn_rad < 0)) else "left"
    plan = [feet["left"], feet["right"]]
    path = mid.copy()
    side = lead
    for _ in range(n_steps):
        # the path moves sideways when the leading foot steps out; the other foot closes up
        shift = side_m if side == lead else 0.0
        c, s = math.cos(path[2] + turn_rad / 2), math.sin(path[2] + turn_rad / 2)
        path = np.array([path[0] + c * length_m - s * shift,
                         path[1] + s * length_m + c * shift, path[2] + turn_rad])
        off = width_m / 2 if side == "left" else -width_m / 2
        plan.append(Footstep(side, float(path[0] - off * math.sin(path[2])),
                             float(path[1] + off * math.cos(path[2])), float(wrap_angle(path[2]))))
        side = "right" if side == "left" else "left"
    if n_steps:
        off = width_m / 2 if side == "left" else -width_m / 2
        plan.append(Footstep(side, float(path[0] - off * math.sin(path[2])),
                             float(path[1] + off * math.cos(path[2])), float(wrap_angle(path[2]))))
    return plan


def pose_of_feet(feet: Mapping[str, Footstep]) -> Pose2D:
    """The robot's planar pose: the mid-frame of its soles."""
    m = _midframe(feet["left"], feet["right"])
    return Pose2D(float(m[0]), float(m[1]), float(m[2]))
