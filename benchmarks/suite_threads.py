"""CPU and wall time of test files with one BLAS/OpenMP thread per process (what
tests/conftest.py sets for the suite) against the libraries' default (a thread per core), in
the same session, interleaved (ABAB...) so both see the same machine load.

Each run is a fresh ``pytest -n 0 -q`` process on the given test files, with
``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` set to 1 or to the core
count; CPU time is that process's and its children's (``resource.getrusage``).

Usage: ``python benchmarks/suite_threads.py [--rounds 2] TEST...``
(default: tests/unit/faces/test_identify.py, whose PCA is BLAS-bound)
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, summary  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def run_once(tests: list[str], threads: int) -> dict[str, float]:
    env = {**os.environ, **{v: str(threads) for v in THREAD_VARS}, "PYTHONPATH": str(ROOT)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "-n", "0", *tests],
                         cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"pytest failed with {threads} thread(s):\n{res.stdout[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tests", nargs="*", default=["tests/unit/faces/test_identify.py"])
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    runs: dict[str, list[dict[str, float]]] = {"one_thread": [], "default_threads": []}
    for _ in range(args.rounds):
        runs["one_thread"].append(run_once(args.tests, 1))
        runs["default_threads"].append(run_once(args.tests, cores))
    result = {
        "what": "pytest -n 0 on the test files, one BLAS/OpenMP thread vs one per core, interleaved in one session",
        "tests": args.tests,
        "cores": cores,
        "load_avg_1m_at_end": os.getloadavg()[0],
    }
    for name, rs in runs.items():
        result[name] = {"wall_s": summary(r["wall_s"] for r in rs), "cpu_s": summary(r["cpu_s"] for r in rs)}
    one, default = result["one_thread"], result["default_threads"]
    result["cpu_ratio_default_over_one"] = default["cpu_s"]["median"] / one["cpu_s"]["median"]
    result["wall_ratio_default_over_one"] = default["wall_s"]["median"] / one["wall_s"]["median"]
    emit(result, name="suite_threads")


if __name__ == "__main__":
    main()
