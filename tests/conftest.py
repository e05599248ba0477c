"""Shared fixtures: isolated ROS domains, in-process contexts, process-level teardown.

Every test session picks a base ``ROS_DOMAIN_ID`` from its pid (offset per xdist worker)
and every test that needs ROS gets its own domain id from that base, so parallel tests and
parallel runs never hear each other. Discovery stays on loopback (``ntuhr_bringup.env``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from ntuhr_bringup.datapath import data_dir
from ntuhr_bringup.env import configure_environment

configure_environment()

REPO = Path(__file__).resolve().parent.parent
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
_WORKER_INDEX = int(_WORKER[2:]) if _WORKER.startswith("gw") and _WORKER[2:].isdigit() else 0
# Domain ids 0..101 and 215..232 are usable by Fast DDS with default ports; keep to 1..100.
_BASE = 1 + (os.getppid() * 7 + _WORKER_INDEX * 23) % 50
_counter = [0]


def next_domain_id() -> int:
    """A domain id not used by another test of this run (cycles through 1..100)."""
    _counter[0] += 1
    return 1 + (_BASE + _WORKER_INDEX * 25 + _counter[0]) % 100


@pytest.fixture
def domain_id() -> int:
    return next_domain_id()


@pytest.fixture
def ros_context(domain_id: int) -> Iterator[object]:
    """A fresh ``rclpy.Context`` initialised on its own domain id; shut down afterwards."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def process_env(domain_id: int, tmp_path: Path) -> dict[str, str]:
    """Environment for child processes of a process-level test: own domain, loopback."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    env.pop("NTUHR_MULTI_HOST", None)
    configure_environment(env)
    return env


class ProcessGroup:
    """Children started in their own session; stopped SIGINT -> wait -> SIGKILL on teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, cmd: list[str], env: dict[str, str], **kw) -> subprocess.Popen:
        proc = subprocess.Popen(
            cmd,
            env=env,
            start_new_session=True,
            stdout=kw.pop("stdout", subprocess.PIPE),
            stderr=kw.pop("stderr", subprocess.STDOUT),
            text=True,
            **kw,
        )
        self.procs.append(proc)
        return proc

    def stop_all(self, timeout_s: float = 10.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass


@pytest.fixture
def processes() -> Iterator[ProcessGroup]:
    group = ProcessGroup()
    try:
        yield group
    finally:
        group.stop_all()
        from ntuhr_bringup.shm import clean_stale_shm

        clean_stale_shm()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    root = data_dir()
    if not root.is_dir():
        pytest.skip(f"shared data not found at {root} (set NTUHR_DATA)")
    return root


@pytest.fixture
def python() -> str:
    return sys.executable
