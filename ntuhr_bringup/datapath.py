"""Where the shared real data sets live: ``$NTUHR_DATA``, else ``../shared/data`` beside the checkout.

The lookup, in order (:func:`data_dir`):

1. ``$NTUHR_DATA``, when set (always, even if it does not exist: the user said so);
2. ``shared/data`` beside the checkout this code runs from (an editable install, or
   ``PYTHONPATH`` pointing at a checkout);
3. ``shared/data`` beside the checkout that holds the current directory (a non-editable
   ``pip install .``, whose code lives in site-packages and knows no checkout, run from its
   checkout);

and when none of these exists, :func:`require_data` and the callers' messages name
``NTUHR_DATA`` and the places looked at.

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
ENV_VAR = "NTUHR_DATA"


def _is_checkout(root: Path) -> bool:
    """``root`` is a source checkout of ntuhr (its pyproject names the project)."""
    try:
        text = (root / "pyproject.toml").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    return 'name = "ntuhr"' in text and (root / "ntuhr_bringup").is_dir()


def _checkout_of(start: Path) -> Path | None:
    for d in (start, *start.parents):
        if _is_checkout(d):
            return d
    return None


def data_dir_candidates() -> list[Path]:
    """Where the data are looked for when ``$NTUHR_DATA`` is not set, in order."""
    out = []
    roots = [REPO_ROOT if _is_checkout(REPO_ROOT) else None]
    try:
        roots.append(_checkout_of(Path.cwd().resolve()))
    except OSError:  # the current directory was removed
        pass
    for root in roots:
        if root is not None:
            cand = (root.parent / "shared" / "data").resolve()
            if cand not in out:
                out.append(cand)
    return out


def data_dir() -> Path:
    """The data root (it may not exist: callers check and say so, naming ``NTUHR_DATA``)."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    candidates = data_dir_candidates()
    for cand in candidates:
        if cand.is_dir():
            return cand
    # none exists: the first place looked at (or where an installed copy would look)
    return candidates[0] if candidates else (REPO_ROOT.parent / "shared" / "data").resolve()


def missing_data_reason() -> str:
    """Why the data root was not found, naming the variable to set."""
    env = os.environ.get(ENV_VAR)
    if env:
        return f"{ENV_VAR}={env} does not exist: set {ENV_VAR} to the folder holding the shared data sets"
    looked = ", ".join(str(c) for c in data_dir_candidates())
    where = (f"(looked at {looked})" if looked
             else "beside a checkout (this copy is installed and the current directory is in no checkout)")
    return (f"{ENV_VAR} is not set and no shared data were found {where}: "
            f"set {ENV_VAR} to the folder holding the shared data sets")


def require_data(*parts: str) -> Path:
    """``data_dir() / parts``, or FileNotFoundError naming the variable to set."""
    root = data_dir()
    if not root.is_dir():
        raise FileNotFoundError(missing_data_reason())
    path = root.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(
            f"{path} does not exist: set {ENV_VAR} to the folder holding the shared data sets"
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
