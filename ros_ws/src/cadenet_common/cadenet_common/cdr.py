"""
Reading the few serialised (CDR) messages the hot paths need, without deserialising them.

A 1280x720 camera frame is 2.8 MB; turning its CDR bytes into a sensor_msgs/Image costs rclpy about
3 ms, for every frame and every subscriber, including the frames a busy node then drops. A node that
subscribes with ``raw=True`` reads the few fields it needs here and views the pixels in place:
:func:`image_fields` returns them with ``data`` a zero-copy memoryview of the payload. ROS-free;
classic CDR (XCDR1) of either byte order, as rmw_fastrtps writes ROS 2 messages.
"""
from __future__ import annotations

from dataclasses import dataclass
import struct

_ENCAPSULATION = {0: ">", 1: "<"}  # CDR_BE, CDR_LE (the second byte of the 4-byte header)


class CdrError(ValueError):
    """The bytes are not the expected message in classic CDR; the text says why."""


class _Reader:
    def __init__(self, data):
        self.view = memoryview(data)
        if len(self.view) < 4 or self.view[0] != 0 or self.view[1] not in _ENCAPSULATION:
            raise CdrError("not a classic CDR payload (unknown encapsulation header)")
        self.order = _ENCAPSULATION[self.view[1]]
        self.offset = 4  # alignment counts from here, the end of the encapsulation header

    def _align(self, size: int) -> None:
        self.offset += (-(self.offset - 4)) % size

    def _take(self, size: int) -> memoryview:
        if self.offset + size > len(self.view):
            raise CdrError(f"truncated message: {size} B wanted at offset {self.offset} of {len(self.view)} B")
        chunk = self.view[self.offset:self.offset + size]
        self.offset += size
        return chunk

    def scalar(self, code: str):
        size = struct.calcsize(code)
        self._align(size)
        return struct.unpack(self.order + code, self._take(size))[0]

    def string(self) -> str:
        length = self.scalar("I")  # includes the terminating NUL
        raw = bytes(self._take(length))
        return raw[:-1].decode("utf-8", errors="replace") if length else ""

    def byte_sequence(self) -> memoryview:
        return self._take(self.scalar("I"))


@dataclass
class ImageFields:
    """The fields of a serialised sensor_msgs/Image; ``data`` views the pixels inside the payload."""

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


@dataclass
class CompressedImageFields:
    """The fields of a serialised sensor_msgs/CompressedImage; ``data`` views the JPEG or PNG bytes in the payload."""

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    format: str  # noqa: A003 (the message's field name)
    data: memoryview


def header_stamp_ns(data) -> int | None:
    """Return the header stamp (ns) of a serialised message that starts with a std_msgs/Header, or None."""
    try:
        reader = _Reader(data)
        return reader.scalar("i") * 1_000_000_000 + reader.scalar("I")
    except (CdrError, struct.error):
        return None


def image_fields(data) -> ImageFields:
    """Read a serialised sensor_msgs/Image; raise CdrError if it is not one (or is truncated)."""
    reader = _Reader(data)
    try:
        sec, nanosec = reader.scalar("i"), reader.scalar("I")
        frame_id = reader.string()
        height, width = reader.scalar("I"), reader.scalar("I")
        encoding = reader.string()
        is_bigendian = reader.scalar("B")
        step = reader.scalar("I")
        pixels = reader.byte_sequence()
    except struct.error as error:
        raise CdrError(f"malformed sensor_msgs/Image: {error}") from None
    return ImageFields(sec, nanosec, frame_id, height, width, encoding, is_bigendian, step, pixels)


def compressed_image_fields(data) -> CompressedImageFields:
    """Read a serialised sensor_msgs/CompressedImage; raise CdrError if it is not one (or is truncated)."""
    reader = _Reader(data)
    try:
        sec, nanosec = reader.scalar("i"), reader.scalar("I")
        frame_id = reader.string()
        compression = reader.string()
        payload = reader.byte_sequence()
    except struct.error as error:
        raise CdrError(f"malformed sensor_msgs/CompressedImage: {error}") from None
    return CompressedImageFields(sec, nanosec, frame_id, compression, payload)
