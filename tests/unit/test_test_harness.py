"""The test harness itself (tests/conftest.py): ROS domain id locks and the hypothesis profile."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys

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
