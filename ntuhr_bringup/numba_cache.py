"""Where numba keeps the machine code of the stack's compiled kernels.

Every module with ``@njit(cache=True)`` kernels (``ntuhr_planning.wave``,
``ntuhr_vision.compiled``, ``ntuhr_vision.wus``) calls :func:`configure` with its own path
before it imports numba. numba's default cache lives beside the source (``__pycache__``);
when that folder is not writable (a read-only install) the cache goes to
``$XDG_CACHE_HOME/ntuhr/numba`` (else a temporary folder). ``NUMBA_CACHE_DIR`` set by the
user always wins. numba reads the variable when it is first imported, so the first kernel
module to load decides for the process; the fallback is the same for all of them.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir(source: str | Path) -> str | None:
    """NUMBA_CACHE_DIR to use for kernels defined in ``source``, or None when numba's default
    (beside the source) is writable or the user chose one."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    here = Path(source).resolve().parent
    pycache = here / "__pycache__"
    if os.access(pycache if pycache.is_dir() else here, os.W_OK):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    for root in (Path(base), Path(tempfile.gettempdir())):
        target = root / "ntuhr" / "numba"
        try:
            target.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(target, os.W_OK):
            return str(target)
    return None


def configure(source: str | Path) -> None:
    """Set NUMBA_CACHE_DIR for a read-only install of ``source`` (before numba is imported)."""
    fallback = cache_dir(source)
    if fallback is not None:
        os.environ["NUMBA_CACHE_DIR"] = fallback
