"""The simulated robot stepped with its walking controller (pybullet, no rclpy).

:class:`WorldSpec` is everything needed to build the same world in any process (the
simulation node's physics, the render workers of :mod:`ntuhr_description.render`,
``ntuhr sim walk``); :func:`build_simulation` builds it. :class:`SimWalker` steps a
:class:`~ntuhr_description.sim.Simulation` and a
:class:`~ntuhr_description.walking.WalkingController` together, one control tick at a time,
with the robot's sensors and state estimator. Used by the simulation node and by the CLI.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ntuhr_common.geometry import wrap_angle

CONTROL_DT_S = 0.005  # 200 Hz control over the simulation's physics step


@dataclass(frozen=True)
class WorldSpec:
    """Everything needed to rebuild the same world in another process (same textures: the
    same seed and the same order of construction)."""

    seed: int = 0
    map_path: str | None = None
    map_data: tuple[np.ndarray, float, float, float] | None = None  # (data, resolution, ox, oy)
    billboards: tuple[tuple[np.ndarray, float, float, float, float, float], ...] = ()
    sim_kwargs: Mapping[str, Any] = field(default_factory=dict)


def build_simulation(spec: WorldSpec):
    """A :class:`Simulation` with the world of ``spec`` (the same in every process)."""
    from ntuhr_common.types import OccupancyMap
    from ntuhr_description.sim import SimConfig, Simulation

    sim = Simulation(SimConfig(**dict(spec.sim_kwargs)), rng=np.random.default_rng(spec.seed))
    if spec.map_path:
        sim.load_map_file(spec.map_path)
    elif spec.map_data is not None:
        data, res, ox, oy = spec.map_data
        sim.build_world(OccupancyMap(data=data, resolution=res, origin_x=ox, origin_y=oy))
    for image, x, y, z, yaw, width in spec.billboards:
        sim.add_billboard(image, x, y, z, yaw, width)
    return sim



FEEDBACK_MODES = ("estimated", "open_loop", "ground_truth")


class SimWalker:
    """A simulation and a walking controller stepped together (no ROS).

    One :meth:`tick` is one control period: the controller's leg targets and the upper-body
    posture go to the motors, then ``CONTROL_DT_S / sim.dt`` physics steps run, then the
    robot's sensors are read (:class:`~ntuhr_description.sensors.SimSensors`) and its state
    estimator updated (:class:`~ntuhr_description.estimation.StateEstimator`).

    feedback : where the closed-loop foot placement takes the sole poses from:
        ``"estimated"`` (default: the estimator's, from the IMU, encoders and sole forces,
        what the real robot has), ``"ground_truth"`` (the simulator's true sole poses: a
        reference only a simulation has) or ``"open_loop"`` (none: the plan's joint
        targets). ``True`` / ``False`` are read as ``"ground_truth"`` / ``"open_loop"``.
    sensors : noise and bias of the simulated sensors; estimator : the estimator's gains.
    """

    def __init__(self, sim, controller, *, feedback: str | bool = "estimated",
                 sensors=None, estimator=None) -> None:
        from ntuhr_description.estimation import StateEstimator
        from ntuhr_description.sensors import SimSensors

        if feedback is True or feedback is False:
            feedback = "ground_truth" if feedback else "open_loop"
        if feedback not in FEEDBACK_MODES:
            raise ValueError(f"feedback {feedback!r} is not one of {FEEDBACK_MODES}")
        self.sim = sim
        self.ctrl = controller
        self.mode = feedback
        self._sole_links = tuple(sim.model.leg(s).sole_link for s in ("left", "right"))
        ratio = CONTROL_DT_S / sim.dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"the physics step {sim.dt} s must divide the control period {CONTROL_DT_S} s")
        self.substeps = int(round(ratio))
        base = controller.standing_base()
        sim.reset_pose(base.x, base.y, base.yaw, q=controller.joint_vector())
        self.sensors = SimSensors(sim, sensors)
        feet = controller.feet
        mid = ((feet["left"].x + feet["right"].x) / 2, (feet["left"].y + feet["right"].y) / 2,
               feet["left"].yaw + wrap_angle(feet["right"].yaw - feet["left"].yaw) / 2)
        self.estimator = StateEstimator(sim.model, estimator, start=mid)
        self.reading = None
        self.estimate = None

    @property
    def feedback(self) -> bool:
        """True when the foot placement is closed (on the estimate or the truth)."""
        return self.mode != "open_loop"

    def reset(self) -> None:
        """After the robot was placed anew: restart the sensors and the odometry."""
        self.sensors.reset()
        self.estimator.reset()
        self.reading = self.estimate = None

    def sense(self):
        """Read the sensors and update the estimator (once per control tick, after the
        physics); returns the :class:`~ntuhr_description.sensors.SensorReading`."""
        r = self.sensors.read()
        self.reading = r
        est = self.estimator.update(r.time_s, r.imu.angular_velocity, r.imu.linear_acceleration,
                                    r.q, {s: float(w.force[2]) for s, w in r.wrenches.items()})
        if est is not None:
            self.estimate = est
        return r

    def true_soles(self) -> dict[str, tuple[float, float, float]]:
        """The simulator's sole poses (x, y, yaw): ground truth, for scoring."""
        out = {}
        for side, link in zip(("left", "right"), self._sole_links, strict=True):
            T = self.sim.link_pose(link)
            out[side] = (float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0]))
        return out

    def measured_soles(self) -> dict[str, tuple[float, float, float]] | None:
        """The sole poses the foot placement closes on (None: open loop, or no estimate yet)."""
        if self.mode == "ground_truth":
            return self.true_soles()
        if self.mode == "estimated" and self.estimate is not None:
            return self.estimate.sole_xy_yaw()
        return None

    def tick(self) -> None:
        if self.reading is None:
            self.sense()
        measured = self.measured_soles()
        self.sim.set_joint_targets(self.ctrl.joint_vector(self.ctrl.step(measured)))
        self.sim.step(self.substeps)
        self.sense()
