"""One recording of the simulated closed loop per test module, made as a user makes one.

``sim_recording`` runs ``ntuhr bringup --only sim state stereo planner --record BAG`` in the
obstacle world (its own ROS domain, loopback) and, once the recorder records /depth, /odom
and camera_info, ``ntuhr bringup --only mapping`` beside it (a map sums every frame since
the mapper started: the bag must hold them all). It sends the goal (1.7, 0, 0) once the
planner has a map (with ``ntuhr goal --wait-for`` the planner and the recorder), lets the robot walk and
the map grow until the mapper has published ``WALK_MAPS`` more maps that know a cell (it
publishes on a sim-time timer: a number of maps is a length in sim time, whatever the
machine's load), and stops both bringups with SIGINT, as a user ends a recording. The bag lives in pytest's tmp folder; nothing is committed. Replay tests (and
``ntuhr plot``) read it; nothing writes to it.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from ntuhr_bringup.env import configure_environment
from tests.conftest import REPO, ProcessGroup, acquire_domain_id, release_domain_id
from tests.helpers import wait_for

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
UPSTREAM = ("sim", "state", "stereo", "planner")  # and "mapping", started second (/odom: state)
MAPPING_INPUTS = ("/depth", "/odom", "/stereo/left/camera_info")
WORLD = REPO / "ntuhr_description" / "worlds" / "obstacle.yaml"
GOAL = (1.7, 0.0, 0.0)  # behind the box of the obstacle world [m, m, rad]
#: recording length after the first plan, in /map messages that know a cell (1 per sim second
#: at the default publish_rate_hz): the robot walks, the map grows; the mapping replay test
#: needs >= 5 of them in the bag
WALK_MAPS = 8


def closed_loop_config(path: Path) -> Path:
    """The user config of the closed loop in the obstacle world (sim time everywhere).

    The planner's wall-clock time limit per plan is widened from its 2 s: on this shared test
    machine a plan can take longer than on a robot that has its cores to itself, and a plan
    that times out (live or replayed) is a fact of the machine's load, not of the planner
    (tests/integration/test_closed_loop.py: PLANNER_TIME_LIMIT_S)."""
    path.write_text(
        "nodes:\n"
        f"  sim: {{parameters: {{map_file: '{WORLD}'}}}}\n"
        "  planner: {parameters: {unknown_is_free: true, use_sim_time: true, time_limit_s: 30.0}}\n"
        "  stereo: {parameters: {use_sim_time: true}}\n"
        "  mapping: {parameters: {use_sim_time: true}}\n"
    )
    return path


def child_env(domain_id: int, log_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_LOG_DIR"] = str(log_dir)
    env.pop("NTUHR_MULTI_HOST", None)
    configure_environment(env)
    return env


class Lines:
    """A process's output lines, read in a thread, so the test can wait on one."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.lines)

    def wait(self, pattern: str, timeout_s: float) -> None:
        rx = re.compile(pattern)
        wait_for(lambda: any(rx.search(line) for line in list(self.lines)), timeout_s,
                 f"a line matching {pattern!r}; bringup said:\n{self.text()[-3000:]}")


def send_goal(env: dict[str, str], goal: tuple[float, float, float], nodes: tuple[str, ...],
              timeout_s: float = 30.0) -> None:
    """``ntuhr goal``, as a user sends it, waiting for *every* named node (the planner and the
    recorder) to subscribe ``/goal_pose`` first: discovery reports participants one at a time,
    so waiting for one of them alone can miss the other (no goal in the bag, or no plan)."""
    res = subprocess.run(NTUHR + ["goal", *map(str, goal), "--wait-for", *nodes, "--timeout", str(timeout_s)],
                         env=env, capture_output=True, text=True, timeout=timeout_s + 30)
    assert res.returncode == 0, res.stderr


class MapCounter:
    """Counts the /map messages that know a cell, in its own rclpy context on ``domain_id``."""

    def __init__(self, domain_id: int) -> None:
        import numpy as np
        import rclpy
        from nav_msgs.msg import OccupancyGrid
        from rclpy.executors import SingleThreadedExecutor

        from ntuhr_bringup.runtime import QOS_LATCHED

        self.count = 0
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx, domain_id=domain_id)
        self._node = rclpy.create_node("recording_map_counter", context=self._ctx)

        def on_map(msg) -> None:
            if (np.asarray(msg.data, dtype=np.int8) >= 0).any():
                self.count += 1

        self._node.create_subscription(OccupancyGrid, "/map", on_map, QOS_LATCHED)
        self._ex = SingleThreadedExecutor(context=self._ctx)
        self._ex.add_node(self._node)
        self._thread = threading.Thread(target=self._ex.spin, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._ex.shutdown(timeout_sec=5)
        self._thread.join(timeout=5)
        self._node.destroy_node()
        self._ctx.try_shutdown()


@dataclass(frozen=True)
class Recording:
    bag: Path
    config: Path  # the bringup config it was made with (the replayed nodes use its parameters)
    log: str


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Recording]:
    """The bag of one closed-loop run. ``NTUHR_REPLAY_BAG=<bag>`` reuses a recording made
    earlier by this fixture (with ``NTUHR_REPLAY_CONFIG=<its config>``) while developing."""
    tmp = tmp_path_factory.mktemp("sim_recording")
    if os.environ.get("NTUHR_REPLAY_BAG"):
        cfg = Path(os.environ.get("NTUHR_REPLAY_CONFIG") or closed_loop_config(tmp / "closed_loop.yaml"))
        yield Recording(bag=Path(os.environ["NTUHR_REPLAY_BAG"]), config=cfg, log="")
        return
    domain_id = acquire_domain_id()
    env = child_env(domain_id, tmp / "ros_log")
    cfg = closed_loop_config(tmp / "closed_loop.yaml")
    bag = tmp / "bag"
    group = ProcessGroup()
    try:
        # the mapper starts in a second bringup once the recorder records its inputs: a map
        # sums every frame since the mapper started, so the bag must hold all of them
        proc = group.start(NTUHR + ["bringup", "--config", str(cfg), "--only", *UPSTREAM, "--record", str(bag),
                                    "--duration", "150"], env)
        out = Lines(proc)
        out.wait(r"(\d+)/\1 nodes up", 90)
        for topic in MAPPING_INPUTS:  # in the bag already: the mapper must not see a frame the bag lacks
            out.wait(rf"\[recorder\].*first message on {topic}$", 30)
        mapping = group.start(NTUHR + ["bringup", "--config", str(cfg), "--only", "mapping", "--duration", "150"], env)
        out_mapping = Lines(mapping)
        out_mapping.wait(r"1/1 nodes up", 90)
        out.wait(r"\[planner\].*map \d+x\d+ at", 60)  # the planner has a map: the goal gets a plan
        send_goal(env, GOAL, ("ntuhr_planner", "ntuhr_bag_recorder"))
        maps = MapCounter(domain_id)
        try:
            out.wait(r"\[planner\].*plan \d+: \d+ footsteps", 60)  # plan 1, or a later one if a new map superseded it
            n0 = maps.count
            # the recording's length: the robot walks, the map grows (the bound only stops a hung sim)
            wait_for(lambda: maps.count >= n0 + WALK_MAPS, 240, f"{WALK_MAPS} more /map that know a cell")
        finally:
            maps.close()
        for p in (proc, mapping):
            os.killpg(p.pid, signal.SIGINT)  # as a user stops it: Ctrl-C
        proc.wait(timeout=40)
        mapping.wait(timeout=40)
        log = out.text() + "\n" + out_mapping.text()
        assert (bag / "metadata.yaml").is_file(), log[-3000:]
    finally:
        group.stop_all()
        release_domain_id(domain_id)
        from ntuhr_bringup.shm import clean_stale_shm

        clean_stale_shm()
    yield Recording(bag=bag, config=cfg, log=log)
