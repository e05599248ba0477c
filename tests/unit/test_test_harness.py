"""The test harness itself (tests/conftest.py): ROS domain id locks, the hypothesis profile and the
scheduling of tests onto xdist workers."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tests.conftest as harness

pytestmark = pytest.mark.unit


@pytest.fixture
def locks(tmp_path, monkeypatch):
    """The lock functions on a private lock folder with ids 1..3."""
    monkeypatch.setattr(harness, "LOCK_DIR", tmp_path / "locks")
    monkeypatch.setattr(harness, "DOMAIN_IDS", range(1, 4))
    monkeypatch.setattr(harness, "_start", [0])
    (tmp_path / "locks").mkdir()
    return tmp_path / "locks"


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_lock_appears_with_its_owner_in_it(locks):
    did = harness.acquire_domain_id()
    assert (locks / f"{did}.lock").read_text() == str(os.getpid())
    assert sorted(p.name for p in locks.iterdir() if not p.name.startswith(".takeover")) == [f"{did}.lock"]
    harness.release_domain_id(did)
    assert not (locks / f"{did}.lock").exists()


def test_an_empty_lock_is_held_not_stale(locks):
    """A process between O_CREAT|O_EXCL and its write (the old protocol) holds its id."""
    (locks / "1.lock").write_text("")
    assert harness.acquire_domain_id() == 2
    assert (locks / "1.lock").read_text() == ""


def test_a_live_owner_keeps_its_id_and_a_dead_one_loses_it(locks):
    (locks / "1.lock").write_text(str(os.getppid()))  # alive: the process that started pytest
    (locks / "2.lock").write_text(str(_dead_pid()))
    assert harness.acquire_domain_id() == 2
    assert (locks / "2.lock").read_text() == str(os.getpid())
    assert harness.acquire_domain_id() == 3
    with pytest.raises(RuntimeError, match="all ROS domain ids 1..3 are in use"):
        harness.acquire_domain_id()


def test_a_tests_processes_are_stopped_before_its_domain_id_is_released(request, processes):
    """pytest tears fixtures down in the reverse order of their set-up: ``processes`` depends
    on ``domain_id``, so a test's children stop before another test can take its id."""
    definition = request._pyfuncitem._fixtureinfo.name2fixturedefs["processes"][-1]  # noqa: SLF001
    assert "domain_id" in definition.argnames


def test_stopping_a_group_waits_for_the_processes_its_children_started(tmp_path):
    """A child that starts a grandchild in a session of its own (as the bringup starts its
    nodes) and ignores SIGINT: both are gone when ``stop_all`` returns."""
    import psutil

    pid_file = tmp_path / "grandchild.pid"
    code = ("import signal, subprocess, sys, time\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "g = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
            "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(120)'], start_new_session=True)\n"
            f"open({str(pid_file)!r}, 'w').write(str(g.pid))\n"
            "time.sleep(120)\n")
    group = harness.ProcessGroup()
    child = group.start([sys.executable, "-c", code], dict(os.environ))
    deadline = time.monotonic() + 30
    while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    grandchild = int(pid_file.read_text())
    group.stop_all(timeout_s=2.0)
    assert child.poll() is not None
    assert not psutil.pid_exists(grandchild) or psutil.Process(grandchild).status() == psutil.STATUS_ZOMBIE


def _claim_and_hold(start, results, release) -> None:
    start.wait()  # all together
    try:
        results.put(harness.acquire_domain_id())
    except RuntimeError:
        results.put(None)
    release.wait()  # hold the id until the test has seen every claim


def test_processes_claiming_at_once_never_share_an_id(locks):
    """Six processes race for three ids, one of them stale: three win, each a different id.
    (Forked: each has its own pid, and the lock folder patched above.)"""
    (locks / "2.lock").write_text(str(_dead_pid()))
    mp = multiprocessing.get_context("fork")
    start, release, results = mp.Barrier(6), mp.Event(), mp.Queue()
    procs = [mp.Process(target=_claim_and_hold, args=(start, results, release)) for _ in range(6)]
    for p in procs:
        p.start()
    try:
        got = [results.get(timeout=30) for _ in procs]
    finally:
        release.set()
        for p in procs:
            p.join(timeout=30)
    assert sorted(g for g in got if g is not None) == [1, 2, 3], got


def test_the_ci_profile_draws_the_same_examples_every_run():
    ci = settings.get_profile("ci")
    assert ci.derandomize and ci.deadline is None and ci.print_blob and ci.database is None
    if os.environ.get("CI") and not os.environ.get("HYPOTHESIS_PROFILE"):
        assert settings.default.derandomize and settings.default.deadline is None

    def draws() -> list[tuple[int, float]]:
        seen: list[tuple[int, float]] = []

        @settings(ci, max_examples=30)
        @given(st.integers(), st.floats(allow_nan=False))
        def record(i, x):
            seen.append((i, x))

        record()
        return seen

    first = draws()
    assert len(first) >= 10 and first == draws()


def _item(nodeid: str, *scopes: str):
    """A stand-in for a collected test that uses fixtures of the given scopes."""
    from types import SimpleNamespace

    defs = {f"f{i}": [SimpleNamespace(scope=s)] for i, s in enumerate(scopes)}
    return SimpleNamespace(nodeid=nodeid, _fixtureinfo=SimpleNamespace(name2fixturedefs=defs))


def test_unknown_tests_come_first_in_file_order_then_the_costliest():
    items = [_item("a.py::t1"), _item("a.py::t2"), _item("b.py::t1"), _item("c.py::t1"), _item("c.py::t2")]
    units = harness.schedule_units(items, {"b.py::t1": 5.0, "c.py::t2": 20.0, "a.py::t2": 1.0})
    assert [[it.nodeid for it in unit] for unit in units] == [
        ["a.py::t1"], ["c.py::t1"], ["c.py::t2"], ["b.py::t1"], ["a.py::t2"]]


def test_a_module_sharing_a_wider_fixture_is_one_unit_in_file_order():
    items = [_item("a.py::t1", "function"), _item("m.py::t1", "function"), _item("a.py::t2", "session"),
             _item("m.py::t2", "module", "function"), _item("m.py::t3"), _item("k.py::C::t1", "class")]
    units = harness.schedule_units(items, {"m.py::t3": 2.0, "k.py::C::t1": 3.0, "a.py::t1": 4.0, "a.py::t2": 0.5})
    # m.py: 2 s in all (one of its tests known), after a.py::t1 (4 s) and k.py (3 s); a session
    # fixture (built once per worker whatever the order) does not tie a module's tests together
    assert [[it.nodeid for it in unit] for unit in units] == [
        ["a.py::t1"], ["k.py::C::t1"], ["m.py::t1", "m.py::t2", "m.py::t3"], ["a.py::t2"]]


def test_recorded_cost_is_read_back(tmp_path):
    path = tmp_path / "cost.json"
    assert harness.load_cost(path) == {}
    path.write_text('{"a.py::t1": 1.5, "b.py::t[x]": 0.25}\n')
    assert harness.load_cost(path) == {"a.py::t1": 1.5, "b.py::t[x]": 0.25}


def test_the_recorder_keeps_the_cpu_seconds_each_test_reported(tmp_path):
    """What ``--record-cost PATH`` writes (and tests/cost.json holds): the teardown report of
    each test carries its CPU seconds from setup to teardown."""
    from types import SimpleNamespace

    out = tmp_path / "cost.json"
    recorder = harness._CostRecorder(out)
    for nodeid, props, failed in [("a.py::t", [], False), ("a.py::t", [("cpu_s", 2.75)], False),
                                  ("b.py::t[x]", [("other", 1), ("cpu_s", 0.125)], False),
                                  ("c.py::t", [], True), ("c.py::t", [("cpu_s", 300.0)], False)]:
        recorder.pytest_runtest_logreport(SimpleNamespace(nodeid=nodeid, user_properties=props, failed=failed))
    recorder.pytest_sessionfinish()  # c.py::t failed (timed out, say): its cost is not known
    assert harness.load_cost(out) == {"a.py::t": 2.75, "b.py::t[x]": 0.12}


def test_a_test_reports_the_cpu_seconds_of_the_processes_it_waited_for():
    """The measure itself: a child's CPU counts once it has been waited for."""
    before = harness._cpu_s()
    subprocess.run([sys.executable, "-c", "sum(i * i for i in range(5_000_000))"], check=True)
    assert harness._cpu_s() - before >= 0.1


def test_blas_runs_on_the_threads_the_session_chose():
    """One BLAS thread per test process unless the caller set OPENBLAS_NUM_THREADS: in this
    process (numpy is loaded) and in every process a test starts (the variable is inherited)."""
    import numpy as np  # noqa: F401
    from threadpoolctl import threadpool_info

    want = int(os.environ["OPENBLAS_NUM_THREADS"])
    assert {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"} == {want}
    code = "import numpy, threadpoolctl; print({p['num_threads'] for p in threadpoolctl.threadpool_info() if p['user_api'] == 'blas'})"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == str({want})
