"""Child processes that do not outlive their parent (Linux ``PR_SET_PDEATHSIG``).

A supervisor killed with SIGKILL runs no clean-up: without help its children, and theirs,
keep running and keep publishing. :func:`die_with_parent` returns a ``preexec_fn`` for
:class:`subprocess.Popen` that asks the kernel to send ``sig`` to the child when the thread
that started it ends (the whole parent process, when that is its main thread), and closes the
race of a parent that died before the request was made. Elsewhere than Linux it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
from collections.abc import Callable

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _prctl():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _prctl()


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None]:
    """A ``preexec_fn`` that gives the child the parent-death signal ``sig``.

    Start the child from a thread that lives as long as the child should (the kernel sends
    the signal when the *thread* that forked it exits).
    """
    parent = os.getpid()

    def preexec() -> None:
        if _PRCTL is None:
            return
        _PRCTL(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the request: act on it now
            os.kill(os.getpid(), sig)

    return preexec


def kill_group(pgid: int, sig: int = signal.SIGKILL) -> None:
    """Signal every process of group ``pgid`` (nothing if it is gone or not ours)."""
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass
