"""The PyBullet simulation of NTUHR-II: physics, joint position control, state, stereo head.

Pure Python + pybullet (no rclpy): the ROS node (``sim_node.py``) and ``ntuhr sim`` drive it.

API (stable)
------------
``Simulation(config=SimConfig(), model=None, rng=None)``
    Its own DIRECT client (several simulations coexist), fixed time step (1 kHz default),
    the robot loaded from the model's URDF (inertias from the file, self-collision between
    non-ancestor links, foot friction), a textured floor, the robot standing on it.
``sim.build_world(omap, WorldConfig(), rng=None)`` / ``sim.load_map_file(path, ...)``
    Obstacles from an occupancy map (merged textured boxes); returns their :class:`Box` es.
``sim.add_box(Box, texture=None)``, ``sim.add_billboard(image, x, y, z, yaw, width_m)``.
``sim.reset_pose(x=0, y=0, yaw=0, q=None, pelvis_drop_m=0)``
    Robot placed with its lower sole on the floor, joints at ``q`` (standing posture by
    default), zero velocities, motor targets = ``q``.
``sim.set_joint_targets(targets) -> list[str]``
    Position targets ({joint: rad} or a (dof,) array in ``model.joint_names`` order);
    clipped into the joint limits (the names clipped are returned), unknown joints raise
    :class:`~ntuhr_description.errors.UnknownJoint`, non-finite values ``ValueError``.
``sim.step(n=1) -> float`` advances n physics steps, returns the sim time [s].
``sim.state() -> SimState`` time, base pose / twist, q, dq, torques, sole poses,
    sole contacts and normal forces. ``sim.link_pose(name)``, ``sim.fallen()``.
``sim.render_stereo() -> (left, right)`` two (240, 320, 3) uint8 RGB images from the head
    cameras (TinyRenderer, no shadows); ``sim.render_depth("left")`` metric depth [m];
    ``sim.camera_info() -> HeadCameras`` (the intrinsics and the stereo projection matrices).
``sim.scale_link_mass(link, factor)`` model errors, ``sim.push(link, force_n, duration_s)``
    disturbances, for robustness tests; ``sim.close()``.
``sim.render_view(eye, target)`` an outside picture (shadows on).
``sim.set_kinematic_state(base_pose, q)`` pose the robot without physics (render mirrors).
PyBullet's quaternions are (x, y, z, w), the order of :mod:`ntuhr_common.geometry`.

Control: PyBullet's position motor applies, per physics step, a force
``kp * (q* - q) / dt-like + kd * (0 - dq)`` clipped to the joint effort. ``positionGain`` is
per physics step: at 1 kHz 0.05-0.1 walks, 0.3 oscillates (see
``../shared/notes/pybullet-walking.md``); the default is 0.08 at 1 kHz and is scaled with
the time step when another one is configured (so 240 Hz gets ~0.33).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ntuhr_common.camera import PinholeCamera
from ntuhr_common.geometry import matrix_to_quaternion, quaternion_to_matrix
from ntuhr_common.maps import load_map
from ntuhr_common.types import SIDES, OccupancyMap
from ntuhr_description.errors import SimulationError, UnknownJoint, UnknownLink
from ntuhr_description.robot_model import RobotModel, load_model, rpy_to_matrix, transform
from ntuhr_description.world import (
    Box,
    WorldBuilder,
    WorldConfig,
    load_image_rgb,
    procedural_texture,
)


@dataclass(frozen=True)
class CameraConfig:
    """The head stereo pair (robot numbers: 320x240, 60 deg horizontal FOV, 60 mm baseline).

    The baseline and the camera poses come from the URDF's ``left_camera_link`` /
    ``right_camera_link``; this only sets the image geometry and the renderer.
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = 60.0
    near_m: float = 0.01
    far_m: float = 20.0
    shadows: bool = False
    light_direction: tuple[float, float, float] = (0.4, 0.3, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.5

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"image size {self.width}x{self.height} must lie in 16..4096 px")
        if not (1.0 <= self.hfov_deg <= 170.0):
            raise ValueError(f"hfov_deg {self.hfov_deg} must lie in 1..170 deg")
        if not (0 < self.near_m < self.far_m):
            raise ValueError(f"clip planes near {self.near_m} / far {self.far_m} must be 0 < near < far")

    @property
    def fx(self) -> float:
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2 * math.atan((self.height / 2) / self.fx))


@dataclass(frozen=True)
class HeadCameras(PinholeCamera):
    """Pinhole intrinsics of both (rectified, identical) head cameras and their baseline [m].

    ``K`` (3, 3); ``P_left`` / ``P_right`` (3, 4) as in sensor_msgs/CameraInfo for a
    rectified pair (``P_right[0, 3] = -fx * baseline``). Pixel centres at integer
    coordinates, so the principal point of a 320x240 image is (159.5, 119.5).
    """

    baseline_m: float
    left_frame: str = "left_camera_optical_frame"
    right_frame: str = "right_camera_optical_frame"

    distortion_model: str = "plumb_bob"

    @property
    def D(self) -> np.ndarray:
        """(5,) distortion coefficients: zero, the renderer is an ideal pinhole."""
        return np.zeros(5)

    @property
    def R(self) -> np.ndarray:
        """(3, 3) rectification rotation: identity, the pair is rendered rectified."""
        return np.eye(3)

    @property
    def P_left(self) -> np.ndarray:
        return np.hstack([self.K, np.zeros((3, 1))])

    @property
    def P_right(self) -> np.ndarray:
        P = self.P_left
        P[0, 3] = -self.fx * self.baseline_m
        return P

    def disparity_px(self, depth_m: float | np.ndarray) -> float | np.ndarray:
        """Disparity [px] of a point at ``depth_m`` along the optical axis."""
        return self.fx * self.baseline_m / np.asarray(depth_m)


@dataclass(frozen=True)
class SimConfig:
    """The simulation's physics and control settings.

    time_step_s : physics step [s] (1 kHz default).
    solver_iterations : constraint solver iterations per step.
    position_gain, velocity_gain : PyBullet motor gains (per physics step; None: 0.08 scaled
        by ``time_step_s / 0.001``, and 1.0).
    max_force_nm : motor torque limit [N m]; None: each joint's URDF effort (3 N m).
    foot_friction, floor_friction : lateral friction coefficients.
    self_collision : collide links that are not ancestors of each other (legs, arms).
    model : installed URDF name (``"ntuhr2"``, ``"ntuhr1"``) or a path.
    camera : the head stereo cameras.
    world : floor and map-to-box settings.
    """

    time_step_s: float = 0.001
    solver_iterations: int = 50
    gravity_m_s2: float = 9.81
    position_gain: float | None = None
    velocity_gain: float = 1.0
    max_force_nm: float | None = None
    foot_friction: float = 1.0
    floor_friction: float = 1.0
    self_collision: bool = True
    model: str = "ntuhr2"
    camera: CameraConfig = field(default_factory=CameraConfig)
    world: WorldConfig = field(default_factory=WorldConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_step_s) and 1e-4 <= self.time_step_s <= 0.02):
            raise ValueError(f"time_step_s {self.time_step_s} must lie in 1e-4..0.02 s")
        if not (1 <= self.solver_iterations <= 1000):
            raise ValueError(f"solver_iterations {self.solver_iterations} must lie in 1..1000")
        if self.position_gain is not None and not (0 < self.position_gain <= 1):
            raise ValueError(f"position_gain {self.position_gain} must lie in (0, 1]")
        if not (0 <= self.velocity_gain <= 10):
            raise ValueError(f"velocity_gain {self.velocity_gain} must lie in 0..10")
        if self.max_force_nm is not None and not (self.max_force_nm > 0):
            raise ValueError(f"max_force_nm {self.max_force_nm} must be positive [N m]")
        for name in ("foot_friction", "floor_friction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 10):
                raise ValueError(f"{name} {v} must lie in 0..10")
        if not (math.isfinite(self.gravity_m_s2) and self.gravity_m_s2 >= 0):
            raise ValueError(f"gravity {self.gravity_m_s2} must be >= 0 [m/s^2]")

    @property
    def kp(self) -> float:
        if self.position_gain is not None:
            return self.position_gain
        return min(1.0, 0.08 * self.time_step_s / 0.001)


@dataclass(frozen=True)
class SimState:
    """A snapshot of the simulated robot (world = map frame).

    base_pose : (4, 4) ``base_link`` in the world. base_twist : (6,) linear [m/s] and angular
    [rad/s] velocity in the world. q, dq, torque : (dof,) in ``joint_names`` order [rad,
    rad/s, N m]. sole_poses : {side: (4, 4)}. sole_contact : {side: bool}. sole_force_n :
    {side: total normal contact force [N]}.
    """

    time_s: float
    base_pose: np.ndarray
    base_twist: np.ndarray
    joint_names: tuple[str, ...]
    q: np.ndarray
    dq: np.ndarray
    torque: np.ndarray
    sole_poses: dict[str, np.ndarray]
    sole_contact: dict[str, bool]
    sole_force_n: dict[str, float]

    def joint_positions(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.joint_names, self.q, strict=True)}


class Simulation:
    """One simulated NTUHR robot in its own PyBullet DIRECT client.

    Parameters
    ----------
    config : physics, control, camera and world settings.
    model : the kinematic model (default: loaded from ``config.model``).
    rng : randomness for the generated textures (default: a fixed seed, so two runs render
        the same images).
    """

    def __init__(self, config: SimConfig | None = None, model: RobotModel | None = None,
                 rng: np.random.Generator | None = None) -> None:
        import pybullet as pb  # lazy: importing this module stays cheap

        self.config = config or SimConfig()
        self.model = model or load_model(self.config.model)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.pb = pb
        self.client = pb.connect(pb.DIRECT)
        if self.client < 0:
            raise SimulationError("could not start a PyBullet DIRECT client")
        self._closed = False
        try:
            self._setup()
        except Exception:
            self.close()
            raise

    # ---- construction -------------------------------------------------------------------
    def _setup(self) -> None:
        pb, cid, cfg, m = self.pb, self.client, self.config, self.model
        pb.setPhysicsEngineParameter(
            fixedTimeStep=cfg.time_step_s, numSolverIterations=cfg.solver_iterations,
            numSubSteps=0, deterministicOverlappingPairs=1, physicsClientId=cid,
        )
        pb.setGravity(0, 0, -cfg.gravity_m_s2, physicsClientId=cid)
        self.world = WorldBuilder(pb, cid)
        self.floor = self.world.add_floor(self._rng, size_m=(40.0, 40.0),
                                          tile_m=cfg.world.floor_tile_m,
                                          friction=cfg.floor_friction)
        flags = pb.URDF_USE_INERTIA_FROM_FILE
        if cfg.self_collision:
            flags |= pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
        if m.path is None:
            raise SimulationError("the model has no URDF file to load")
        self.robot = pb.loadURDF(str(m.path), [0, 0, 1.0], flags=flags, physicsClientId=cid)
        if self.robot < 0:
            raise SimulationError(f"PyBullet could not load {m.path}")
        self._link_index: dict[str, int] = {
            pb.getBodyInfo(self.robot, physicsClientId=cid)[0].decode(): -1}
        self._joint_index: dict[str, int] = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=cid)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=cid)
            self._link_index[info[12].decode()] = i
            if info[2] != pb.JOINT_FIXED:
                self._joint_index[info[1].decode()] = i
        missing = set(m.joint_names) - set(self._joint_index)
        if missing:
            raise SimulationError(f"PyBullet lost joints {sorted(missing)} of {m.path}")
        self.joint_names: tuple[str, ...] = m.joint_names
        self._jidx = [self._joint_index[n] for n in self.joint_names]
        self._forces = [cfg.max_force_nm if cfg.max_force_nm is not None else float(e)
                        for e in m.effort]
        self._kp = cfg.kp
        self._kd = cfg.velocity_gain
        self._feet = {s: self._link_index[self.model.chain(self.model.leg(s).sole_link)[-1].parent]
                      for s in SIDES}
        self._soles = {s: self._link_index[self.model.leg(s).sole_link] for s in SIDES}
        # frictionAnchor: a sole in stick contact stays where it touched down. Without it the
        # solver's residual slip creeps: standing still, NTUHR-II turned 0.19 rad in 40 s at 30
        # solver iterations (0.07 at 50); with it, 0.000 at either.
        for s in SIDES:
            pb.changeDynamics(self.robot, self._feet[s], lateralFriction=cfg.foot_friction,
                              spinningFriction=0.005, rollingFriction=0.0, restitution=0.0,
                              frictionAnchor=1, physicsClientId=cid)
        # no joint is left with PyBullet's default velocity motor: all run position control
        self._targets = np.zeros(m.dof)
        self._steps = 0
        self._push: tuple[int, list[float], list[float] | None] = (-1, [0.0] * 3, None)
        self._push_steps = 0
        cams = ("left_camera_link", "right_camera_link")
        if all(c in self._link_index for c in cams):
            self._cams = tuple(self._link_index[c] for c in cams)
            baseline = m.dimensions.camera_baseline_m
        else:
            self._cams = ()
            baseline = math.nan
        cc = cfg.camera
        self._cam_info = HeadCameras(fx=cc.fx, fy=cc.fx, cx=(cc.width - 1) / 2, cy=(cc.height - 1) / 2,
                                     width=cc.width, height=cc.height, baseline_m=baseline)
        self._proj = pb.computeProjectionMatrixFOV(cc.vfov_deg, cc.width / cc.height,
                                                   cc.near_m, cc.far_m)
        self.reset_pose()

    def close(self) -> None:
        """Disconnect the client and remove generated texture files."""
        if not self._closed:
            self._closed = True
            try:
                self.pb.disconnect(physicsClientId=self.client)
            except Exception:  # noqa: BLE001 - already gone
                pass
            if hasattr(self, "world"):
                self.world.close()

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # a forgotten close must not leak a client
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass

    # ---- world --------------------------------------------------------------------------
    def build_world(self, omap: OccupancyMap, config: WorldConfig | None = None,
                    rng: np.random.Generator | None = None) -> list[Box]:
        """Obstacles for the occupied cells of ``omap`` (textured boxes); returns the boxes."""
        cfg = config or self.config.world
        n0 = len(self.world.boxes)
        self.world.add_map(omap, cfg, rng if rng is not None else self._rng)
        # the floor's visual grows to cover the map and a margin (the collision plane is
        # infinite already)
        w, h = omap.width * omap.resolution, omap.height * omap.resolution
        c, s = math.cos(omap.origin_yaw), math.sin(omap.origin_yaw)
        xs = [omap.origin_x + c * u - s * v for u in (0, w) for v in (0, h)]
        ys = [omap.origin_y + s * u + c * v for u in (0, w) for v in (0, h)]
        m = cfg.floor_margin_m
        self.world.fit_floor(min(xs) - m, min(ys) - m, max(xs) + m, max(ys) + m)
        return self.world.boxes[n0:]

    def load_map_file(self, path: str | Path, config: WorldConfig | None = None,
                      rng: np.random.Generator | None = None, *,
                      resolution: float | None = None) -> OccupancyMap:
        """Build the world from a map file (ROS .yaml/.pgm or Moving AI .map, whose cell size
        is ``resolution`` [m/cell], default 0.05); returns the map.

        Raises :class:`ntuhr_common.errors.MapError` for a file that cannot be read."""
        omap = load_map(path, resolution=resolution)
        self.build_world(omap, config, rng)
        return omap

    def add_box(self, box: Box, texture: np.ndarray | None = None,
                rng: np.random.Generator | None = None, tile_m: float | None = None) -> int:
        """One static textured box (a procedural texture unless ``texture`` is given)."""
        rng = rng if rng is not None else self._rng
        img = texture if texture is not None else procedural_texture(rng, self.config.world.texture_px)
        return self.world.add_box(box, self.world.texture(img),
                                  tile_m=tile_m or self.config.world.texture_tile_m)

    def add_billboard(self, image: np.ndarray | str | Path, x: float, y: float, z: float,
                      yaw: float, width_m: float, height_m: float | None = None) -> int:
        """A face billboard: ``image`` (RGB array or image file) upright on a thin panel
        centred at (x, y, z) [m], facing direction ``yaw`` [rad]; returns its body id."""
        if isinstance(image, (str, Path)):
            image = load_image_rgb(image)
        return self.world.add_billboard(image, x, y, z, yaw, width_m, height_m)

    # ---- robot state ----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._steps * self.config.time_step_s

    @property
    def dt(self) -> float:
        return self.config.time_step_s

    def link_index(self, link: str) -> int:
        try:
            return self._link_index[link]
        except KeyError:
            raise UnknownLink(f"link {link!r} is not in the simulated {self.model.name}") from None

    def reset_pose(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0,
                   q: Mapping[str, float] | np.ndarray | None = None,
                   pelvis_drop_m: float = 0.0, clearance_m: float = 0.0) -> None:
        """Place the robot: heading ``yaw`` at (x, y), joints at ``q`` (standing posture by
        default), the lowest sole corner ``clearance_m`` above the floor, at rest."""
        pb, cid, m = self.pb, self.client, self.model
        qv = m.q_vector(q if q is not None else m.standing_posture(pelvis_drop_m))
        bad = m.limit_violations(qv)
        if bad:
            raise SimulationError(f"reset pose outside the joint limits: {bad}")
        if not np.all(np.isfinite(qv)) or not all(map(math.isfinite, (x, y, yaw))):
            raise ValueError("reset pose is not finite")
        base = transform(rpy_to_matrix(0, 0, yaw), (x, y, 0.0))
        F = m.forward_kinematics(qv, base)
        sl, sw, _ = m.dimensions.sole_size_m
        corners = np.array([[a * sl / 2, b * sw / 2, 0, 1] for a in (-1, 1) for b in (-1, 1)])
        zmin = min(float((F[m.leg(s).sole_link] @ corners.T)[2].min()) for s in SIDES)
        base[2, 3] = -zmin + clearance_m
        pb.resetBasePositionAndOrientation(self.robot, base[:3, 3].tolist(),
                                           matrix_to_quaternion(base[:3, :3]), physicsClientId=cid)
        pb.resetBaseVelocity(self.robot, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        for n, i in zip(self.joint_names, self._jidx, strict=True):
            pb.resetJointState(self.robot, i, float(qv[m.index[n]]), 0.0, physicsClientId=cid)
        self._targets = qv.copy()
        self._apply()

    def set_kinematic_state(self, base_pose: np.ndarray, q: np.ndarray | Mapping[str, float]) -> None:
        """Put the robot at ``base_pose`` (4, 4) with joints ``q``, at rest, without touching
        the motor targets: for a render-only mirror of another simulation (a second process
        that draws the stereo pair while the first one runs the physics)."""
        T = np.asarray(base_pose, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"base pose must be a finite (4, 4) transform, got shape {T.shape}")
        qv = self.model.q_vector(q)
        if not np.all(np.isfinite(qv)):
            raise ValueError("joint positions are not finite")
        pb, cid = self.pb, self.client
        pb.resetBasePositionAndOrientation(self.robot, T[:3, 3].tolist(),
                                           matrix_to_quaternion(T[:3, :3]), physicsClientId=cid)
        for i, v in zip(self._jidx, qv.tolist(), strict=True):
            pb.resetJointState(self.robot, i, v, 0.0, physicsClientId=cid)

    def joint_index(self, joint: str) -> int:
        """PyBullet joint index of a movable joint."""
        try:
            return self._joint_index[joint]
        except KeyError:
            raise UnknownJoint(f"joint {joint!r} is not a movable joint of {self.model.name}") from None

    def standing_height(self, pelvis_drop_m: float = 0.0) -> float:
        """``base_link`` height [m] above the floor in the standing posture."""
        return self.model.dimensions.base_height_m - pelvis_drop_m

    def set_joint_targets(self, targets: Mapping[str, float] | np.ndarray | Sequence[float]) -> list[str]:
        """Position targets; values outside the limits are clipped (their names returned).

        A mapping may name any subset of the joints (the others keep their targets); an
        array must hold all ``dof`` values in ``joint_names`` order.
        """
        m = self.model
        if isinstance(targets, Mapping):
            new = self._targets.copy()
            for n, v in targets.items():
                i = m.index.get(n)
                if i is None:
                    raise UnknownJoint(f"joint {n!r} is not a movable joint of {m.name}")
                new[i] = float(v)
        else:
            new = np.asarray(targets, dtype=float)
            if new.shape != (m.dof,):
                raise ValueError(f"joint targets have shape {new.shape}, expected ({m.dof},)")
            new = new.copy()
        if not np.all(np.isfinite(new)):
            bad = [m.joint_names[i] for i in np.flatnonzero(~np.isfinite(new))]
            raise ValueError(f"joint targets are not finite for {bad}")
        clipped = np.clip(new, m.lower, m.upper)
        names = [m.joint_names[i] for i in np.flatnonzero(clipped != new)]
        self._targets = clipped
        self._apply()
        return names

    def set_gains(self, position_gain: float | None = None, velocity_gain: float | None = None,
                  max_force_nm: float | None = None) -> None:
        """Change the motor gains / torque limit for the following steps."""
        if position_gain is not None:
            if not (0 < position_gain <= 1):
                raise ValueError(f"position_gain {position_gain} must lie in (0, 1]")
            self._kp = float(position_gain)
        if velocity_gain is not None:
            if not (0 <= velocity_gain <= 10):
                raise ValueError(f"velocity_gain {velocity_gain} must lie in 0..10")
            self._kd = float(velocity_gain)
        if max_force_nm is not None:
            if not (max_force_nm > 0):
                raise ValueError(f"max_force_nm {max_force_nm} must be positive [N m]")
            self._forces = [float(max_force_nm)] * self.model.dof
        self._apply()

    @property
    def joint_targets(self) -> np.ndarray:
        return self._targets.copy()

    def _apply(self) -> None:
        n = len(self._jidx)
        self.pb.setJointMotorControlArray(
            self.robot, self._jidx, self.pb.POSITION_CONTROL,
            targetPositions=self._targets.tolist(), targetVelocities=[0.0] * n,
            forces=self._forces, positionGains=[self._kp] * n, velocityGains=[self._kd] * n,
            physicsClientId=self.client,
        )

    def step(self, n: int = 1) -> float:
        """Advance ``n`` physics steps; returns the simulation time [s]."""
        if n < 0:
            raise ValueError(f"step count {n} must be >= 0")
        if self._closed:
            raise SimulationError("the simulation is closed")
        step, cid = self.pb.stepSimulation, self.client
        for _ in range(int(n)):
            step(physicsClientId=cid)
            self._steps += 1
            if self._push_steps > 0:
                self._push_steps -= 1
                if self._push_steps > 0:
                    self._apply_push()
        return self.time_s

    def push(self, link: str, force_n: Sequence[float], duration_s: float,
             point: Sequence[float] | None = None) -> None:
        """Push a link with a constant world-frame force [N] for ``duration_s`` (rounded to
        whole physics steps) at ``point`` (world, default the link's CoM): disturbance tests.
        """
        f = np.asarray(force_n, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"push force must be 3 finite numbers [N], got {force_n!r}")
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"push duration {duration_s} must be positive [s]")
        self._push = (self.link_index(link), f.tolist(),
                      None if point is None else [float(v) for v in point])
        self._push_steps = max(1, round(duration_s / self.config.time_step_s))
        self._apply_push()

    def _apply_push(self) -> None:
        i, f, point = self._push
        if point is None:
            if i < 0:
                point = list(self.pb.getBasePositionAndOrientation(
                    self.robot, physicsClientId=self.client)[0])
            else:
                point = list(self.pb.getLinkState(self.robot, i, physicsClientId=self.client)[0])
        # PyBullet clears external forces after every step: re-applied each step
        self.pb.applyExternalForce(self.robot, i, f, point, self.pb.WORLD_FRAME,
                                   physicsClientId=self.client)

    def base_pose(self) -> np.ndarray:
        """(4, 4) pose of ``base_link`` in the world."""
        pos, orn = self.pb.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        # base_link's inertial frame is its link frame (zero inertial origin in our URDFs)
        return transform(quaternion_to_matrix(orn), pos)

    def link_pose(self, link: str) -> np.ndarray:
        """(4, 4) world pose of a link frame, as PyBullet has it."""
        i = self.link_index(link)
        if i < 0:
            return self.base_pose()
        st = self.pb.getLinkState(self.robot, i, computeForwardKinematics=True,
                                  physicsClientId=self.client)
        return transform(quaternion_to_matrix(st[5]), st[4])

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, torque), each (dof,) in ``joint_names`` order."""
        js = self.pb.getJointStates(self.robot, self._jidx, physicsClientId=self.client)
        return (np.array([s[0] for s in js]), np.array([s[1] for s in js]),
                np.array([s[3] for s in js]))

    def sole_contacts(self) -> dict[str, float]:
        """{side: total normal force [N] between that foot and anything but the robot}."""
        out = {}
        for s in SIDES:
            pts = self.pb.getContactPoints(bodyA=self.robot, linkIndexA=self._feet[s],
                                           physicsClientId=self.client)
            out[s] = float(sum(p[9] for p in pts if p[2] != self.robot))
        return out

    def self_contacts(self) -> list[tuple[str, str]]:
        """Pairs of robot links currently touching each other."""
        names = {i: n for n, i in self._link_index.items()}
        pts = self.pb.getContactPoints(bodyA=self.robot, bodyB=self.robot,
                                       physicsClientId=self.client)
        return sorted({tuple(sorted((names[p[3]], names[p[4]]))) for p in pts})

    def state(self) -> SimState:
        pb, cid = self.pb, self.client
        q, dq, tau = self.joint_state()
        lin, ang = pb.getBaseVelocity(self.robot, physicsClientId=cid)
        sts = pb.getLinkStates(self.robot, [self._soles[s] for s in SIDES],
                               computeForwardKinematics=True, physicsClientId=cid)
        soles = {s: transform(quaternion_to_matrix(st[5]), st[4]) for s, st in zip(SIDES, sts, strict=True)}
        forces = self.sole_contacts()
        return SimState(
            time_s=self.time_s, base_pose=self.base_pose(), base_twist=np.array([*lin, *ang]),
            joint_names=self.joint_names, q=q, dq=dq, torque=tau, sole_poses=soles,
            sole_contact={s: forces[s] > 0 for s in SIDES}, sole_force_n=forces,
        )

    def center_of_mass(self) -> np.ndarray:
        """(3,) whole-body CoM [m] from PyBullet's link states (a check on the model)."""
        pb, cid = self.pb, self.client
        pos, _ = pb.getBasePositionAndOrientation(self.robot, physicsClientId=cid)
        acc = np.array(pos) * pb.getDynamicsInfo(self.robot, -1, physicsClientId=cid)[0]
        total = pb.getDynamicsInfo(self.robot, -1, physicsClientId=cid)[0]
        idx = list(range(pb.getNumJoints(self.robot, physicsClientId=cid)))
        for i, st in zip(idx, pb.getLinkStates(self.robot, idx, computeForwardKinematics=True,
                                               physicsClientId=cid), strict=True):
            mass = pb.getDynamicsInfo(self.robot, i, physicsClientId=cid)[0]
            acc += mass * np.array(st[0])
            total += mass
        return acc / total

    def fallen(self, min_height_fraction: float = 0.6, max_tilt_rad: float = 0.8) -> bool:
        """True when ``base_link`` dropped below a fraction of its standing height above the
        lower sole or the trunk tilted more than ``max_tilt_rad``."""
        T = self.base_pose()
        tilt = math.acos(max(-1.0, min(1.0, T[2, 2])))
        soles = self.state().sole_poses
        floor = min(soles[s][2, 3] for s in SIDES)
        return bool(T[2, 3] - floor < min_height_fraction * self.model.dimensions.base_height_m
                    or tilt > max_tilt_rad)

    def scale_link_mass(self, link: str, factor: float) -> float:
        """Multiply a link's mass (and inertia) in the physics only; returns the new mass."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"mass factor {factor} must be positive")
        i = self.link_index(link)
        info = self.pb.getDynamicsInfo(self.robot, i, physicsClientId=self.client)
        mass = info[0] * factor
        self.pb.changeDynamics(self.robot, i, mass=mass,
                               localInertiaDiagonal=[v * factor for v in info[2]],
                               physicsClientId=self.client)
        return float(mass)

    def total_mass(self) -> float:
        return float(sum(self.pb.getDynamicsInfo(self.robot, i, physicsClientId=self.client)[0]
                         for i in range(-1, self.pb.getNumJoints(self.robot,
                                                                 physicsClientId=self.client))))

    # ---- cameras -----------------------------------------------------------------------
    def camera_info(self) -> HeadCameras:
        return self._cam_info

    def camera_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses (4, 4) of ``left_camera_link`` and ``right_camera_link`` (x forward)."""
        if not self._cams:
            raise SimulationError(f"{self.model.name} has no head cameras")
        sts = self.pb.getLinkStates(self.robot, list(self._cams), computeForwardKinematics=True,
                                    physicsClientId=self.client)
        return tuple(transform(quaternion_to_matrix(st[5]), st[4]) for st in sts)  # type: ignore[return-value]

    def _render(self, T: np.ndarray, depth: bool = False):
        pb, cc = self.pb, self.config.camera
        eye = T[:3, 3]
        view = pb.computeViewMatrix(eye.tolist(), (eye + T[:3, 0]).tolist(), T[:3, 2].tolist())
        flags = pb.ER_NO_SEGMENTATION_MASK
        w, h, rgba, zbuf, _ = pb.getCameraImage(
            cc.width, cc.height, view, self._proj, renderer=pb.ER_TINY_RENDERER,
            shadow=int(cc.shadows), lightDirection=list(cc.light_direction),
            lightAmbientCoeff=cc.ambient, lightDiffuseCoeff=cc.diffuse, lightSpecularCoeff=0.0,
            flags=flags, physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy()
        if not depth:
            return rgb
        zb = np.asarray(zbuf, dtype=np.float64).reshape(h, w)
        n, f = cc.near_m, cc.far_m
        return rgb, (f * n / (f - (f - n) * zb)).astype(np.float32)

    def render_view(self, eye: Sequence[float], target: Sequence[float], *, width: int = 640,
                    height: int = 480, vfov_deg: float = 40.0) -> np.ndarray:
        """(height, width, 3) uint8 RGB image from an outside camera at ``eye`` looking at
        ``target`` (world [m], z up): pictures and debugging."""
        e, t = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
        if e.shape != (3,) or t.shape != (3,) or np.allclose(e, t):
            raise ValueError("eye and target must be two different 3-D points")
        pb, cc = self.pb, self.config.camera
        view = pb.computeViewMatrix(e.tolist(), t.tolist(), [0, 0, 1])
        proj = pb.computeProjectionMatrixFOV(vfov_deg, width / height, cc.near_m, cc.far_m)
        w, h, rgba, _, _ = pb.getCameraImage(
            width, height, view, proj, renderer=pb.ER_TINY_RENDERER, shadow=1,
            lightDirection=list(cc.light_direction), flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy()

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        """The head stereo pair: two (H, W, 3) uint8 RGB images (left, right)."""
        left, right = self.camera_poses()
        return self._render(left), self._render(right)

    def render_depth(self, side: str = "left") -> np.ndarray:
        """(H, W) float32 depth along the optical axis [m] seen by one head camera."""
        if side not in SIDES:
            raise ValueError(f"camera side {side!r} is not 'left' or 'right'")
        T = self.camera_poses()[SIDES.index(side)]
        return self._render(T, depth=True)[1]
