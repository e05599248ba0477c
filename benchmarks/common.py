"""Helpers shared by the benchmark scripts: timing, summaries, JSON, progress."""

from __future__ import annotations

import json
import platform
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def summary(values: Iterable[float]) -> dict[str, float]:
    """median, p10, p90, min, max, mean and n of a sample."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "p10": float(np.percentile(a, 10)),
        "p90": float(np.percentile(a, 90)),
        "min": float(a.min()),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


def time_runs(fn: Callable[[], Any], runs: int = 7, warmup: int = 1) -> list[float]:
    """Wall-clock seconds of ``runs`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def progress(items: Iterable[T], total: int | None = None, label: str = "") -> Iterator[T]:
    """A plain progress bar on stderr (no dependency)."""
    total = total if total is not None else (len(items) if hasattr(items, "__len__") else None)
    t0 = time.monotonic()
    for i, item in enumerate(items, 1):
        yield item
        if sys.stderr.isatty() or i == total or i % max(1, (total or 100) // 20) == 0:
            if total:
                filled = int(30 * i / total)
                bar = "#" * filled + "." * (30 - filled)
                eta = (time.monotonic() - t0) / i * (total - i)
                sys.stderr.write(f"\r{label} [{bar}] {i}/{total} eta {eta:5.0f} s")
            else:
                sys.stderr.write(f"\r{label} {i}")
            sys.stderr.flush()
    sys.stderr.write("\n")


def machine() -> dict[str, Any]:
    import os

    return {"python": platform.python_version(), "cpus": os.cpu_count(), "machine": platform.machine()}


RESULTS_DIR = Path(__file__).resolve().parent / "results"


def provenance() -> dict[str, Any]:
    """Where and when a result was measured: commit (and whether the tree was dirty), UTC date,
    machine, and the load average at the end of the run (timings on a loaded machine are
    upper bounds)."""
    import datetime
    import os
    import subprocess

    root = Path(__file__).resolve().parent.parent

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {
        "commit": git("rev-parse", "HEAD") or "unknown",
        "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "loadavg": list(os.getloadavg()),
    }


def emit(result: dict[str, Any], name: str | None = None) -> None:
    """Print the benchmark's JSON object on stdout; with ``name``, also write it (with its
    provenance) to ``benchmarks/results/<name>.json``, the file README figures come from."""
    result.setdefault("machine", machine())
    if name is not None:
        result.setdefault("provenance", provenance())
        RESULTS_DIR.mkdir(parents=True, exist_ok=True)
        (RESULTS_DIR / f"{name}.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    print(json.dumps(result, indent=2, default=float))


def out_dir(path: str | None, name: str) -> Path:
    p = Path(path) if path else Path("/tmp/ntuhr-bench") / name
    p.mkdir(parents=True, exist_ok=True)
    return p
