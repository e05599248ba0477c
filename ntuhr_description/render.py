"""The head stereo pair rendered in other processes that mirror the robot (pybullet, no rclpy).

Used by the simulation node and by ``ntuhr sim walk --cameras``: each worker process
builds the same world (:class:`~ntuhr_description.walker.WorldSpec`) and renders the images
of one instant from the base pose and joint angles it is sent. The images come back through
shared memory (the pipe carries only the request and a short "done"): a 230 kB image sent
through a pipe goes in 64 kB pieces, each waiting for the receiver to be scheduled, and is
pickled and copied on both sides.

Two renderers give the same images (tests/unit/description/test_render_cost.py): ``"tiny"``,
pybullet's TinyRenderer for the whole picture, and ``"composite"`` (the default), the floor
drawn in compiled code and only the other bodies by TinyRenderer
(:class:`~ntuhr_description.floor_render.CompositeRenderer`), about a third of the CPU.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from ntuhr_common.geometry import matrix_to_quaternion
from ntuhr_description.walker import WorldSpec, build_simulation


def _image_views(shm: shared_memory.SharedMemory, n: int, height: int, width: int) -> np.ndarray:
    """(n, height, width, 3) uint8 images over the shared block."""
    return np.ndarray((n, height, width, 3), dtype=np.uint8, buffer=shm.buf)


RENDERERS = ("tiny", "composite")


def _stereo_worker_main(conn, spec: WorldSpec, sides: tuple[str, ...],
                        shm_name: str, renderer: str = "tiny") -> None:  # pragma: no cover - child
    import signal

    # Ctrl-C (or bringup's SIGINT to the process group) is for the parent: it closes the pipe,
    # which ends this loop; a worker whose parent died sees the pipe close the same way.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sim = build_simulation(spec)
        shm = shared_memory.SharedMemory(name=shm_name)
        cc = sim.config.camera
        out = _image_views(shm, len(sides), cc.height, cc.width)
        if renderer == "composite":
            from ntuhr_description.floor_render import CompositeRenderer

            render = CompositeRenderer(sim).render
        else:
            render = sim._render  # noqa: SLF001
        conn.send(("ready", sim.camera_info()))
    except Exception as exc:  # noqa: BLE001 - report any failure to the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    pb, cid, robot = sim.pb, sim.client, sim.robot
    jidx = [sim._joint_index[n] for n in sim.joint_names]  # noqa: SLF001 - mirror by index

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            break
        if msg is None:
            break
        stamp, base, q = msg
        pb.resetBasePositionAndOrientation(robot, base[:3, 3].tolist(), matrix_to_quaternion(base[:3, :3]),
                                           physicsClientId=cid)
        for i, v in zip(jidx, q, strict=True):
            pb.resetJointState(robot, i, float(v), 0.0, physicsClientId=cid)
        poses = dict(zip(("left", "right"), sim.camera_poses(), strict=True))
        for i, side in enumerate(sides):
            out[i] = render(poses[side])
        conn.send(stamp)
    del out
    shm.close()
    sim.close()


class StereoWorker:
    """Renders the head stereo pair in other processes that mirror the robot's pose.

    TinyRenderer costs ~25-70 ms per 320x240 image (more than the physics of a whole control
    tick); rendered beside the physics (the machine has two cores), the physics keeps real
    time. With ``processes=2`` the left and the right image are rendered by one process each,
    in parallel. :meth:`request` sends the base pose and joint angles of one instant;
    :meth:`poll` returns ``(stamp, left, right)`` once the pair is ready. One request is in
    flight at a time (:attr:`busy`). ``renderer`` is one of :data:`RENDERERS`.
    """

    def __init__(self, spec: WorldSpec, *, processes: int = 1, start_timeout_s: float = 60.0,
                 renderer: str = "composite") -> None:
        if processes not in (1, 2):
            raise ValueError(f"processes {processes} must be 1 or 2")
        if renderer not in RENDERERS:
            raise ValueError(f"renderer {renderer!r} is not one of {', '.join(RENDERERS)}")
        from ntuhr_description.sim import SimConfig

        if renderer == "composite":  # compiled here once, so the workers load it from the cache
            from ntuhr_description.floor_render import ensure_compiled

            ensure_compiled()
        self.renderer = renderer

        cam = SimConfig(**dict(spec.sim_kwargs)).camera
        ctx = mp.get_context("spawn")  # fresh interpreters: no forked PyBullet state
        groups = [("left", "right")] if processes == 1 else [("left",), ("right",)]
        self._workers: list[tuple[Any, Any]] = []
        self._shm: list[shared_memory.SharedMemory] = []
        self._images: list[tuple[tuple[str, ...], np.ndarray]] = []  # per worker: its sides, their images
        for sides in groups:
            shm = shared_memory.SharedMemory(create=True, size=len(sides) * cam.height * cam.width * 3)
            self._shm.append(shm)
            self._images.append((sides, _image_views(shm, len(sides), cam.height, cam.width)))
            conn, child = ctx.Pipe()
            proc = ctx.Process(target=_stereo_worker_main, args=(child, spec, sides, shm.name, renderer), daemon=True,
                               name=f"ntuhr-stereo-{'-'.join(sides)}")
            proc.start()
            child.close()
            self._workers.append((conn, proc))
        self.camera_info = None
        try:
            for conn, proc in self._workers:
                try:
                    if not conn.poll(start_timeout_s):
                        raise RuntimeError(f"the stereo worker did not start within {start_timeout_s:.0f} s")
                    kind, payload = conn.recv()
                except (EOFError, OSError) as exc:
                    raise RuntimeError(f"the stereo worker died while starting ({type(exc).__name__}; "
                                       f"exit code {proc.exitcode})") from None
                if kind != "ready":
                    raise RuntimeError(f"the stereo worker failed: {payload}")
                self.camera_info = payload
        except RuntimeError:
            self.close()
            raise
        self._pending: dict[str, np.ndarray] = {}
        self._waiting: set[int] = set()
        self._stamp = 0.0
        self.busy = False

    def request(self, stamp: float, base_pose: np.ndarray, q: np.ndarray) -> bool:
        if self.busy:
            return False
        msg = (stamp, np.asarray(base_pose), np.asarray(q))
        for conn, _ in self._workers:
            conn.send(msg)
        self._stamp, self._pending = stamp, {}
        self._waiting = set(range(len(self._workers)))
        self.busy = True
        return True

    def poll(self, timeout_s: float = 0.0):
        if not self.busy:
            return None
        deadline = time.monotonic() + timeout_s
        for i in sorted(self._waiting):
            conn = self._workers[i][0]
            if conn.poll(max(0.0, deadline - time.monotonic())):
                conn.recv()  # the stamp: the worker's images are in shared memory
                sides, images = self._images[i]
                self._pending.update((side, images[k].copy()) for k, side in enumerate(sides))
                self._waiting.discard(i)
        if self._waiting:
            return None
        self.busy = False
        return self._stamp, self._pending["left"], self._pending["right"]

    def cpu_time_s(self) -> float:
        """CPU time [s] the worker processes have used so far."""
        try:
            import psutil

            total = 0.0
            for _, proc in self._workers:
                t = psutil.Process(proc.pid).cpu_times()
                total += float(t.user + t.system)
            return total
        except Exception:  # noqa: BLE001 - psutil missing or a process gone
            return 0.0

    def max_cpu_time_s(self) -> float:
        """CPU time [s] of the busiest worker process (they run in parallel)."""
        try:
            import psutil

            return max(float(sum(psutil.Process(p.pid).cpu_times()[:2])) for _, p in self._workers)
        except Exception:  # noqa: BLE001
            return 0.0

    def close(self) -> None:
        for conn, _ in self._workers:
            try:
                conn.send(None)
            except (OSError, BrokenPipeError, ValueError):
                pass
        # a worker may be answering a request in flight: drain while they exit
        deadline = time.monotonic() + 5.0
        for conn, proc in self._workers:
            while proc.is_alive() and time.monotonic() < deadline:
                try:
                    if conn.poll(0.05):
                        conn.recv()
                except (EOFError, OSError):
                    break
            proc.join(timeout=max(0.1, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=2.0)
            conn.close()
        self._workers = []
        self._images = []
        for shm in self._shm:
            try:
                shm.close()
            except BufferError:  # another thread still reads a view: the mapping goes with it
                pass
            shm.unlink()
        self._shm = []
