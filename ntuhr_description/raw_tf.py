"""A tf2_msgs/TFMessage of fixed frames, serialised by filling in its numbers.

Pure (``struct``; no rclpy). The state node publishes the same frames on ``/tf`` 50 times a
second; rclpy's publish of a TFMessage of 25 transforms converts ~300 Python fields into C
(~0.4 ms here, 2 % of a core), while publishing bytes costs ~2 us. :class:`TFBytes` lays out
the message's plain CDR (XCDR1, little endian: the 4-byte encapsulation header, then every
primitive aligned to its size from the body's start) once for a list of (parent, child)
frames, and :meth:`TFBytes.pack` writes the stamp and the seven numbers of each transform at
their offsets. Tests check the bytes against rclpy's own ``serialize_message``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence


def _align(buf: bytearray, n: int) -> None:
    buf.extend(b"\x00" * (-(len(buf) - 4) % n))  # offsets count from the body (after the 4-byte header)


def _string(buf: bytearray, text: str) -> None:
    raw = text.encode() + b"\x00"
    _align(buf, 4)
    buf.extend(struct.pack("<I", len(raw)))
    buf.extend(raw)


def _header(frame_id: str) -> bytearray:
    """The start of a plain-CDR message that opens with a std_msgs/Header: the encapsulation
    header, a zero stamp (body offset 0, filled in by :func:`_stamped`) and ``frame_id``."""
    buf = bytearray(b"\x00\x01\x00\x00")  # plain CDR, little endian
    buf.extend(b"\x00" * 8)  # header.stamp: int32 sec, uint32 nanosec
    _string(buf, frame_id)
    return buf


def _stamped(template: bytes, stamp_ns: int) -> bytearray:
    """A copy of a :func:`_header` message ``template`` with its header stamped ``stamp_ns``."""
    buf = bytearray(template)
    struct.pack_into("<iI", buf, 4, *divmod(int(stamp_ns), 1_000_000_000))
    return buf


class TFBytes:
    """The serialised TFMessage of ``frames`` [(parent, child), ...], numbers filled in by :meth:`pack`."""

    def __init__(self, frames: Sequence[tuple[str, str]]) -> None:
        self.frames = tuple((str(p), str(c)) for p, c in frames)
        buf = bytearray(b"\x00\x01\x00\x00")  # plain CDR, little endian
        buf.extend(struct.pack("<I", len(self.frames)))
        self._stamps: list[int] = []
        self._numbers: list[int] = []
        for parent, child in self.frames:
            _align(buf, 4)
            self._stamps.append(len(buf))
            buf.extend(b"\x00" * 8)  # stamp: int32 sec, uint32 nanosec
            _string(buf, parent)
            _string(buf, child)
            _align(buf, 8)
            self._numbers.append(len(buf))
            buf.extend(struct.pack("<7d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))  # translation, rotation x y z w
        self._template = bytes(buf)

    def pack(self, stamp_ns: int, numbers: Sequence[Sequence[float]]) -> bytes:
        """The message at ``stamp_ns`` with, per frame, (x, y, z, qx, qy, qz, qw)."""
        if len(numbers) != len(self.frames):
            raise ValueError(f"{len(numbers)} transforms for {len(self.frames)} frames")
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        buf = bytearray(self._template)
        for at, seven in zip(self._numbers, numbers, strict=True):
            struct.pack_into("<7d", buf, at, *seven)
        stamp = struct.pack("<iI", sec, nsec)
        for at in self._stamps:
            buf[at:at + 8] = stamp
        return bytes(buf)
