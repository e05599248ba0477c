"""Clean up Fast DDS shared-memory files that no living process uses.

A process killed with SIGKILL leaves ``/dev/shm/fastrtps_*`` segments (and their ``sem.``
and ``_el`` companions) behind. A file is stale when no process on the machine has it open
or mapped; only those are removed, so a clean-up never disturbs running nodes.

The order matters: the candidates are listed first and the processes read after, so that a
segment created meanwhile is never a candidate, and one listed is seen by the process that
created it (which holds it open from its creation). Only the current user's files are
candidates: another user's segments are theirs to clean.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

SHM_DIR = Path("/dev/shm")
_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing", "sem.fast_datasharing")


def _files_in_use(shm_dir: Path = SHM_DIR) -> set[str]:
    """Names of the files in ``shm_dir`` that some process has open or mapped."""
    prefix = f"{shm_dir}/"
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
                if target.startswith(prefix):
                    used.add(os.path.basename(target.split(" (deleted)")[0]))
        except OSError:
            pass
        try:
            with open(f"{base}/maps", encoding="utf-8", errors="replace") as fh:
                for line in fh:
                    i = line.find(prefix)
                    if i >= 0:
                        used.add(os.path.basename(line[i:].strip().split(" (deleted)")[0]))
        except OSError:
            pass
    return used


def ntuhr_shm_files(shm_dir: Path = SHM_DIR, uid: int | None = None) -> list[Path]:
    """The Fast DDS files in ``shm_dir`` (owned by ``uid``, when given)."""
    if not shm_dir.is_dir():
        return []
    out = []
    for p in shm_dir.iterdir():
        if not p.name.startswith(_PREFIXES):
            continue
        if uid is not None:
            try:
                st = p.lstat()
            except OSError:
                continue  # removed meanwhile
            if st.st_uid != uid or not stat.S_ISREG(st.st_mode):  # lstat: a symlink is no segment
                continue
        out.append(p)
    return sorted(out)


def stale_shm_files(shm_dir: Path = SHM_DIR) -> list[Path]:
    """This user's Fast DDS files in ``shm_dir`` that no process has open or mapped."""
    candidates = ntuhr_shm_files(shm_dir, uid=os.getuid())  # before /proc is read: see above
    used = _files_in_use(shm_dir)
    out = []
    for p in candidates:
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
