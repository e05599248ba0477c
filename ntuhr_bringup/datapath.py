"""Where the shared real data sets live: ``$NTUHR_DATA``, else ``../shared/data`` beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir() -> Path:
    """The data root (it may not exist: callers check and say so)."""
    env = os.environ.get("NTUHR_DATA")
    if env:
        return Path(env).expanduser()
    return (REPO_ROOT.parent / "shared" / "data").resolve()


def require_data(*parts: str) -> Path:
    """``data_dir() / parts``, or FileNotFoundError naming the variable to set."""
    path = data_dir().joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(
            f"{path} does not exist: set NTUHR_DATA to the folder holding the shared data sets"
        )
    return path
