"""shm.py removes only this user's Fast DDS files that nothing uses, never a live one."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ntuhr_bringup import shm

pytestmark = pytest.mark.unit


def _touch(d, name):
    p = d / name
    p.write_bytes(b"\0" * 64)
    return p


def test_an_unused_segment_is_removed_and_one_held_open_is_kept(tmp_path):
    stale = _touch(tmp_path, "fastrtps_dead")
    live = _touch(tmp_path, "fastrtps_live")
    other = _touch(tmp_path, "unrelated_file")
    holder = subprocess.Popen([sys.executable, "-c", f"f = open({str(live)!r}); import time; time.sleep(30)"])
    try:
        # wait until the holder has the file open
        for _ in range(200):
            if any(os.readlink(f"/proc/{holder.pid}/fd/{fd}") == str(live)
                   for fd in os.listdir(f"/proc/{holder.pid}/fd")):
                break
            subprocess.run(["sleep", "0.02"])
        assert shm.clean_stale_shm(tmp_path) == 1
    finally:
        holder.kill()
        holder.wait()
    assert not stale.exists() and live.exists() and other.exists()


def test_a_segment_created_while_processes_are_read_is_not_removed(tmp_path, monkeypatch):
    """The race: a node creates (and opens) a segment after /proc was read. Listed after the
    read, it would look unused; listed before, it is no candidate."""
    real = shm._files_in_use
    made = tmp_path / "fastrtps_new"

    def reading_proc(shm_dir=shm.SHM_DIR):
        used = real(shm_dir)
        made.write_bytes(b"\0")  # the node creates it now; its open fd is no longer looked at
        return used

    monkeypatch.setattr(shm, "_files_in_use", reading_proc)
    assert shm.clean_stale_shm(tmp_path) == 0
    assert made.exists()


def test_another_users_files_are_left_alone(tmp_path, monkeypatch):
    stale = _touch(tmp_path, "fastrtps_theirs")
    monkeypatch.setattr(shm.os, "getuid", lambda: os.stat(stale).st_uid + 1)
    assert shm.stale_shm_files(tmp_path) == []
    assert shm.clean_stale_shm(tmp_path) == 0
    assert stale.exists()


def test_a_symlink_is_not_followed(tmp_path):
    target = _touch(tmp_path, "precious")
    (tmp_path / "fastrtps_link").symlink_to(target)
    assert shm.clean_stale_shm(tmp_path) == 0
    assert target.exists()
