"""Compile (or load from numba's cache) every compiled kernel of the stack, ahead of use.

    python -m ntuhr_bringup.kernels        # what ./run tests does before pytest

The planner's NF1 wave (``ntuhr_planning.wave``) and the matcher's kernels
(``ntuhr_vision.compiled``: the default matcher, the winner-update search, the window sum at
candidates, the report-mode matcher) and the simulation's floor renderer
(``ntuhr_description.floor_render``) are compiled by numba the first time they are used on a machine: 15-20 s of CPU
for all of them, once; afterwards they load from the cache in about a second. Each node pays
this at its own start (before its first goal or pair), but a test that starts a node inside a
timeout should not, and neither should parallel test workers compile the same kernels at the
same time: ``./run tests`` runs this module once first. It prints one line per group that had
to be compiled (the kernels' own modules say so) and a summary when anything took long.
"""

from __future__ import annotations

import sys
import time


def warm_all() -> dict[str, float]:
    """Seconds spent per kernel group (compiling, or loading from the cache)."""
    from ntuhr_planning.wave import warm_up
    from ntuhr_vision import compiled

    spent = {"planning.wave": warm_up()}
    for group in ("matcher", "wus", "exact", "report"):
        spent[f"vision.{group}"] = compiled.ensure_compiled(group)
    from ntuhr_description.floor_render import ensure_compiled as floor_renderer

    spent["description.floor_render"] = floor_renderer()
    return spent


def main() -> int:
    t0 = time.perf_counter()
    spent = warm_all()
    total = time.perf_counter() - t0
    if total > 5.0:
        parts = ", ".join(f"{k} {v:.1f} s" for k, v in spent.items())
        print(f"[kernels] compiled kernels ready in {total:.1f} s ({parts}); cached for later runs", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
