"""Every node SIGKILLed in turn under one running bringup with a goal sent: each is restarted
(its process group gone first), the bringup keeps running, and the goal is still reached: the
restarted planner (which forgot it) and the restarted sim (which starts the robot afresh) are
sent the pending goal again by bringup. The state estimator is killed while the robot stands
at the goal: restarted, it continues from its checkpoint (the same /odom, not the start pose),
and a second goal is reached on it."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading

import psutil
import pytest

from tests.helpers import spin_until, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(400)]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
NODES = {"sim": "ntuhr_description.sim_node", "state": "ntuhr_description.state_node", "stereo": "ntuhr_vision.stereo_node",
         "mapping": "ntuhr_vision.mapping_node", "planner": "ntuhr_planning.planner_node"}
GOAL = (1.0, 0.0)  # far enough that the robot is still walking when the last node is killed
GOAL2 = (1.3, 0.0)  # walked on the restarted estimator's /odom (the box of the default world begins at x 1.8)


def _node_pid(bringup: int, module: str) -> int:
    for p in psutil.Process(bringup).children():
        try:
            cmd = p.cmdline()
        except psutil.NoSuchProcess:
            continue
        if module in cmd and p.status() != psutil.STATUS_ZOMBIE:
            return p.pid
    raise AssertionError(f"no running {module} under the bringup")


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def test_each_node_killed_in_turn_is_restarted_and_the_goal_is_reached(processes, process_env, tmp_path, ros_context):
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from visualization_msgs.msg import MarkerArray

    from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED

    cfg = tmp_path / "fast.yaml"
    cfg.write_text("nodes: {" + ", ".join(f"{n}: {{restart_backoff_s: 0.2}}" for n in NODES) + "}\n")
    proc = processes.start(NTUHR + ["bringup", "--only", *NODES, "--config", str(cfg), "--duration", "350"], process_env)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(ln.rstrip()) for ln in proc.stdout], daemon=True).start()

    def seen(pattern: str) -> int:
        return sum(1 for ln in list(lines) if re.search(pattern, ln))

    def tail() -> str:
        return "\n".join(lines[-60:])

    wait_for(lambda: seen(r"5/5 nodes up") or proc.poll() is not None, 150, "the bringup to come up")
    assert proc.poll() is None and seen(r"5/5 nodes up"), tail()

    import rclpy

    node = rclpy.create_node("kill_watcher", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    odom: list[tuple[float, float, float]] = []
    steps = [0]
    node.create_subscription(Odometry, "/odom", lambda m: odom.append(
        (m.pose.pose.position.x, m.pose.pose.position.y, 2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w))),
        QOS_DEFAULT)
    node.create_subscription(MarkerArray, "/footsteps",
                             lambda m: steps.__setitem__(0, steps[0] + any(k.action == 0 for k in m.markers)), QOS_LATCHED)

    def kill(name: str) -> None:
        pid = _node_pid(proc.pid, NODES[name])
        before = seen(rf"\[bringup\] {name} is up again")
        os.kill(pid, signal.SIGKILL)
        spin_until(ex, lambda: seen(rf"\[bringup\] {name} is up again") > before or proc.poll() is not None,
                   90, f"{name} to be restarted")
        assert proc.poll() is None, f"the bringup stopped after {name} was killed:\n{tail()}"
        assert _group_gone(pid), f"{name}'s process group outlived it"
        assert seen(rf"{name} exited with code -9: restarting"), tail()

    try:
        spin_until(ex, lambda: len(odom) > 0, 60, "/odom")
        res = subprocess.run(NTUHR + ["goal", str(GOAL[0]), str(GOAL[1]), "--timeout", "30"], env=process_env,
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        spin_until(ex, lambda: steps[0] >= 1, 90, "footsteps for the goal")
        # while the robot walks its footsteps (the estimator is killed once it stands, below)
        for name in ("sim", "stereo", "mapping", "planner"):
            # a goal already reached is not pending: there is nothing to send again (a fast machine)
            reached = seen(rf"goal \({GOAL[0]:.2f}, {GOAL[1]:.2f}\) reached")
            kill(name)
            # the planner forgets its goal when it dies; after the sim's restart the planner replans
            # by itself on the time jump, and bringup sends nothing
            if name == "planner" and not reached:
                try:
                    wait_for(lambda n=name: seen(rf"\[bringup\] {n} restarted with a goal pending: sent goal "
                                                 rf"\({GOAL[0]:.2f}, {GOAL[1]:.2f}\) again"), 30,
                             f"the goal sent again to the restarted {name}")
                except AssertionError as exc:
                    raise AssertionError(f"{exc}\n{tail()}") from None
        try:
            spin_until(ex, lambda: bool(odom) and math.hypot(odom[-1][0] - GOAL[0], odom[-1][1] - GOAL[1]) < 0.15,
                       150, f"the robot at {GOAL}")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; last odom {odom[-1:]}\n{tail()}") from None
        assert proc.poll() is None

        # the estimator, while the robot stands: its restart continues from the checkpoint, so
        # /odom is where it was (a restart from the start pose would put it 1 m back)
        def standing() -> bool:
            last = odom[-50:]  # 1 s of /odom at 50 Hz
            return (len(last) == 50 and seen(rf"goal \({GOAL[0]:.2f}, {GOAL[1]:.2f}\) reached") > 0
                    and max(math.hypot(p[0] - last[-1][0], p[1] - last[-1][1]) for p in last) < 2e-4)

        spin_until(ex, standing, 60, "the robot standing at the goal")
        before = odom[-1]
        kill("state")
        n = len(odom)
        spin_until(ex, lambda: len(odom) > n + 10, 60, "/odom of the restarted estimator")
        after = odom[-1]
        assert seen(r"estimate continued from the checkpoint"), tail()
        assert math.hypot(after[0] - before[0], after[1] - before[1]) < 2e-3, (before, after)
        assert abs(after[2] - before[2]) < math.radians(0.2), (before, after)
        res = subprocess.run(NTUHR + ["goal", str(GOAL2[0]), str(GOAL2[1]), "--timeout", "30"], env=process_env,
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        try:
            spin_until(ex, lambda: math.hypot(odom[-1][0] - GOAL2[0], odom[-1][1] - GOAL2[1]) < 0.15,
                       120, f"the robot at {GOAL2} on the restarted estimator")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; last odom {odom[-1:]}\n{tail()}") from None
        assert proc.poll() is None
    finally:
        ex.shutdown()
        node.destroy_node()
