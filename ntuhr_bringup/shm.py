"""Clean up Fast DDS shared-memory files that no living process uses.

A process killed with SIGKILL leaves ``/dev/shm/fastrtps_*`` segments (and their ``sem.``
and ``_el`` companions) behind. A file is stale when no process on the machine has it open
or mapped; only those are removed, so a clean-up never disturbs running nodes.
"""

from __future__ import annotations

import os
from pathlib import Path

SHM_DIR = Path("/dev/shm")
_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing", "sem.fast_datasharing")


def _files_in_use() -> set[str]:
    used: set[str] = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        base = f"/proc/{pid}"
        try:
            for fd in os.listdir(f"{base}/fd"):
                try:
                    target = os.readlink(f"{base}/fd/{fd}")
                except OSError:
                    continue
                if target.startswith("/dev/shm/"):
                    used.add(os.path.basename(target.split(" (deleted)")[0]))
        except OSError:
            pass
        try:
            with open(f"{base}/maps", encoding="utf-8", errors="replace") as fh:
                for line in fh:
                    i = line.find("/dev/shm/")
                    if i >= 0:
                        used.add(os.path.basename(line[i:].strip().split(" (deleted)")[0]))
        except OSError:
            pass
    return used


def ntuhr_shm_files(shm_dir: Path = SHM_DIR) -> list[Path]:
    if not shm_dir.is_dir():
        return []
    return sorted(p for p in shm_dir.iterdir() if p.name.startswith(_PREFIXES))


def stale_shm_files(shm_dir: Path = SHM_DIR) -> list[Path]:
    """Fast DDS files in ``shm_dir`` that no process has open or mapped."""
    used = _files_in_use()
    out = []
    for p in ntuhr_shm_files(shm_dir):
        name = p.name
        # a port's lock file ("..._el") and semaphores belong with their segment
        stem = name.removeprefix("sem.").removesuffix("_el").removesuffix("_sl")
        if name in used or stem in used or f"{stem}_el" in used:
            continue
        out.append(p)
    return out


def clean_stale_shm(shm_dir: Path = SHM_DIR) -> int:
    """Remove stale Fast DDS files; return how many were removed."""
    n = 0
    for p in stale_shm_files(shm_dir):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n
