"""
sensor_msgs/Image <-> numpy, without cv_bridge (not available from the wheels).

ROS-free: functions take the Image fields (or any object that has them) so that they are
testable with plain numpy. Every algorithm in the project works on 8-bit BGR frames, so
:func:`image_to_bgr8` converts each encoding a camera may send to that, and raises
:class:`ImageConversionError` with a clear reason for input that cannot be used.
"""
from __future__ import annotations

import cv2
import numpy as np

# encoding -> (channels, numpy dtype, cv2 conversion to BGR or None)
_ENCODINGS = {
    "bgr8": (3, np.uint8, None),
    "rgb8": (3, np.uint8, cv2.COLOR_RGB2BGR),
    "bgra8": (4, np.uint8, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, np.uint8, cv2.COLOR_RGBA2BGR),
    "mono8": (1, np.uint8, cv2.COLOR_GRAY2BGR),
    "8UC1": (1, np.uint8, cv2.COLOR_GRAY2BGR),
    "8UC3": (3, np.uint8, None),
    "mono16": (1, np.uint16, cv2.COLOR_GRAY2BGR),
    "16UC1": (1, np.uint16, cv2.COLOR_GRAY2BGR),
}
SUPPORTED_ENCODINGS = tuple(_ENCODINGS)


class ImageConversionError(ValueError):
    """The message cannot be turned into an image; the text says why."""


def check_image_fields(encoding: str, height: int, width: int, step: int, data_length: int) -> None:
    """
    Raise ImageConversionError with the reason if these Image fields cannot make an image.

    Cheap (no pixel is touched), so a node can refuse a bad frame where it arrives, before it
    takes the place of a good one in a newest-frame queue.
    """
    if encoding not in _ENCODINGS:
        raise ImageConversionError(
            f"unsupported encoding {encoding!r}; supported: {', '.join(SUPPORTED_ENCODINGS)}")
    channels, dtype, _ = _ENCODINGS[encoding]
    if height <= 0 or width <= 0:
        raise ImageConversionError(f"zero-size image ({width}x{height})")
    itemsize = np.dtype(dtype).itemsize
    row_bytes = width * channels * itemsize
    if step < row_bytes:
        raise ImageConversionError(
            f"step {step} is smaller than one row of {width} px x {channels} ch x "
            f"{itemsize} B = {row_bytes} B")
    if data_length != step * height:
        raise ImageConversionError(
            f"data length {data_length} B does not match step {step} x height {height} "
            f"= {step * height} B")


def is_compressed(msg) -> bool:
    """Return whether ``msg`` is a sensor_msgs/CompressedImage (or look-alike): it has a ``format`` (Image has none)."""
    return hasattr(msg, "format")


def check_image(msg) -> None:
    """Check a sensor_msgs/Image as :func:`check_image_fields` does, a CompressedImage by its container's header."""
    if is_compressed(msg):
        from cadenet_common.compressed_image import check_compressed

        check_compressed(msg.data)
        return
    check_image_fields(msg.encoding, int(msg.height), int(msg.width), int(msg.step), len(msg.data))


def image_fields_to_array(encoding: str, height: int, width: int, step: int, data,
                          is_bigendian: int = 0) -> np.ndarray:
    """Return the pixel array of an Image message, shape (H, W) or (H, W, C), no copy if possible."""
    buffer = np.frombuffer(memoryview(data), dtype=np.uint8)
    check_image_fields(encoding, height, width, step, buffer.size)
    channels, dtype, _ = _ENCODINGS[encoding]
    itemsize = np.dtype(dtype).itemsize
    rows = buffer.reshape(height, step)[:, :width * channels * itemsize]
    byte_order = ">" if is_bigendian else "<"
    pixels = rows.view(np.dtype(dtype).newbyteorder(byte_order) if itemsize > 1 else dtype)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return pixels.reshape(shape)


def image_to_bgr8(msg) -> np.ndarray:
    """Return a contiguous uint8 BGR array (H, W, 3) from a sensor_msgs/Image or CompressedImage (or look-alike)."""
    if is_compressed(msg):
        from cadenet_common.compressed_image import decode_compressed  # imports this module

        return decode_compressed(msg.data, getattr(msg, "info", None))
    encoding = msg.encoding
    pixels = image_fields_to_array(encoding, int(msg.height), int(msg.width), int(msg.step),
                                   msg.data, int(getattr(msg, "is_bigendian", 0)))
    _, dtype, conversion = _ENCODINGS[encoding]
    if dtype == np.uint16:
        # 16-bit mono (thermal, depth-like cameras): stretch to 8 bits for the detector.
        pixels = (pixels.astype(np.float32) * (255.0 / 65535.0)).astype(np.uint8)
    if conversion is None:
        return np.ascontiguousarray(pixels)
    return cv2.cvtColor(np.ascontiguousarray(pixels), conversion)


def bgr8_to_image_fields(image: np.ndarray) -> dict:
    """Fields of a bgr8 (or mono8 for 2-D input) sensor_msgs/Image for a uint8 array."""
    image = np.ascontiguousarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ImageConversionError(f"need a uint8 HxW or HxWx3 array, got {image.dtype} {image.shape}")
    if image.ndim == 3 and image.shape[2] != 3:
        raise ImageConversionError(f"need 3 channels, got {image.shape[2]}")
    height, width = image.shape[:2]
    channels = 1 if image.ndim == 2 else 3
    return {
        "encoding": "mono8" if channels == 1 else "bgr8",
        "height": height,
        "width": width,
        "step": width * channels,
        "is_bigendian": 0,
        "data": image.tobytes(),
    }
