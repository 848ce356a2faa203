"""
Lightness-only operations (gamma, CLAHE, bilateral) and the sand/snow CLAHE branch.

The paper applies CLAHE to the LAB L channel so that hue is untouched. The exact LAB round
trip costs ~9 ms at 1280x720 on one core (cube roots both ways), more than the whole CLAHE
budget, so by default (``lab_exact=0``) the lightness channel is the luma Y of YCrCb
(0.299 R + 0.587 G + 0.114 B): changing Y with Cr/Cb kept adds the same offset to B, G and R,
which, like LAB with a/b kept, leaves the chroma alone. On DAWN snow/sand frames the result is
~40 dB PSNR from the exact LAB version. ``lab_exact=1`` gives the paper's LAB round trip.

``clahe_work_scale`` < 1 computes CLAHE on a downscaled L and adds the upsampled change to the
full-resolution L: the tone curve is applied to the base layer while the finest (1-2 px)
detail passes with gain 1 (~36 dB from full-resolution CLAHE, about half the time).
"""
from __future__ import annotations

import threading

import cv2
import numpy as np

from cadenet_common.bounded_cache import ByteBoundedCache

from .base import check_bgr, check_severity, Enhancement, pad_tiny_frames, resolve_parameters, StageTimer

_local = threading.local()  # CLAHE objects keep internal buffers: one cache per thread


def _clahe(clip: float, tile_grid: int):
    # recommended parameters are continuous: keep the 32 most recent settings (each a few kB)
    cache = getattr(_local, "clahe", None)
    if cache is None:
        cache = _local.clahe = ByteBoundedCache(32, size_of=lambda _: 1)
    key = (float(clip), int(tile_grid))
    clahe = cache.get(key)
    if clahe is None:
        clahe = cv2.createCLAHE(clipLimit=key[0], tileGridSize=(key[1], key[1]))
        cache.put(key, clahe)
    return clahe


def clahe_channel(channel: np.ndarray, clip: float, tile_grid: int = 8, work_scale: float = 1.0) -> np.ndarray:
    """CLAHE of one uint8 channel; with ``work_scale`` < 1, on a downscaled base layer (see module doc)."""
    clahe = _clahe(clip, tile_grid)
    height, width = channel.shape
    small_size = (int(round(width * work_scale)), int(round(height * work_scale)))
    # small tiles hit CLAHE's clip floor (1 count per bin) and would ignore the clip; small
    # frames are cheap at full resolution anyway
    if work_scale >= 1.0 or min(small_size) < 16 * tile_grid:
        return clahe.apply(channel)
    small = cv2.resize(channel, small_size, interpolation=cv2.INTER_AREA)
    change = cv2.subtract(clahe.apply(small), small, dtype=cv2.CV_16S)
    change = cv2.resize(change, (width, height), interpolation=cv2.INTER_LINEAR)
    return cv2.add(channel, change, dtype=cv2.CV_8U)


def gamma_lut(gamma: float) -> np.ndarray:
    """256-entry uint8 LUT of ``255 (v / 255) ** (1 / gamma)``: gamma > 1 brightens."""
    levels = np.arange(256, dtype=np.float32) / 255.0
    return np.clip(np.round(255.0 * levels ** (1.0 / gamma)), 0, 255).astype(np.uint8)


def process_lightness(bgr: np.ndarray, clip: float, tile_grid: int = 8, lab_exact: bool = False,
                      work_scale: float = 1.0, lut: np.ndarray | None = None, bilateral_d: int = 0,
                      sigma_color: float = 30.0, sigma_space: float = 5.0) -> np.ndarray:
    """
    On the lightness channel only, in this order.

    ``lut`` (e.g. gamma), CLAHE at ``clip`` (skipped if ``clip`` <= 0), bilateral smoothing of diameter ``bilateral_d``
    (skipped if 0). Returns a new uint8 BGR image; chroma is kept (see the module doc for ``lab_exact``).
    """
    forward, backward = ((cv2.COLOR_BGR2LAB, cv2.COLOR_LAB2BGR) if lab_exact
                         else (cv2.COLOR_BGR2YCrCb, cv2.COLOR_YCrCb2BGR))
    converted = cv2.cvtColor(bgr, forward)
    lightness = cv2.extractChannel(converted, 0)
    if lut is not None:
        lightness = cv2.LUT(lightness, lut)
    if clip > 0:
        lightness = clahe_channel(lightness, clip, tile_grid, work_scale)
    if bilateral_d > 0:
        lightness = cv2.bilateralFilter(lightness, int(bilateral_d), sigma_color, sigma_space)
    cv2.insertChannel(lightness, converted, 0)
    return cv2.cvtColor(converted, backward)


CLAHE_DEFAULTS: dict[str, float] = {
    "clahe_clip": 2.0,          # paper: CLAHE clip 2.0 on L for sand and snow
    "clahe_clip_gain": 0.0,     # clip_limit = clahe_clip + clahe_clip_gain * s (0: the paper's fixed clip)
    "tile_grid": 8,             # tiles per side (8x8, paper)
    "lab_exact": 0,             # 1: exact LAB L round trip (paper); 0: luma Y, ~2.5x faster
    "clahe_work_scale": 0.5,    # < 1: CLAHE on a downscaled base layer (fast path)
}
CLAHE_RANGES = {"clahe_clip": (0.0, 40.0), "clahe_clip_gain": (-10.0, 10.0), "tile_grid": (1, 64),
                "lab_exact": (0, 1), "clahe_work_scale": (0.05, 1.0)}


@pad_tiny_frames
def clahe_lab(bgr: np.ndarray, severity: float = 0.5, **params) -> Enhancement:
    """
    Sand/snow branch: CLAHE on the lightness channel, clip ``clahe_clip`` (+ ``clahe_clip_gain`` s).

    Severity scales the clip limit only if ``clahe_clip_gain`` != 0 (default 0, the paper's
    fixed 2.0); the resolved value is reported as ``clip_limit``.
    """
    timer = StageTimer()
    bgr = check_bgr(bgr)
    s = check_severity(severity)
    p = resolve_parameters("clahe_lab", CLAHE_DEFAULTS, params, ("clip_limit",), CLAHE_RANGES)
    p.setdefault("clip_limit", max(0.0, p["clahe_clip"] + p["clahe_clip_gain"] * s))
    out = process_lightness(bgr, p["clip_limit"], int(p["tile_grid"]), bool(p["lab_exact"]),
                            p["clahe_work_scale"])
    timer.lap("clahe")
    return Enhancement(out, "clahe_lab", p, {"severity": s}, timer.times)


@pad_tiny_frames
def identity(bgr: np.ndarray, severity: float = 0.0, **params) -> Enhancement:
    """Clear weather: a copy of the input, unchanged."""
    timer = StageTimer()
    bgr = check_bgr(bgr)
    s = check_severity(severity)
    p = resolve_parameters("identity", {}, params)
    out = bgr.copy()
    timer.lap("copy")
    return Enhancement(out, "identity", p, {"severity": s}, timer.times)
