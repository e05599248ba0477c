"""A read-only install caches the compiled kernels under $XDG_CACHE_HOME (ntuhr_bringup.numba_cache)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from ntuhr_bringup.numba_cache import cache_dir

pytestmark = pytest.mark.unit

SOURCES = ["ntuhr_vision/compiled.py", "ntuhr_planning/wave.py"]
ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("source", SOURCES)
def test_cache_dir_falls_back_when_the_package_is_read_only(monkeypatch, tmp_path: Path, source: str) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    here = (ROOT / source).resolve().parent
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p).is_relative_to(here) else real(p, mode))
    assert cache_dir(ROOT / source) == str(tmp_path / "ntuhr" / "numba")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert cache_dir(ROOT / source) is None  # the user's choice stands


def test_a_writable_checkout_keeps_numbas_default(monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    if not os.access(ROOT / "ntuhr_planning", os.W_OK):
        pytest.skip("this checkout is read-only")
    assert cache_dir(ROOT / "ntuhr_planning" / "wave.py") is None
