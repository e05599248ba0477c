"""Where the shared real data sets live: ``$NTUHR_DATA``, else ``../shared/data`` beside the checkout.

Parameters and world files name files inside it as ``data://<path>`` (``data://faces/caltech101/
Faces_easy/image_0239.jpg``), never by an absolute path. Unlike ``package://`` (shipped files,
resolved by the bringup, an error when missing) a ``data://`` path is resolved by the node that
reads it, with :func:`resolve_data_uri`: the shared data are optional, and a node whose data are
absent says so and runs without them.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
DATA_SCHEME = "data://"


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


def is_data_uri(value: str) -> bool:
    return str(value).startswith(DATA_SCHEME)


def resolve_data_uri(value: str) -> str:
    """``data://<path>`` -> ``str(data_dir() / <path>)`` (which may not exist); any other
    string is returned unchanged (with ``~`` expanded)."""
    value = str(value)
    if not is_data_uri(value):
        return str(Path(value).expanduser()) if value.startswith("~") else value
    rel = value.removeprefix(DATA_SCHEME).lstrip("/")
    return str(data_dir() / rel)
