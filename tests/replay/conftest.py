"""One recording of the simulated closed loop per test module, made as a user makes one.

``sim_recording`` runs ``ntuhr bringup --only sim stereo mapping planner --record BAG`` in
the obstacle world (its own ROS domain, loopback), sends ``ntuhr goal 1.7 0 0`` once the
planner has a map, lets the robot walk and the map grow for a while, and stops the bringup
with SIGINT, the way a user ends a recording. The bag lives in pytest's tmp folder; nothing
is committed. Replay tests (and ``ntuhr plot``) read it; nothing writes to it.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from ntuhr_bringup.env import configure_environment
from tests.conftest import REPO, ProcessGroup, next_domain_id
from tests.helpers import wait_for

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
NODES = ("sim", "stereo", "mapping", "planner")
WORLD = REPO / "ntuhr_description" / "worlds" / "obstacle.yaml"
GOAL = (1.7, 0.0, 0.0)  # behind the box of the obstacle world [m, m, rad]
WALK_S = 10.0  # recording length after the first plan [s of wall time]: the robot walks, the map grows


def closed_loop_config(path: Path) -> Path:
    """The user config of the closed loop in the obstacle world (sim time everywhere)."""
    path.write_text(
        "nodes:\n"
        f"  sim: {{parameters: {{map_file: '{WORLD}'}}}}\n"
        "  planner: {parameters: {unknown_is_free: true, use_sim_time: true}}\n"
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
    env = child_env(next_domain_id(), tmp / "ros_log")
    cfg = closed_loop_config(tmp / "closed_loop.yaml")
    bag = tmp / "bag"
    group = ProcessGroup()
    try:
        proc = group.start(
            NTUHR + ["bringup", "--config", str(cfg), "--only", *NODES, "--record", str(bag), "--duration", "150"],
            env,
        )
        out = Lines(proc)
        out.wait(r"(\d+)/\1 nodes up", 90)
        out.wait(r"\[planner\].*map \d+x\d+ at", 60)  # the planner has a map: the goal gets a plan
        # the recorder subscribes /goal_pose only once a publisher exists: wait for it too,
        # or a one-shot goal reaches the planner but not the bag
        goal = subprocess.run(NTUHR + ["goal", *map(str, GOAL), "--timeout", "30", "--wait-for", "ntuhr_bag_recorder"], env=env,
                              capture_output=True, text=True, timeout=60)
        assert goal.returncode == 0, goal.stderr
        out.wait(r"\[planner\].*plan 1: \d+ footsteps", 60)
        # the recording's length, not a wait for something: the robot walks, the map grows
        time.sleep(WALK_S)
        os.killpg(proc.pid, signal.SIGINT)  # as a user stops it: Ctrl-C
        proc.wait(timeout=40)
        log = out.text()
        assert (bag / "metadata.yaml").is_file(), log[-3000:]
    finally:
        group.stop_all()
        from ntuhr_bringup.shm import clean_stale_shm

        clean_stale_shm()
    yield Recording(bag=bag, config=cfg, log=log)
