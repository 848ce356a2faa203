"""
What every CAPE filter shares: the result type, parameter resolution, input checks, timing.

ROS-free: numpy and OpenCV only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import functools
import math
import threading
import time
from typing import Callable, Mapping

import cv2
import numpy as np

from cadenet_common.bounded_cache import ByteBoundedCache


@dataclass
class Enhancement:
    """The result of one CAPE call."""

    image: np.ndarray                # uint8 BGR, same shape as the input; never the input array itself
    filter_name: str                 # e.g. "dark_channel_dehaze"
    parameters: dict[str, float]     # effective numeric parameters (severity-resolved), for the SED
    info: dict[str, float] = field(default_factory=dict)         # diagnostics
    stage_times: dict[str, float] = field(default_factory=dict)  # s per internal stage


@dataclass
class FilterSpec:
    """A registered CAPE branch: ``fn(bgr, severity, **params) -> Enhancement``."""

    fn: Callable[..., Enhancement]
    default_params: dict[str, float]
    description: str = ""
    # name -> (low, high), inclusive; parameters not listed are unchecked
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)


def check_bgr(bgr) -> np.ndarray:
    """Return the input as a C-contiguous uint8 HxWx3 array; ValueError naming what is wrong otherwise."""
    if not isinstance(bgr, np.ndarray):
        raise ValueError(f"expected a numpy uint8 BGR image, got {type(bgr).__name__}")
    if bgr.dtype != np.uint8:
        raise ValueError(f"expected a uint8 BGR image, got dtype {bgr.dtype}")
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 BGR image, got shape {bgr.shape}")
    if bgr.shape[0] == 0 or bgr.shape[1] == 0:
        raise ValueError(f"empty image of shape {bgr.shape}")
    return np.ascontiguousarray(bgr)


def finite_number(value, what: str) -> float:
    """``value`` as a float; ValueError saying ``what`` it is if it is not a finite number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what}={value!r} is not a number") from None
    if not math.isfinite(number):
        raise ValueError(f"{what}={value!r} is not finite")
    return number


def check_severity(severity) -> float:
    """Severity clamped to [0, 1]; ValueError if it is not a finite number."""
    return min(1.0, max(0.0, finite_number(severity, "severity")))


MIN_SIDE = 16  # px; smaller frames are padded for the filters (see pad_tiny_frames)


def pad_tiny_frames(fn: Callable[..., Enhancement]) -> Callable[..., Enhancement]:
    """
    Run ``fn`` on a frame padded (replicated edges) to at least ``MIN_SIDE`` px a side and crop its result back.

    OpenCV's Python binding reads an n x 1 array with n <= 4 as a Scalar, and CLAHE, median blur and inpainting want a
    few pixels to work with; padding keeps every filter correct down to 1 x 1 without special cases inside them.
    """

    @functools.wraps(fn)
    def wrapper(bgr, *args, **params):
        bgr = check_bgr(bgr)
        height, width = bgr.shape[:2]
        if height >= MIN_SIDE and width >= MIN_SIDE:
            return fn(bgr, *args, **params)
        pad_y, pad_x = max(0, MIN_SIDE - height), max(0, MIN_SIDE - width)
        padded = cv2.copyMakeBorder(bgr, pad_y // 2, pad_y - pad_y // 2, pad_x // 2, pad_x - pad_x // 2,
                                    cv2.BORDER_REPLICATE)
        result = fn(padded, *args, **params)
        result.image = np.ascontiguousarray(result.image[pad_y // 2:pad_y // 2 + height,
                                                         pad_x // 2:pad_x // 2 + width])
        return result

    return wrapper


def resolve_parameters(filter_name: str, defaults: Mapping[str, float], overrides: Mapping,
                       derived: tuple[str, ...] = (),
                       ranges: Mapping[str, tuple[float, float]] | None = None) -> dict[str, float]:
    """
    ``defaults`` updated by ``overrides``, every value a float (switches 0/1).

    ``derived`` names the severity-resolved values (e.g. ``alpha``) a filter reports; they may
    be given too, and then fix that value whatever the severity (so an ``Enhancement.parameters``
    dict fed back as ``params`` reproduces the call). Unknown names, non-numbers, non-finite
    values and values outside ``ranges`` raise ValueError naming the parameter.
    """
    unknown = sorted(set(overrides) - set(defaults) - set(derived))
    if unknown:
        raise ValueError(f"{filter_name}: unknown parameter(s) {unknown}; "
                         f"known: {sorted(set(defaults) | set(derived))}")
    values: dict[str, float] = {}
    for name, raw in {**defaults, **overrides}.items():
        value = finite_number(raw, f"{filter_name}: parameter {name}")
        if ranges and name in ranges and not ranges[name][0] <= value <= ranges[name][1]:
            raise ValueError(f"{filter_name}: parameter {name}={value:g} outside "
                             f"[{ranges[name][0]:g}, {ranges[name][1]:g}]")
        values[name] = value
    return values


def odd_size(length: float) -> int:
    """Return the nearest odd kernel size >= 1 to ``length`` pixels."""
    size = max(1, int(round(length)))
    return size if size % 2 else size + 1


def downscaled(image: np.ndarray, max_width: float) -> tuple[np.ndarray, float]:
    """
    ``image`` area-averaged down to at most ``max_width`` columns (aspect kept), and the scale used (<= 1).

    Halves first: OpenCV's exact 2x area path is ~4x cheaper than one large-factor area resize.
    """
    height, width = image.shape[:2]
    scale = min(1.0, float(max_width) / width)
    if scale >= 1.0:
        return image, 1.0
    target = (max(1, int(round(width * scale))), max(1, int(round(height * scale))))
    small = image
    while small.shape[1] // 2 >= target[0] and small.shape[0] // 2 >= target[1]:
        small = cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2), interpolation=cv2.INTER_AREA)
    if (small.shape[1], small.shape[0]) != target:
        small = cv2.resize(small, target, interpolation=cv2.INTER_AREA)
    return small, scale


def lab_lightness_mean(bgr: np.ndarray) -> float:
    """Mean of the LAB L channel (OpenCV 8-bit scale, 0-255), measured on a small copy (cheap)."""
    small, _ = downscaled(bgr, 160)
    return float(cv2.cvtColor(small, cv2.COLOR_BGR2LAB)[:, :, 0].mean())


_workspace = threading.local()
WORKSPACE_BYTES = 128 << 20  # per thread: a 1280x720 DCP needs ~25 MB; buffers of huge frames are not kept


def workspace(tag: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
    """
    Return a reusable per-thread scratch array (contents undefined) for full-frame temporaries.

    Fresh multi-MB arrays each frame cost more than the arithmetic on them: glibc returns freed
    large blocks to the kernel, and every new page then faults (~4000 faults per 1280x720 DCP
    call). One buffer per tag (the latest shape) per thread, at most ``WORKSPACE_BYTES`` together
    (least recently used evicted), so one huge frame does not pin its buffers; never return one to
    a caller.
    """
    buffers = getattr(_workspace, "buffers", None)
    if buffers is None:
        buffers = _workspace.buffers = ByteBoundedCache(WORKSPACE_BYTES)
    array = buffers.get(tag)
    if array is None or array.shape != tuple(shape) or array.dtype != np.dtype(dtype):
        array = np.empty(shape, dtype)
        buffers.put(tag, array)
    return array


class StageTimer:
    """Accumulates wall-clock seconds per named stage: call ``lap(name)`` after each stage."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + (now - self._last)
        self._last = now
