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
LOCK_DIR = Path(os.environ.get("NTUHR_TEST_LOCKS", "/tmp/ntuhr-test-domains"))
# Domain ids 0..101 and 215..232 work with Fast DDS's default ports; tests use 1..100.
DOMAIN_IDS = range(1, 101)
_start = [os.getpid() % len(DOMAIN_IDS)]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def acquire_domain_id() -> int:
    """A domain id no other test on this machine holds (any run, any xdist worker).

    Each id is claimed with a lock file created exclusively; a lock whose process is gone is
    taken over. Released by :func:`release_domain_id`.
    """
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = len(DOMAIN_IDS)
    for k in range(n):
        did = DOMAIN_IDS[(_start[0] + k) % n]
        lock = LOCK_DIR / f"{did}.lock"
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                owner = int(lock.read_text() or "0")
            except (OSError, ValueError):
                continue
            if owner and _pid_alive(owner):
                continue
            lock.unlink(missing_ok=True)  # stale: its test process died
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                continue
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        _start[0] = (_start[0] + k + 1) % n  # the next test starts after this id
        return did
    raise RuntimeError(f"all ROS domain ids {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} are in use by tests")


def release_domain_id(did: int) -> None:
    (LOCK_DIR / f"{did}.lock").unlink(missing_ok=True)


@pytest.fixture
def domain_id() -> Iterator[int]:
    did = acquire_domain_id()
    try:
        yield did
    finally:
        release_domain_id(did)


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
