"""Shared fixtures: isolated ROS domains, in-process contexts, process-level teardown.

Every test session picks a base ``ROS_DOMAIN_ID`` from its pid (offset per xdist worker)
and every test that needs ROS gets its own domain id from that base, so parallel tests and
parallel runs never hear each other. Discovery stays on loopback (``ntuhr_bringup.env``).
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from ntuhr_bringup.datapath import data_dir
from ntuhr_bringup.env import configure_environment

configure_environment()

# One BLAS/OpenMP thread per test process (unless the caller chose otherwise): two xdist
# workers already fill the two cores, and a second thread per worker only contends: OpenBLAS
# threads spin while they wait for each other (docs/testing.md, benchmarks/suite_threads.py:
# the faces tests took 4.5x the CPU with a thread per core). The variables reach every
# process a test starts; the pools of libraries this process loaded already are limited at
# once. One thread also fixes the order of BLAS sums, whatever the machine's core count.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
if "numpy" in sys.modules:
    from threadpoolctl import threadpool_limits

    threadpool_limits(int(os.environ["OPENBLAS_NUM_THREADS"]))

# Hypothesis: in CI (CI set, as .ci/run does) every property test draws the same examples on
# every run (derandomize) and no example fails for having taken long on a loaded machine
# (deadline, too_slow); a failure prints the blob that reproduces it. HYPOTHESIS_PROFILE=ci
# gives the same locally, HYPOTHESIS_PROFILE=dev the randomised search.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))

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


def _lock_owner(lock: Path) -> int | None:
    """The pid in a lock file; None when it names none (yet): an old-style claim between its
    O_CREAT|O_EXCL and its write, which is held, not stale."""
    try:
        text = lock.read_text().strip()
    except FileNotFoundError:
        return 0  # released meanwhile: free
    try:
        return int(text) if text else None
    except ValueError:
        return None


def _claim(lock: Path) -> bool:
    """Create ``lock`` holding this process's pid, atomically: the pid is written to a file of
    our own, which is then hard-linked to the lock's name (``link`` fails if the name exists),
    so a lock file is never seen without its owner in it."""
    tmp = lock.with_name(f".{lock.name}.{os.getpid()}.{threading.get_ident()}")
    tmp.write_text(str(os.getpid()))
    try:
        os.link(tmp, lock)
        return True
    except FileExistsError:
        return False
    finally:
        tmp.unlink(missing_ok=True)


def _take_over_if_stale(lock: Path) -> bool:
    """Replace ``lock`` with our claim if its owner is dead; one process at a time decides (a
    flock on the lock folder), so two processes that both saw it stale cannot both take it."""
    with open(LOCK_DIR / ".takeover", "a") as mutex:
        fcntl.flock(mutex, fcntl.LOCK_EX)
        try:
            owner = _lock_owner(lock)
            if owner is None:
                try:  # nameless for a minute: its writer died between create and write
                    if time.time() - lock.stat().st_mtime < 60:
                        return False
                except FileNotFoundError:
                    pass
            elif owner and _pid_alive(owner):
                return False
            lock.unlink(missing_ok=True)  # stale: its test process died
            return _claim(lock)
        finally:
            fcntl.flock(mutex, fcntl.LOCK_UN)


def acquire_domain_id() -> int:
    """A domain id no other test on this machine holds (any run, any xdist worker).

    Each id is claimed with a lock file that appears atomically with its owner's pid in it
    (:func:`_claim`); a lock whose process is gone is taken over. Released by
    :func:`release_domain_id`.
    """
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = len(DOMAIN_IDS)
    for k in range(n):
        did = DOMAIN_IDS[(_start[0] + k) % n]
        lock = LOCK_DIR / f"{did}.lock"
        if _claim(lock) or _take_over_if_stale(lock):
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
    """Children started in their own session; stopped SIGINT -> wait -> SIGKILL on teardown,
    with every process they started (a bringup's nodes run in sessions of their own)."""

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

    def _descendants(self) -> list:
        import psutil

        found = []
        for p in self.procs:
            try:
                found.extend(psutil.Process(p.pid).children(recursive=True))
            except psutil.Error:  # gone (or a zombie) already
                pass
        return found

    def stop_all(self, timeout_s: float = 10.0) -> None:
        """Stop the children and wait until they and their descendants are gone: a node still
        publishing after its test ended would be heard by the next test given this domain id."""
        import psutil

        descendants = self._descendants()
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
        descendants += self._descendants()  # any started after the first look
        _, alive = psutil.wait_procs(descendants, timeout=max(0.1, deadline - time.monotonic()))
        for d in alive:
            try:
                d.kill()
            except psutil.Error:
                pass
        psutil.wait_procs(alive, timeout=5)


@pytest.fixture
def processes(domain_id: int) -> Iterator[ProcessGroup]:
    """Child processes of a test, stopped before its domain id is released (the fixture
    depends on ``domain_id`` for that order: otherwise a test's dying bringup can be heard by
    the next test that takes the id, the likely cause of a foreign /odom in one CI run)."""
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


# --- Scheduling (``--dist loadgroup --no-loadscope-reorder`` in pyproject's addopts) ---------
# Two xdist workers share two cores, so the suite's wall time is bounded by its total and by
# its longest tests: a 70 s test that starts last leaves the other worker idle for 70 s. Each
# worker therefore orders the collection costliest first, from the CPU seconds a full run
# recorded (``--record-cost tests/cost.json``: the test's process and the processes it
# started, setup to teardown; unlike wall time, the same on a loaded machine as on a quiet
# one), and xdist hands the tests out one at a time in that order. Tests the file does not
# know come first, in file order (a new test may be long). A module whose tests share a
# module-, class- or package-scoped fixture (a recording, a trained model, a walked robot) is
# one unit: all its tests go to one worker, in file order, and the fixture is built once, not
# once per worker. The order decides nothing else: each test sets up what it needs. Without
# xdist (``-n 0``) the file order is kept.
COST_FILE = Path(__file__).with_name("cost.json")
SHARED_SCOPES = ("module", "class", "package")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--record-cost", metavar="PATH", default=None,
                     help="write each test's CPU seconds (its process and the processes it started, "
                          "setup to teardown) as JSON to PATH (tests/cost.json orders later runs)")


def load_cost(path: Path = COST_FILE) -> dict[str, float]:
    """{test node id: CPU seconds} from a ``--record-cost`` file; empty if there is none."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    return {str(k): float(v) for k, v in data.items()}


def _shares_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs and defs[-1].scope in SHARED_SCOPES for defs in info.name2fixturedefs.values())


def schedule_units(items: list[pytest.Item], cost: dict[str, float]) -> list[list[pytest.Item]]:
    """The items cut into units of work: one unit per module whose tests share a fixture wider
    than a function, one per test otherwise. Units ``cost`` does not know come first, in file
    order (a new test may be long: started early, it cannot make the run's tail), then the
    known ones costliest first."""
    units: dict[str, list[pytest.Item]] = {}
    shared_modules = {item.nodeid.split("::")[0] for item in items if _shares_fixture(item)}
    for item in items:
        module = item.nodeid.split("::")[0]
        units.setdefault(module if module in shared_modules else item.nodeid, []).append(item)
    known = {key: any(it.nodeid in cost for it in unit) for key, unit in units.items()}
    total = {key: sum(cost.get(it.nodeid, 0.0) for it in unit) for key, unit in units.items()}
    return [units[key] for key in sorted(units, key=lambda k: (known[k], -total[k]))]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    units = schedule_units(items, load_cost())
    for unit in units:
        if len(unit) > 1:
            group = unit[0].nodeid.split("::")[0]
            for item in unit:
                item.add_marker(pytest.mark.xdist_group(group))
    items[:] = [item for unit in units for item in unit]


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have been waited for."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


_CPU_AT_START = pytest.StashKey[float]()


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_setup(item: pytest.Item):
    if item.config.getoption("--record-cost"):
        item.stash[_CPU_AT_START] = _cpu_s()
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    if call.when == "teardown" and _CPU_AT_START in item.stash:
        outcome.get_result().user_properties.append(("cpu_s", _cpu_s() - item.stash[_CPU_AT_START]))


class _CostRecorder:
    """Keeps the CPU seconds each test's teardown report carries; a test that failed (a
    timeout cuts it short) is left out: unknown, it is started early next time."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.cost: dict[str, float] = {}
        self.failed: set[str] = set()

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if report.failed:
            self.failed.add(report.nodeid)
        for key, value in report.user_properties:
            if key == "cpu_s":
                self.cost[report.nodeid] = float(value)

    def pytest_sessionfinish(self) -> None:
        kept = {k: round(v, 2) for k, v in sorted(self.cost.items()) if k not in self.failed}
        self.path.write_text(json.dumps(kept, indent=0) + "\n")


def pytest_configure(config: pytest.Config) -> None:
    path = config.getoption("--record-cost")
    if path and not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller sees every report
        config.pluginmanager.register(_CostRecorder(Path(path)), "ntuhr-cost")
