"""planner.warm_up: what a process's first plan pays once is paid before the first goal."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.unit


def test_warm_up_in_a_fresh_process_leaves_opencv_imported() -> None:
    code = ("import sys; from ntuhr_planning.planner import warm_up; "
            "took = warm_up(); assert took > 0 and 'cv2' in sys.modules; print(took)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.strip().splitlines()[-1]) > 0
