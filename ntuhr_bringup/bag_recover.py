"""Rebuild a bag whose recording was cut short (``ntuhr bag recover DIR``); no rclpy here.

A recorder killed mid-bag (SIGKILL, power loss, a full disk) leaves its storage file without
metadata.yaml and, for MCAP, without the summary and index written at close. What it flushed
is intact: MCAP chunks are written whole and fsynced about every second, sqlite3 commits
about every second (:class:`ntuhr_bringup.bags.BagWriter`).

Recovery reads the records in file order, MCAP with the ``mcap`` library's stream reader
(which stops at the first record cut short, so a truncated tail costs only what was not
flushed), sqlite3 with plain queries, and writes every message it finds into a new bag,
with each topic's type and offered QoS, beside the old file; the new bag then replaces the
folder's content (the old file is kept as ``<name>.<ext>.orig`` unless ``keep_original`` is
False). It reports what it found and where the readable part ended.
"""

from __future__ import annotations

import shutil
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.rosbag2.metadata import parse_qos

from ntuhr_bringup.bags import BagError, BagWriter, TopicQos, default_qos, typestore


@dataclass
class Recovery:
    """What :func:`recover_bag` found: messages per topic, and why reading stopped."""

    path: Path
    storage: str
    counts: dict[str, int] = field(default_factory=dict)
    skipped_topics: dict[str, str] = field(default_factory=dict)
    stopped: str = ""  # why the file could not be read further ("" = it ended cleanly)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def _qos(text: str, topic: str) -> TopicQos:
    try:
        profiles = parse_qos(text)
    except Exception:
        return default_qos(topic)
    return TopicQos.from_rosbags(profiles[0]) if profiles else default_qos(topic)


# (topic, msgtype, qos) per channel id; messages as (channel id, t_ns, data); then why it stopped
_Scan = tuple[dict[int, tuple[str, str, TopicQos]], Iterator[tuple[int, int, bytes]]]


def _scan_mcap(file: Path, rec: Recovery) -> _Scan:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    channels: dict[int, tuple[str, str, TopicQos]] = {}
    schemas: dict[int, str] = {}

    def messages() -> Iterator[tuple[int, int, bytes]]:
        with file.open("rb") as fh:
            try:
                for r in StreamReader(fh, skip_magic=False).records:
                    if isinstance(r, Schema):
                        schemas[r.id] = r.name
                    elif isinstance(r, Channel):
                        msgtype = schemas.get(r.schema_id, "")
                        qos = _qos(r.metadata.get("offered_qos_profiles", ""), r.topic)
                        channels[r.id] = (r.topic, msgtype, qos)
                    elif isinstance(r, Message):
                        yield r.channel_id, r.log_time, r.data
            except Exception as exc:  # the tail cut short, or garbage after the last flush
                rec.stopped = f"{type(exc).__name__}: {exc}".rstrip(": ") or type(exc).__name__

    return channels, messages()


def _scan_sqlite3(file: Path, rec: Recovery) -> _Scan:
    try:
        conn = sqlite3.connect(f"file:{file}?mode=ro", uri=True)
        rows = conn.execute("SELECT id, name, type, offered_qos_profiles FROM topics").fetchall()
    except sqlite3.Error as exc:
        raise BagError(f"{file} is not a readable rosbag2 sqlite3 file: {exc}") from None
    channels = {int(i): (name, msgtype, _qos(q or "", name)) for i, name, msgtype, q in rows}

    def messages() -> Iterator[tuple[int, int, bytes]]:
        try:
            for cid, t_ns, data in conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
                yield int(cid), int(t_ns), bytes(data)
        except sqlite3.Error as exc:
            rec.stopped = f"sqlite3: {exc}"
        finally:
            conn.close()

    return channels, messages()


def _storage_file(path: Path) -> tuple[Path, str]:
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
    if not files:
        raise BagError(f"{path} holds no .mcap or .db3 file to recover")
    if len(files) > 1:
        raise BagError(f"{path} holds several storage files ({', '.join(f.name for f in files)}): recover one at a time")
    return files[0], ("mcap" if files[0].suffix == ".mcap" else "sqlite3")


def recover_bag(path: Path | str, *, keep_original: bool = True) -> Recovery:
    """Rebuild the bag folder ``path`` from its storage file; BagError if there is none."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{path} is not a folder")
    file, storage = _storage_file(path)
    rec = Recovery(path, storage)
    scan = _scan_mcap if storage == "mcap" else _scan_sqlite3
    channels, messages = scan(file, rec)
    work = path.with_name(f".{path.name}.recovering")
    if work.exists():
        shutil.rmtree(work)
    known = typestore().types
    writer = BagWriter(work, storage, flush_period_s=3600.0)
    try:
        for cid, t_ns, data in messages:
            topic, msgtype, qos = channels.get(cid, ("", "", TopicQos()))
            if not topic or topic in rec.skipped_topics:
                continue
            if msgtype not in known:
                rec.skipped_topics[topic] = f"type {msgtype!r} is not in the Jazzy type store"
                continue
            writer.write(topic, msgtype, t_ns, data, qos)
            rec.counts[topic] = rec.counts.get(topic, 0) + 1
        for topic, msgtype, qos in channels.values():  # topics with no message flushed yet
            if msgtype in known and not writer.has_topic(topic):
                writer.add_topic(topic, msgtype, qos)
                rec.counts.setdefault(topic, 0)
        writer.close()
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    # the new bag takes the folder's place; the old file is kept aside (or dropped)
    if keep_original:
        file.replace(file.with_name(file.name + ".orig"))
    else:
        file.unlink()
    for f in work.iterdir():
        f.replace(path / (path.name + f.suffix if f.suffix in (".mcap", ".db3") else f.name))
    work.rmdir()
    _fix_relative_path(path, storage)
    return rec


def _fix_relative_path(path: Path, storage: str) -> None:
    """metadata.yaml names the storage file after the folder it was written in."""
    import yaml

    meta = path / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    name = path.name + (".mcap" if storage == "mcap" else ".db3")
    info["relative_file_paths"] = [name]
    for f in info.get("files") or []:
        f["path"] = name
    tmp = meta.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
    tmp.replace(meta)
