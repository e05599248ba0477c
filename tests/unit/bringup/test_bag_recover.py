"""A bag cut short (recorder killed, disk full) is rebuilt from what was flushed; a full disk
while writing is a BagWriteError, never a half-closed writer."""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_bringup.bag_recover import recover_bag
from ntuhr_bringup.bags import (
    BagError,
    BagWriteError,
    BagWriter,
    TopicQos,
    bag_info,
    bag_topics,
    read_messages,
)

pytestmark = pytest.mark.unit

STRING = "std_msgs/msg/String"


def _cdr(text: str) -> bytes:
    """A std_msgs/String in CDR (little endian)."""
    raw = text.encode() + b"\0"
    pad = b"\0" * (-len(raw) % 4)
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw + pad


def _write_cut(tmp: Path, storage: str, n_flushed: int, n_after: int) -> tuple[Path, list[tuple[str, int, bytes]]]:
    """A bag whose writer flushed ``n_flushed`` messages, wrote ``n_after`` more, and was then
    'killed': its folder is copied as it was on disk before close."""
    src = tmp / "live"
    sent = []
    w = BagWriter(src, storage, flush_period_s=3600)
    for i in range(n_flushed + n_after):
        topic = "/a" if i % 3 else "/map"
        qos = TopicQos(transient_local=True, depth=1) if topic == "/map" else None
        data = _cdr(f"message {i} " + "x" * (i % 50))
        w.write(topic, STRING, 1_000_000_000 + i * 1000, data, qos)
        sent.append((topic, 1_000_000_000 + i * 1000, data))
        if i + 1 == n_flushed:
            w.flush()
    cut = tmp / "cut"
    shutil.copytree(src, cut)
    w.close()
    return cut, sent[:n_flushed]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_killed_bag_is_recovered_with_every_flushed_message(tmp_path, storage):
    cut, flushed = _write_cut(tmp_path, storage, 400, 37)
    with pytest.raises(BagError, match="ntuhr bag recover"):
        bag_info(cut)
    rec = recover_bag(cut)
    got = [(m.topic, m.t_ns, m.data) for m in read_messages(cut)]
    assert got[: len(flushed)] == flushed  # nothing flushed is lost, order and bytes kept
    assert rec.total == len(got) == bag_info(cut)["message_count"]
    assert bag_topics(cut)["/map"][1].transient_local and not bag_topics(cut)["/a"][1].transient_local
    assert (cut / f"live.{'mcap' if storage == 'mcap' else 'db3'}.orig").is_file()


@settings(max_examples=15, deadline=None, derandomize=True)
@given(cut_bytes=st.integers(min_value=1, max_value=200_000))
def test_a_truncated_mcap_keeps_every_whole_chunk(tmp_path_factory, cut_bytes):
    tmp = tmp_path_factory.mktemp("trunc")
    w = BagWriter(tmp / "b", flush_period_s=3600)
    flushed_size = 0
    for i in range(3000):
        w.write("/a", STRING, 1000 + i, _cdr(f"m{i}" + "y" * 200))
        if i == 1999:
            w.flush()
            flushed_size = (tmp / "b" / "b.mcap").stat().st_size
            n_flushed = w.count
    w.flush()
    w.close()
    full = (tmp / "b" / "b.mcap").read_bytes()
    keep = max(flushed_size, len(full) - cut_bytes)  # never shorter than what the first flush made durable
    (tmp / "c").mkdir()
    (tmp / "c" / "c.mcap").write_bytes(full[:keep])
    rec = recover_bag(tmp / "c", keep_original=False)
    assert rec.total >= n_flushed
    times = [m.t_ns for m in read_messages(tmp / "c")]
    assert times == list(range(1000, 1000 + len(times)))
    assert not (tmp / "c" / "c.mcap.orig").exists()


def test_recover_says_what_is_missing(tmp_path):
    with pytest.raises(BagError, match="is not a folder"):
        recover_bag(tmp_path / "absent")
    with pytest.raises(BagError, match="no .mcap or .db3 file"):
        recover_bag(tmp_path)


def test_a_full_disk_is_a_bag_write_error_and_the_bag_still_closes(tmp_path, monkeypatch):
    w = BagWriter(tmp_path / "b", flush_period_s=3600)
    for i in range(10):
        w.write("/a", STRING, 1000 + i, _cdr(str(i)))
    w.flush()
    storage = w._writer.storage

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(storage, "close_chunk", full)
    w.write("/a", STRING, 2000, _cdr("late"))
    with pytest.raises(BagWriteError, match="No space left on device"):
        w.flush()
    with pytest.raises(BagWriteError, match="closing .* No space left"):
        w.close()
    # what was flushed before is all there once recovered
    rec = recover_bag(tmp_path / "b")
    assert rec.total == 10


def test_an_unwritable_output_is_a_bag_error(tmp_path):
    (tmp_path / "file").write_text("")  # unwritable even as root: its parent is a file
    with pytest.raises(BagError, match="cannot create the bag"):
        BagWriter(tmp_path / "file" / "bag")
