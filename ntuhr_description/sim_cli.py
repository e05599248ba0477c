"""``ntuhr sim``: walk the simulated NTUHR-II and measure how well it walks.

``ntuhr sim walk`` builds a :class:`~ntuhr_description.sim.Simulation`, places the robot in
its walking crouch, walks a footstep plan with the
:class:`~ntuhr_description.walking.WalkingController` (joint position targets at 200 Hz over
1 kHz physics, as in ``../shared/notes/pybullet-walking.md``) and reports:

* ``fell``: the trunk tilted beyond 0.8 rad or the pelvis dropped (``Simulation.fallen``);
* ``landing_error_mm``: ``mean`` / ``max`` distance between each simulated sole, once it
  carries the robot (end of the double support after its landing), and its planned footstep;
* ``final_error_m``: the simulated feet's mid-point at the end versus the plan's;
* ``rtf``: simulated time over wall-clock time of the walk, with the head stereo pair
  rendered at ``--cameras`` Hz of simulated time (in other processes, as the simulation node
  does: a renderer still busy when the next pair is due is waited for);
  ``rtf_physics``: simulated time over the wall-clock time of the control ticks alone
  (controller + physics steps) in the same run, the reference the cameras' cost shows against;
  ``rtf_cpu``: simulated time over the CPU time of the busier process (physics or renderer),
  the factor with a free core per process, whatever else loads the machine.

The simulation and its walker (:mod:`ntuhr_description.walker`) and the render workers
(:mod:`ntuhr_description.render`) are shared with the simulation node.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ntuhr_bringup import argtypes
from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import Footstep
from ntuhr_description.render import RENDERERS, StereoWorker
from ntuhr_description.walker import (
    CONTROL_DT_S,
    FEEDBACK_MODES,
    SimWalker,
    WorldSpec,
    build_simulation,
)

# --------------------------------------------------------------------------------------
# walking in the simulation
# --------------------------------------------------------------------------------------


@dataclass
class WalkReport:
    """What one walk measured (see the module docstring)."""

    fell: bool
    landing_errors_m: list[float]
    landing_yaw_errors_rad: list[float]
    final_error_m: float
    sim_time_s: float
    wall_time_s: float
    plan_time_s: float
    steps: int
    camera_frames: int = 0
    camera_hz: float = 0.0
    fell_at_s: float | None = None
    feedback: str = "estimated"
    odometry_error_m: float | None = None
    odometry_heading_error_rad: float | None = None
    cpu_time_s: float = 0.0  # CPU time of this process during the walk (all threads)
    render_cpu_time_s: float = 0.0  # CPU time of the stereo worker processes (sum)
    render_max_cpu_time_s: float = 0.0  # ... of the busiest of them
    physics_wall_time_s: float = 0.0  # wall time inside the control ticks (controller + physics)

    @property
    def rtf_physics(self) -> float:
        """Sim time over the wall time of the control ticks alone, measured in the same walk."""
        return self.sim_time_s / self.physics_wall_time_s if self.physics_wall_time_s > 0 else math.inf

    @property
    def rtf_cpu(self) -> float:
        """Real-time factor the walk would reach on two free cores, from the CPU time the
        processes used (the physics and the renderers run in parallel): sim time over the
        larger of the busiest process's CPU time and half the total. Independent of other
        load on the machine, unlike :attr:`rtf`."""
        busiest = max(self.cpu_time_s, self.render_max_cpu_time_s,
                      (self.cpu_time_s + self.render_cpu_time_s) / 2.0)
        return self.sim_time_s / busiest if busiest > 0 else math.inf

    @property
    def rtf(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        e = np.asarray(self.landing_errors_m) * 1000.0
        y = np.degrees(np.abs(self.landing_yaw_errors_rad))
        return {
            "feedback": self.feedback,
            "fell": self.fell,
            "fell_at_s": self.fell_at_s,
            "steps": self.steps,
            "landing_error_mm": {"mean": round(float(e.mean()), 3) if e.size else None,
                                 "max": round(float(e.max()), 3) if e.size else None},
            "landing_yaw_error_deg": {"mean": round(float(y.mean()), 3) if y.size else None,
                                      "max": round(float(y.max()), 3) if y.size else None},
            "final_error_m": round(self.final_error_m, 5),
            "odometry_error_m": (None if self.odometry_error_m is None
                                 else round(self.odometry_error_m, 5)),
            "odometry_heading_error_deg": (None if self.odometry_heading_error_rad is None
                                           else round(math.degrees(self.odometry_heading_error_rad), 3)),
            "rtf": round(self.rtf, 3),
            "rtf_physics": round(self.rtf_physics, 3),
            "rtf_cpu": round(self.rtf_cpu, 3),
            "cpu_time_s": round(self.cpu_time_s, 3),
            "render_cpu_time_s": round(self.render_cpu_time_s, 3),
            "render_max_cpu_time_s": round(self.render_max_cpu_time_s, 3),
            "sim_time_s": round(self.sim_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "plan_time_s": round(self.plan_time_s, 3),
            "camera_frames": self.camera_frames,
            "camera_hz": round(self.camera_hz, 2),
        }


def walk_in_sim(
    walker: SimWalker,
    footsteps: Sequence[Footstep],
    *,
    cameras_hz: float | None = None,
    stereo: StereoWorker | None = None,
    settle_s: float = 0.3,
    real_time: bool = False,
) -> WalkReport:
    """Walk ``footsteps`` (``/footsteps`` form) to their end and measure the walk.

    ``real_time`` paces the simulation to the wall clock (as the node does by default), so
    the RTF cannot exceed 1 and the renderer gets the CPU the physics does not need.
    Raises :class:`~ntuhr_description.errors.InfeasibleFootstep` before moving for a plan
    the robot cannot walk.
    """
    sim, ctrl = walker.sim, walker.ctrl
    t0 = time.perf_counter()
    plan = ctrl.walk(footsteps)
    plan_time = time.perf_counter() - t0
    n_ds = ctrl.config.gait.ticks(ctrl.config.gait.double_support_s)
    measure: dict[int, list[int]] = {}
    for i, t in enumerate(plan.landing_ticks()):
        measure.setdefault(min(t + n_ds, plan.end_tick - 1), []).append(i)
    sole_link = {s: sim.model.leg(s).sole_link for s in ("left", "right")}
    errors: list[float] = []
    yaw_errors: list[float] = []
    frames = 0
    period = 1.0 / cameras_hz if cameras_hz else None
    next_frame = sim.time_s
    fell, fell_at = False, None
    end_tick = plan.end_tick + int(round(settle_s / CONTROL_DT_S))
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    render0 = stereo.cpu_time_s() if stereo is not None else 0.0
    render_max0 = stereo.max_cpu_time_s() if stereo is not None else 0.0
    sim0 = sim.time_s
    physics_wall = 0.0
    clock = time.perf_counter
    while ctrl.tick < end_tick:
        tick = ctrl.tick
        t_tick = clock()
        walker.tick()
        physics_wall += clock() - t_tick
        for i in measure.get(tick, ()):
            step = plan.steps[i]
            T = sim.link_pose(sole_link[step.side])
            errors.append(math.hypot(T[0, 3] - step.x, T[1, 3] - step.y))
            yaw = math.atan2(T[1, 0], T[0, 0])
            yaw_errors.append(wrap_angle(yaw - step.yaw))
        if period is not None and sim.time_s + 1e-9 >= next_frame:
            if stereo is not None:
                # as the node does: time does not run past a due pair (a busy renderer is waited for)
                if stereo.busy and stereo.poll(timeout_s=10.0) is not None:
                    frames += 1
                stereo.request(sim.time_s, sim.base_pose(), sim.joint_state()[0])
                next_frame += period
            else:
                sim.render_stereo()
                frames += 1
                next_frame += period
        elif stereo is not None and stereo.busy and stereo.poll() is not None:
            frames += 1
        if tick % 20 == 0 and sim.fallen():
            fell, fell_at = True, sim.time_s
            break
        if real_time:  # paced like the node: never ahead of the wall clock
            ahead = (sim.time_s - sim0) - (time.perf_counter() - wall0)
            if ahead > 0:
                time.sleep(ahead)
    if stereo is not None and stereo.poll(timeout_s=1.0) is not None:
        frames += 1
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    render_cpu = stereo.cpu_time_s() - render0 if stereo is not None else 0.0
    render_max = stereo.max_cpu_time_s() - render_max0 if stereo is not None else 0.0
    sim_time = sim.time_s - sim0
    final = plan.final_feet()
    want = np.array([(final["left"].x + final["right"].x) / 2, (final["left"].y + final["right"].y) / 2])
    got = (sim.link_pose(sole_link["left"])[:2, 3] + sim.link_pose(sole_link["right"])[:2, 3]) / 2
    fell = fell or sim.fallen()
    odo = odo_yaw = None
    if walker.estimate is not None:
        from ntuhr_description.estimation import pose_error

        odo, odo_yaw = pose_error(walker.estimate.base_pose, sim.base_pose())
    return WalkReport(
        feedback=walker.mode, odometry_error_m=odo, odometry_heading_error_rad=odo_yaw,
        fell=fell, landing_errors_m=errors, landing_yaw_errors_rad=yaw_errors,
        final_error_m=float(np.linalg.norm(got - want)), sim_time_s=sim_time, wall_time_s=wall,
        plan_time_s=plan_time, steps=len(plan.steps), camera_frames=frames,
        camera_hz=frames / sim_time if sim_time > 0 else 0.0, fell_at_s=fell_at,
        cpu_time_s=cpu, render_cpu_time_s=render_cpu, render_max_cpu_time_s=render_max,
        physics_wall_time_s=physics_wall,
    )


# --------------------------------------------------------------------------------------
# footstep files
# --------------------------------------------------------------------------------------


def load_footsteps(path: str | Path) -> tuple[list[Footstep], tuple[float, float, float] | None]:
    """Footsteps from a JSON file: a list of {side, x, y, yaw} (``ntuhr plan --json``'s
    footsteps) or an object with a ``"footsteps"`` key holding that list.

    Returns the footsteps and the start pose (x, y, yaw) if the object gives one: ``"start"``
    or the first pose of ``"path"`` (``ntuhr plan --json`` has the path from the start)."""
    from ntuhr_bringup.cli import CliError

    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise CliError(f"cannot read footsteps file {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"footsteps file {path} is not JSON: {exc}") from None
    items = doc.get("footsteps") if isinstance(doc, dict) else doc
    if not isinstance(items, list) or not items:
        raise CliError(f"footsteps file {path} holds no footstep list (a list, or an object with 'footsteps')")
    steps = []
    for i, it in enumerate(items):
        try:
            steps.append(Footstep(str(it["side"]), float(it["x"]), float(it["y"]), float(it.get("yaw", 0.0))))
        except (KeyError, TypeError, ValueError) as exc:
            raise CliError(f"footstep {i} of {path} is not {{side, x, y, yaw}}: {exc}") from None
    start = None
    if isinstance(doc, dict):
        pose = doc.get("start")
        if pose is None and isinstance(doc.get("path"), list) and doc["path"]:
            pose = doc["path"][0]
        if isinstance(pose, dict):
            pose = [pose.get("x"), pose.get("y"), pose.get("yaw", 0.0)]
        try:
            if pose is not None:
                vals = [float(v) for v in list(pose)[:3]] + [0.0] * (3 - len(list(pose)[:3]))
                if all(math.isfinite(v) for v in vals):
                    start = (vals[0], vals[1], vals[2])
        except (TypeError, ValueError):
            raise CliError(f"the start pose of {path} is not (x, y, yaw): {pose!r}") from None
    return steps, start


def _start_stance(steps: Sequence[Footstep], width_m: float,
                  start: tuple[float, float, float] | None = None) -> dict[str, Footstep]:
    """Where to stand for a plan from a file: its first pair if it is a stance (one left,
    one right, side by side), else the given start pose, else the origin."""
    if len(steps) >= 2 and {steps[0].side, steps[1].side} == {"left", "right"}:
        a, b = steps[0], steps[1]
        if math.hypot(a.x - b.x, a.y - b.y) < 0.2 and abs(wrap_angle(a.yaw - b.yaw)) < 0.4:
            c, sn = math.cos(a.yaw), math.sin(a.yaw)
            if abs(c * (b.x - a.x) + sn * (b.y - a.y)) <= 0.02:
                return {a.side: a, b.side: b}
    x, y, yaw = start if start is not None else (0.0, 0.0, 0.0)
    w = width_m / 2
    c, sn = math.cos(yaw), math.sin(yaw)
    return {"left": Footstep("left", x - w * sn, y + w * c, yaw),
            "right": Footstep("right", x + w * sn, y - w * c, yaw)}


# --------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------


def register(subparsers) -> None:
    """Add ``ntuhr sim`` (subcommand ``walk``)."""
    sim = subparsers.add_parser("sim", help="the PyBullet simulation of NTUHR-II",
                                description="Run the simulated NTUHR-II without ROS.")
    sub = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    walk = sub.add_parser(
        "walk", help="walk a footstep plan and report falls, landing error and real-time factor",
        description="Walk the simulated robot (ZMP preview control, 200 Hz over 1 kHz physics) "
                    "and print fell, landing_error_mm {mean, max}, final_error_m and rtf.",
    )
    src = walk.add_argument_group("plan (scripted unless --footsteps)")
    src.add_argument("--steps", type=int, default=20, help="number of steps [default 20]")
    src.add_argument("--length", type=argtypes.finite_float, default=0.06, help="step length [m, default 0.06]")
    src.add_argument("--period", type=argtypes.positive_float, default=0.4, help="step period [s, default 0.4]")
    src.add_argument("--arc", type=argtypes.finite_float, default=0.0, metavar="RAD_PER_STEP",
                     help="turn per step [rad] (walk on an arc)")
    src.add_argument("--side", action="store_true",
                     help="side steps: --length sideways (to the left; negative: right)")
    src.add_argument("--footsteps", metavar="FILE",
                     help="JSON footsteps: a list of {side, x, y, yaw} or an object with 'footsteps'")
    walk.add_argument("--cameras", type=argtypes.positive_float, metavar="HZ",
                      help="render the head stereo pair at HZ while walking")
    walk.add_argument("--render-processes", type=int, choices=(1, 2), default=2,
                      help="processes rendering the pair: 2 = one per camera [default 2]")
    walk.add_argument("--renderer", choices=RENDERERS, default="composite",
                      help="composite: the floor in compiled code, the rest by TinyRenderer; "
                           "tiny: TinyRenderer for all (the same images) [default composite]")
    walk.add_argument("--real-time", action="store_true",
                      help="pace the simulation to the wall clock, as the node does (RTF <= 1)")
    walk.add_argument("--in-process-cameras", action="store_true",
                      help="render in the physics process (default: a second process)")
    walk.add_argument("--feedback", choices=FEEDBACK_MODES, default="estimated",
                      help="what the foot placement closes on: the state estimator's sole poses "
                           "(IMU, encoders, sole forces), none, or the simulator's true ones "
                           "[default estimated]")
    walk.add_argument("--open-loop", action="store_true", help="the same as --feedback open_loop")
    walk.add_argument("--solver-iterations", type=int, default=30, metavar="N",
                      help="physics solver iterations per step [default 30]")
    walk.add_argument("--torso-mass-scale", type=argtypes.positive_float, default=1.0, metavar="S",
                      help="scale the torso's mass in the physics only (model error)")
    walk.add_argument("--json", action="store_true", help="print the result as JSON")
    walk.set_defaults(func=cmd_walk)
    sim.set_defaults(func=lambda args: (sim.print_help(), 2)[1])


def cmd_walk(args: argparse.Namespace) -> int:
    from ntuhr_bringup.cli import CliError
    from ntuhr_description.errors import DescriptionError
    from ntuhr_description.gait import GaitConfig
    from ntuhr_description.walking import WalkingConfig, WalkingController, scripted_footsteps

    if args.steps < 0 or args.steps > 1000:
        raise CliError(f"--steps {args.steps} must lie in 0..1000")
    try:
        config = WalkingConfig(gait=GaitConfig(step_period_s=args.period))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.footsteps:
        steps, start = load_footsteps(args.footsteps)
        stance = _start_stance(steps, config.stance_width_m, start)
    else:
        steps = None
        stance = None
    if not (1 <= args.solver_iterations <= 1000):
        raise CliError(f"--solver-iterations {args.solver_iterations} must lie in 1..1000")
    spec = WorldSpec(sim_kwargs={"solver_iterations": args.solver_iterations})
    sim = build_simulation(spec)
    stereo = None
    try:
        if args.torso_mass_scale != 1.0:
            sim.scale_link_mass("torso", args.torso_mass_scale)
        try:
            ctrl = WalkingController(sim.model, stance, config)
        except (ValueError, DescriptionError) as exc:
            raise CliError(f"cannot stand on the plan's first pair: {exc}") from None
        if steps is None:
            if args.side:
                steps = scripted_footsteps(ctrl.feet, args.steps, length_m=0.0, side_m=args.length,
                                           turn_rad=args.arc)
            else:
                steps = scripted_footsteps(ctrl.feet, args.steps, length_m=args.length,
                                           turn_rad=args.arc)
        walker = SimWalker(sim, ctrl, feedback="open_loop" if args.open_loop else args.feedback)
        walker.sim.step(200)  # let the contacts settle before walking
        if args.cameras and not args.in_process_cameras:
            stereo = StereoWorker(spec, processes=args.render_processes, renderer=args.renderer)
        try:
            report = walk_in_sim(walker, steps, cameras_hz=args.cameras, stereo=stereo,
                                 real_time=args.real_time)
        except DescriptionError as exc:
            raise CliError(str(exc)) from None
    finally:
        if stereo is not None:
            stereo.close()
        sim.close()
    out = report.to_dict()
    if args.json:
        print(json.dumps(out))
    else:
        le = out["landing_error_mm"]
        print(f"{'FELL' if report.fell else 'walked'} {report.steps} steps in {out['sim_time_s']:.1f} s "
              f"(sim), landing error mean {le['mean']} mm, max {le['max']} mm, final error "
              f"{out['final_error_m'] * 1000:.1f} mm, RTF {out['rtf']:.2f}"
              + (f", stereo at {out['camera_hz']:.1f} Hz" if args.cameras else ""))
    return 1 if report.fell else 0


if __name__ == "__main__":  # pragma: no cover
    from ntuhr_bringup.cli import main

    sys.exit(main(["sim", *sys.argv[1:]]))
