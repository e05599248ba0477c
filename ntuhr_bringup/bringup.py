"""The bringup supervisor: starts each configured node as its own process and keeps it up.

Each node runs as ``python -m <module> --ros-args --params-file <file>`` in its own session
(process group), with the loopback DDS defaults in its environment. The supervisor

* waits, with a bound, until each node appears on the ROS graph, then prints a status table;
* prefixes and forwards every line a node prints (``[planner] ...``);
* restarts a node that exits, with a doubling back-off, up to ``max_restarts``, and says so;
  a node that exits 2 (bad parameters: it would fail the same way again) is not restarted;
  a required node that cannot be kept up stops the bringup with exit code 1;
* before it restarts a node, kills what is left of the dead node's process group (a child
  the node started, such as the faces trainer);
* gives every child a parent-death signal (SIGTERM), so that a bringup killed with SIGKILL
  leaves no process behind;
* remembers the last goal (from ``/goal_pose``, and from the planner's latched
  ``/planner/status``, which names the goal the planner has: a goal sent before the
  supervisor's subscription matched is still known) until that status says it was reached; when
  a node of the goal's chain (one that subscribes ``/goal_pose`` or ``/footsteps``: the
  planner, the sim) is up again after a restart, it sends that goal again, so a planner that
  forgot it or a sim that starts the robot afresh still gets the robot there;
* on SIGINT/SIGTERM/SIGHUP, or when ``--duration`` ends, sends SIGINT to every process group,
  SIGKILLs what is left after the grace period, removes stale Fast DDS shared-memory files,
  and exits 0.

It watches the graph through a small rclpy node of its own; it never imports node modules.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ntuhr_bringup.config_schema import BringupConfig, NodeSpec, params_file_text
from ntuhr_bringup.env import LOOPBACK_PROFILE, LOOPBACK_UDP_PROFILE, child_environment
from ntuhr_bringup.lifetime import die_with_parent, kill_group
from ntuhr_bringup.shm import clean_stale_shm

Printer = Callable[[str], None]
#: a node's exit code for bad parameters (``ntuhr_bringup.runtime.run_node``): restarting cannot help
BAD_INPUT_EXIT = 2
#: the planner's latched status (std_msgs/String, JSON; ntuhr_planning.planner_node): its goal, and
#: the goal it reached last
PLANNER_STATUS_TOPIC = "/planner/status"
#: topics whose subscribers carry a goal out: a restarted one gets the pending goal again
#: (not /footsteps: a restarted simulation sends sim time back, and the planner replans on that
#: time jump by itself; a goal sent again on top made it replace that plan while the robot had
#: just started walking it, and the robot fell)
GOAL_CHAIN_TOPICS = ("/goal_pose",)


@dataclass(frozen=True)
class PlannerStatus:
    """What bringup reads from ``/planner/status``: the goal the planner plans for and the one it
    reached last ((x [m], y [m], yaw [rad]) in ``frame``, or None)."""

    goal: tuple[float, float, float] | None
    reached: tuple[float, float, float] | None
    frame: str


def parse_planner_status(text: str) -> PlannerStatus | None:
    """The status in ``text`` (the JSON of ``/planner/status``), or None when it is not one."""
    try:
        raw = json.loads(text)
    except ValueError:
        return None
    if not isinstance(raw, dict):
        return None

    def pose(value: object) -> tuple[float, float, float] | None:
        if (isinstance(value, list) and len(value) == 3
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
            return (float(value[0]), float(value[1]), float(value[2]))
        return None

    frame = raw.get("frame")
    return PlannerStatus(pose(raw.get("goal")), pose(raw.get("reached")), frame if isinstance(frame, str) else "map")


def _same_goal(pose: tuple[float, float, float], x: float, y: float, yaw: float) -> bool:
    return abs(pose[0] - x) < 0.006 and abs(pose[1] - y) < 0.006 and abs(pose[2] - yaw) < 0.006


def _default_print(line: str) -> None:
    print(line, flush=True)


@dataclass
class Child:
    spec: NodeSpec
    params_file: Path
    proc: subprocess.Popen | None = None
    state: str = "pending"  # pending, starting, up, restarting, failed, stopped
    restarts: int = 0
    started_at: float = 0.0
    next_start_at: float = 0.0
    last_exit: int | None = None
    up_since: float | None = None
    reader: threading.Thread | None = None
    extra_cmd: list[str] | None = None  # for non-node children (recorder, bridge)
    log_tail: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None


def _wait_group_gone(pgid: int, timeout_s: float) -> bool:
    """Wait until no process of group ``pgid`` is left (a node's own children included)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        time.sleep(0.02)
    return False


class Supervisor:
    def __init__(
        self,
        config: BringupConfig,
        nodes: list[NodeSpec],
        *,
        extra_processes: dict[str, list[str]] | None = None,
        printer: Printer = _default_print,
        env: dict[str, str] | None = None,
    ) -> None:
        self.config = config
        self.print = printer
        self._env = child_environment(env)
        self._tmp = tempfile.TemporaryDirectory(prefix="ntuhr-bringup-")
        # the run's state directory: what a node keeps across its own restarts (the state
        # node's checkpoint), removed with the run
        self._env["NTUHR_STATE_DIR"] = self._tmp.name
        self.children: dict[str, Child] = {}
        for spec in nodes:
            pfile = Path(self._tmp.name) / f"{spec.name}.yaml"
            pfile.write_text(params_file_text(spec))
            self.children[spec.name] = Child(spec, pfile)
        for name, cmd in (extra_processes or {}).items():
            spec = NodeSpec(name=name, module="", node_name="", required=False, max_restarts=0)
            self.children[name] = Child(spec, Path(os.devnull), extra_cmd=cmd)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._monitor = None
        self._diag_by_pid: dict[int, tuple[int, str]] = {}
        self._pending_goal = None  # the last /goal_pose not reported reached
        self._goal_pub = None
        self.failed_required: str | None = None

    # ------------------------------------------------------------------ processes
    def _command(self, child: Child) -> list[str]:
        if child.extra_cmd is not None:
            return child.extra_cmd
        return [
            sys.executable,
            "-m",
            child.spec.module,
            "--ros-args",
            "--params-file",
            str(child.params_file),
        ]

    def _start(self, child: Child) -> None:
        cmd = self._command(child)
        child.proc = subprocess.Popen(
            cmd,
            env=self._env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            text=True,
            bufsize=1,
            # children are started from the supervisor's main thread, which lives as long as it
            preexec_fn=die_with_parent(signal.SIGTERM),
        )
        child.state = "starting"
        child.started_at = time.monotonic()
        child.up_since = None
        child.reader = threading.Thread(target=self._forward, args=(child, child.proc), daemon=True)
        child.reader.start()

    def _forward(self, child: Child, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            line = line.rstrip("\n")
            child.log_tail = (child.log_tail + [line])[-20:]
            self.print(f"[{child.spec.name}] {line}")

    def _on_planner_status(self, msg) -> None:
        """The planner's status: the goal it reached is no longer pending; the goal it plans for
        is kept unless the /goal_pose copy is that goal. A status without a goal (a planner
        just restarted) changes nothing: that planner is sent the pending goal again."""
        status = parse_planner_status(msg.data)
        if status is None or self._monitor is None:
            return
        from ntuhr_bringup.conversions import pose2d_to_pose_stamped, pose_to_pose2d
        from ntuhr_common.types import Pose2D

        with self._lock:
            have = self._pending_goal
            p = pose_to_pose2d(have.pose) if have is not None else None
            if status.goal is None:
                if status.reached is not None and p is not None and _same_goal(status.reached, p.x, p.y, p.yaw):
                    self._pending_goal = None
                return
            if p is not None and _same_goal(status.goal, p.x, p.y, p.yaw):
                return
            self._pending_goal = pose2d_to_pose_stamped(Pose2D(*status.goal), status.frame,
                                                        self._monitor.get_clock().now().to_msg())

    def _signal_group(self, child: Child, sig: int) -> None:
        if child.proc is None or child.proc.poll() is not None:
            return
        try:
            os.killpg(child.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    # ------------------------------------------------------------------ graph
    def _start_monitor(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from ntuhr_bringup.env import configure_environment

        configure_environment()
        # The monitor only watches the graph: without shared memory it maps no node's
        # segments, so the clean-up at exit can remove what a crashed node left.
        saved = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
        if saved == str(LOOPBACK_PROFILE):
            os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LOOPBACK_UDP_PROFILE)
        try:
            self._ctx = rclpy.Context()
            rclpy.init(context=self._ctx, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
            self._monitor = rclpy.create_node("ntuhr_bringup", context=self._ctx)
        finally:
            if saved is not None:
                os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = saved
        from diagnostic_msgs.msg import DiagnosticArray

        self._monitor.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String

        from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED

        self._monitor.create_subscription(PoseStamped, "/goal_pose", self._on_goal, QOS_DEFAULT)
        self._monitor.create_subscription(String, PLANNER_STATUS_TOPIC, self._on_planner_status, QOS_LATCHED)
        self._goal_pub = self._monitor.create_publisher(PoseStamped, "/goal_pose", QOS_DEFAULT)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._monitor)
        self._spin_thread = threading.Thread(target=self._spin, daemon=True)
        self._spin_thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.1)
            except Exception:
                return

    def _stop_monitor(self) -> None:
        import rclpy

        if self._monitor is None:
            return
        self._stop.set()
        self._spin_thread.join(timeout=2)
        self._executor.shutdown(timeout_sec=1)
        self._monitor.destroy_node()
        rclpy.try_shutdown(context=self._ctx)
        self._monitor = None
        # Fast DDS releases the participant's shared memory shortly after shutdown; the
        # clean-up that follows must not see this process's own mappings as "in use".
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            with open(f"/proc/{os.getpid()}/maps") as fh:
                if "/dev/shm/fastrtps" not in fh.read():
                    break
            time.sleep(0.02)

    def _on_goal(self, msg) -> None:
        with self._lock:
            self._pending_goal = msg

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            pid = next((kv.value for kv in status.values if kv.key == "pid"), None)
            if pid is not None and pid.isdigit():
                level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                with self._lock:
                    self._diag_by_pid[int(pid)] = (level, status.message)

    def _diagnosed(self, pid: int | None) -> tuple[int, str] | None:
        with self._lock:
            return self._diag_by_pid.get(pid) if pid is not None else None

    def _graph_names(self) -> set[str]:
        if self._monitor is None:
            return set()
        try:
            return {n for n, _ns in self._monitor.get_node_names_and_namespaces()}
        except Exception:
            return set()

    # ------------------------------------------------------------------ loop
    def request_stop(self, *_: object) -> None:
        self._stop.set()

    def _tick(self) -> None:
        now = time.monotonic()
        names = self._graph_names()
        for child in self.children.values():
            if child.state in ("failed", "stopped"):
                continue
            if child.state in ("pending", "restarting"):
                if now >= child.next_start_at:
                    self._start(child)
                continue
            code = child.proc.poll() if child.proc else None
            if code is None and child.state == "starting":
                # up = on the graph *and* its own /diagnostics arrived: after a crash the dead
                # instance's name lingers on the graph until its lease runs out
                if child.extra_cmd is not None or (
                    child.spec.node_name in names and self._diagnosed(child.pid) is not None
                ):
                    child.state = "up"
                    child.up_since = now
                    if child.restarts:
                        self.print(f"[bringup] {child.spec.name} is up again (pid {child.pid})")
                        self._resend_goal_to(child)
                elif now - child.started_at > self.config.startup_timeout_s:
                    self.print(
                        f"[bringup] {child.spec.name} did not appear on the graph within "
                        f"{self.config.startup_timeout_s:.0f} s: stopping it"
                    )
                    self._signal_group(child, signal.SIGKILL)
                    child.proc.wait()
                    code = -9
            if code is not None:
                self._on_exit(child, code)

    def _on_exit(self, child: Child, code: int) -> None:
        child.last_exit = code
        if child.proc is not None:
            # what the dead node started (the faces trainer) must not outlive it, nor run
            # beside its restarted copy
            kill_group(child.proc.pid, signal.SIGKILL)
            _wait_group_gone(child.proc.pid, timeout_s=2.0)
        if child.reader is not None:
            child.reader.join(timeout=1)
        if child.up_since is not None and time.monotonic() - child.up_since > self.config.restart_budget_reset_s:
            child.restarts = 0  # it ran well: this exit is not part of a crash loop
        if code == BAD_INPUT_EXIT:
            child.state = "failed"
            reason = next((ln for ln in reversed(child.log_tail) if ln.startswith("error:")), "")
            what = "bad parameters" if child.extra_cmd is None else "bad arguments"
            self.print(f"[bringup] {child.spec.name} exited with code 2 ({what}"
                       f"{': ' + reason.removeprefix('error: ') if reason else ''}): not restarting it")
            if child.spec.required:
                self.failed_required = child.spec.name
                self._stop.set()
            return
        if child.restarts >= child.spec.max_restarts:
            child.state = "failed"
            what = "required" if child.spec.required else "optional"
            self.print(
                f"[bringup] {child.spec.name} exited with code {code} and was restarted "
                f"{child.restarts} times: giving up on this {what} node"
            )
            if child.spec.required:
                self.failed_required = child.spec.name
                self._stop.set()
            return
        backoff = child.spec.restart_backoff_s * (2**child.restarts)
        child.restarts += 1
        child.state = "restarting"
        child.next_start_at = time.monotonic() + backoff
        self.print(
            f"[bringup] {child.spec.name} exited with code {code}: restarting in {backoff:.1f} s "
            f"(restart {child.restarts}/{child.spec.max_restarts})"
        )

    def _resend_goal_to(self, child: Child) -> None:
        """Send the pending goal again if ``child`` carries goals out (in a thread: it waits,
        with a bound, until the child's subscription shows and every /goal_pose subscriber
        has matched the supervisor's publisher)."""
        with self._lock:
            goal = self._pending_goal
        if goal is None or self._monitor is None or not child.spec.node_name:
            return
        threading.Thread(target=self._resend_goal, args=(child.spec, goal), daemon=True).start()

    def _resend_goal(self, spec: NodeSpec, goal) -> None:
        def chain_nodes() -> set[str]:
            return {i.node_name for t in GOAL_CHAIN_TOPICS for i in self._monitor.get_subscriptions_info_by_topic(t)}

        deadline = time.monotonic() + 10.0
        try:
            while spec.node_name not in chain_nodes():
                if time.monotonic() > deadline or self._stop.is_set():
                    return  # not a node of the goal's chain
                time.sleep(0.1)
            while not self._stop.is_set() and time.monotonic() < deadline:
                subs = len(self._monitor.get_subscriptions_info_by_topic("/goal_pose"))
                if subs and self._goal_pub.get_subscription_count() >= subs:
                    break
                time.sleep(0.1)
            with self._lock:
                if self._pending_goal is not goal:  # reached, or replaced by a newer goal meanwhile
                    return
            goal.header.stamp = self._monitor.get_clock().now().to_msg()
            self._goal_pub.publish(goal)
        except Exception:  # the monitor shut down meanwhile
            return
        p = goal.pose.position
        self.print(f"[bringup] {spec.name} restarted with a goal pending: sent goal ({p.x:.2f}, {p.y:.2f}) again")

    def status_table(self) -> str:
        rows = [("node", "module", "pid", "state", "restarts", "status")]
        levels = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
        for c in self.children.values():
            module = c.spec.module or " ".join(c.extra_cmd or [])[:40]
            diag = self._diagnosed(c.pid)
            status = f"{levels.get(diag[0], diag[0])}: {diag[1]}"[:60] if diag else "-"
            rows.append((c.spec.name, module, str(c.pid or "-"), c.state, str(c.restarts), status))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)

    def run(self, duration_s: float | None = None) -> int:
        """Run until stopped; return the exit code (0 clean stop, 1 a required node failed)."""
        stops = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # SIGHUP: the terminal closed
        old = {s: signal.signal(s, self.request_stop) for s in stops}
        t_end = time.monotonic() + duration_s if duration_s else None
        reported = False
        try:
            self._start_monitor()
            for child in self.children.values():
                self._start(child)
            while not self._stop.is_set():
                self._tick()
                if not reported:
                    states = {c.state for c in self.children.values()}
                    waited = max((time.monotonic() - c.started_at for c in self.children.values()), default=0)
                    if states <= {"up", "failed", "stopped"} or waited > self.config.startup_timeout_s:
                        up = sum(c.state == "up" for c in self.children.values())
                        self.print(f"[bringup] {up}/{len(self.children)} nodes up\n{self.status_table()}")
                        reported = True
                if t_end is not None and time.monotonic() >= t_end:
                    self.print(f"[bringup] --duration {duration_s:g} s reached: stopping")
                    break
                time.sleep(0.1)
        finally:
            self.shutdown()
            for s, h in old.items():
                signal.signal(s, h)
        if self.failed_required:
            self.print(f"[bringup] required node {self.failed_required} could not be kept up")
            return 1
        return 0

    def shutdown(self) -> None:
        """SIGINT every child group, SIGKILL after the grace period, clean shared memory."""
        self._stop.set()
        children = [c for c in self.children.values() if c.proc is not None]
        for c in children:
            self._signal_group(c, signal.SIGINT)
        deadline = time.monotonic() + self.config.stop_timeout_s
        for c in children:
            try:
                c.proc.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.print(f"[bringup] {c.spec.name} did not stop on SIGINT: killing it")
            # the whole group: a node's own children must not outlive it
            try:
                os.killpg(c.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                c.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                pass
            if c.state != "failed":
                c.state = "stopped"
        for c in children:
            _wait_group_gone(c.proc.pid, timeout_s=3.0)
            if c.reader is not None:
                c.reader.join(timeout=1)
        self._stop_monitor()
        removed = clean_stale_shm()
        if removed:
            self.print(f"[bringup] removed {removed} stale shared-memory files")
        self._tmp.cleanup()
