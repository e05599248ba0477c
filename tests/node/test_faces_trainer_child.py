"""The faces node's child processes (training, gallery enrolment): a chatty child does not
block on its stderr pipe, its last line is the reason, and a stop of the node ends it."""

from __future__ import annotations

import sys
import threading
import time

import pytest

from ntuhr_faces.faces_node import run_child

pytestmark = pytest.mark.node


def test_a_child_that_writes_megabytes_to_stderr_does_not_block():
    chatty = "import sys\nfor i in range(20000): sys.stderr.write('x' * 100 + '\\n')\nsys.stderr.write('the reason\\n')\nsys.exit(3)"
    t0 = time.monotonic()
    code, reason = run_child([sys.executable, "-c", chatty], threading.Event())
    assert (code, reason) == (3, "the reason")
    assert time.monotonic() - t0 < 30


def test_a_silent_failure_names_its_exit_code():
    assert run_child([sys.executable, "-c", "raise SystemExit(4)"], threading.Event()) == (4, "exit code 4")


def test_closing_ends_the_child():
    closing = threading.Event()
    holder = type("Holder", (), {})()
    threading.Timer(0.5, closing.set).start()
    t0 = time.monotonic()
    assert run_child([sys.executable, "-c", "import time; time.sleep(60)"], closing, holder) == (None, "")
    assert time.monotonic() - t0 < 10
    assert holder._trainer.poll() is not None
