"""
sensor_msgs/CompressedImage (JPEG, PNG) <-> numpy, as image_transport's ``compressed`` plugin writes them.

ROS-free. :func:`check_compressed` reads only the container's header (the JPEG start-of-frame marker, the PNG
IHDR chunk) to say what the data is and how large, so a node can refuse garbage where it arrives, before it takes
the place of a good frame; :func:`decode_compressed` decodes to the 8-bit BGR every algorithm works on;
:func:`encode_compressed` encodes one (``make_bag --compressed``, the Foxglove bridge). Errors are
:class:`ImageConversionError`, so compressed input fails exactly as a bad raw frame does.
"""
from __future__ import annotations

from dataclasses import dataclass
import struct

import cv2
import numpy as np

from cadenet_common.image_conversion import ImageConversionError

JPEG_MAGIC = b"\xff\xd8\xff"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
COMPRESSED_KINDS = ("jpeg", "png")
# JPEG start-of-frame markers (baseline, extended, progressive, lossless, ...); not DHT (C4), JPG (C8), DAC (CC)
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


@dataclass(frozen=True)
class CompressedInfo:
    """What a compressed image's header says: its container and size in px."""

    kind: str
    width: int
    height: int


def _jpeg_size(data: memoryview) -> tuple[int, int]:
    """Return (width, height) from the JPEG's start-of-frame segment; walks the segment headers only."""
    offset = 2
    while offset + 4 <= len(data):
        if data[offset] != 0xFF:
            raise ImageConversionError(f"corrupt JPEG: no marker at byte {offset}")
        marker = data[offset + 1]
        if marker == 0xFF:  # fill byte
            offset += 1
            continue
        if marker in (0x01,) or 0xD0 <= marker <= 0xD7:  # markers without a length
            offset += 2
            continue
        length = (data[offset + 2] << 8) | data[offset + 3]
        if marker in _SOF_MARKERS:
            if offset + 9 > len(data):
                break
            height, width = struct.unpack(">HH", data[offset + 5:offset + 9])
            return width, height
        if marker == 0xDA or length < 2:  # start of scan before any frame header
            break
        offset += 2 + length
    raise ImageConversionError(f"JPEG of {len(data)} B without a frame header (truncated or corrupt)")


def check_compressed(data) -> CompressedInfo:
    """
    Return the kind and size of JPEG or PNG data; raise ImageConversionError with the reason otherwise.

    Cheap (headers only, no pixel decoded). The kind comes from the data's signature, not from the message's
    ``format`` string, which cameras fill in inconsistently (``jpeg``, ``bgr8; jpeg compressed bgr8``, ...).
    """
    view = memoryview(data).cast("B")
    if len(view) == 0:
        raise ImageConversionError("empty compressed image")
    head = bytes(view[:8])
    if head.startswith(JPEG_MAGIC):
        width, height = _jpeg_size(view)
        kind = "jpeg"
    elif head == PNG_MAGIC:
        if len(view) < 24 or bytes(view[12:16]) != b"IHDR":
            raise ImageConversionError(f"PNG of {len(view)} B without an IHDR chunk (truncated or corrupt)")
        width, height = struct.unpack(">II", view[16:24])
        kind = "png"
    else:
        raise ImageConversionError(f"compressed data is neither JPEG nor PNG (starts {head[:4].hex()}); "
                                   f"supported: {', '.join(COMPRESSED_KINDS)}")
    if width <= 0 or height <= 0:
        raise ImageConversionError(f"zero-size {kind} image ({width}x{height})")
    return CompressedInfo(kind, int(width), int(height))


def decode_compressed(data, expected: CompressedInfo | None = None) -> np.ndarray:
    """Return a contiguous uint8 BGR array (H, W, 3) of JPEG or PNG data (16-bit PNGs scaled to 8 bits)."""
    info = expected or check_compressed(data)
    buffer = np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    bgr = cv2.imdecode(buffer, cv2.IMREAD_COLOR)  # IMREAD_COLOR: 8-bit BGR whatever the source depth
    if bgr is None:
        raise ImageConversionError(f"{info.kind} data of {buffer.size} B could not be decoded (corrupt)")
    if bgr.shape[:2] != (info.height, info.width):
        raise ImageConversionError(f"{info.kind} decoded to {bgr.shape[1]}x{bgr.shape[0]}, its header says "
                                   f"{info.width}x{info.height}")
    return bgr


def encode_compressed(bgr: np.ndarray, kind: str = "jpeg", quality: int = 90) -> bytes:
    """Encode a uint8 BGR (or mono) array as JPEG (``quality`` 1-100) or PNG (``quality`` unused, level 3)."""
    if kind not in COMPRESSED_KINDS:
        raise ValueError(f"compression {kind!r} is not one of {COMPRESSED_KINDS}")
    if kind == "jpeg":
        params = [cv2.IMWRITE_JPEG_QUALITY, int(np.clip(quality, 1, 100))]
    else:
        params = [cv2.IMWRITE_PNG_COMPRESSION, 3]  # image_transport's default level
    ok, encoded = cv2.imencode(".jpg" if kind == "jpeg" else ".png", np.ascontiguousarray(bgr), params)
    if not ok:
        raise ImageConversionError(f"OpenCV could not encode a {bgr.shape} {bgr.dtype} array as {kind}")
    return encoded.tobytes()


def transport_format(kind: str, encoding: str = "bgr8") -> str:
    """Return the CompressedImage ``format`` string image_transport's compressed plugin writes."""
    return f"{encoding}; {kind} compressed {encoding}"
