"""
Rain branch: the paper's 5-stage morphological derain.

1. Streak mask: grey minus its ``median_ksize`` median (bright thin structures), thresholded at
   ``streak_threshold`` grey levels and opened with a 1-wide, ``kernel_length`` (7) tall
   vertical kernel, so only streak-shaped (vertical, >= 7 px) responses survive. The rain
   fraction rho is the mask's share of the pixels.
2. rain_low < rho < rain_high (0.001 < rho < 0.30): TELEA inpainting of the (slightly widened)
   mask; rho >= rain_high (heavy rain): blend with the colour median, weight ``blend_weight``,
   instead (a mask that large inpaints into smears); rho <= rain_low: nothing.
3. Conditional gamma: if the mean LAB L mu_L < gamma_target (130), gamma =
   clamp(130 / max(mu_L, 30), 1.05, 1.40) brightens L (``255 (v/255)^(1/gamma)``, a LUT).
4. CLAHE on L, clip 1.5.  5. Bilateral smoothing, d = 5 (on L by default, see below).

Severity s scales continuously: the streak threshold falls from ``streak_threshold_base`` (s = 0)
to ``streak_threshold_base - streak_threshold_gain`` (s = 1), so heavier rain masks fainter
streaks, and the heavy-rain blend weight is ``blend_base + blend_gain s``. Both resolved values
are reported (and may be given) as ``streak_threshold`` and ``blend_weight``.

Speed: TELEA costs ~1 us per masked pixel, growing with the radius, plus a pass over the
image (a 1 %-streak 1280x720 frame: 16 ms at full resolution, radius 1), so it runs on a copy
scaled by ``inpaint_scale`` (0.5: ~6 ms) and only the masked full-resolution pixels (widened by
``mask_dilation`` for the streaks' soft edges) take the upsampled inpainted values;
``inpaint_scale=1`` inpaints at full resolution. Stages 3-5 share one lightness round trip
(see luminance.py); ``bilateral_on_luma=0`` smooths all three BGR channels instead (~2x the
time of the luma-only bilateral).
"""
from __future__ import annotations

import cv2
import numpy as np

from .base import (check_bgr, check_severity, downscaled, Enhancement, lab_lightness_mean, odd_size, pad_tiny_frames,
                   resolve_parameters, StageTimer)
from .luminance import gamma_lut, process_lightness

DERAIN_DEFAULTS: dict[str, float] = {
    "median_ksize": 5,              # median of the median-difference streak detector
    "streak_threshold_base": 20.0,  # grey levels above the median that count as streak, at s = 0
    "streak_threshold_gain": 10.0,  # ... minus this much at s = 1
    "kernel_length": 7,             # vertical opening kernel 1 x 7 (paper)
    "rain_low": 0.001,              # inpaint for rain_low < rho < rain_high (paper)
    "rain_high": 0.30,              # median blend for rho >= rain_high (paper)
    "mask_dilation": 1,             # px the streak mask is widened sideways before inpainting (halo)
    "inpaint_radius": 1,            # TELEA radius, px at the inpainting scale (2 px at full resolution)
    "inpaint_scale": 0.5,           # inpaint on a copy this much smaller (1: full resolution)
    "blend_base": 0.5,              # heavy-rain median blend weight = blend_base + blend_gain * s
    "blend_gain": 0.3,
    "gamma_target": 130.0,          # gamma = clamp(130 / max(mu_L, 30), 1.05, 1.40) if mu_L < 130 (paper)
    "gamma_l_floor": 30.0,
    "gamma_min": 1.05,
    "gamma_max": 1.40,
    "clahe_clip": 1.5,              # stage 4 CLAHE on L (paper)
    "tile_grid": 8,
    "bilateral_d": 5,               # stage 5 bilateral diameter (paper)
    "bilateral_sigma_color": 30.0,
    "bilateral_sigma_space": 5.0,
    "bilateral_on_luma": 1,         # 1: smooth L only (fast); 0: smooth B, G and R
    "lab_exact": 0,                 # see luminance.py
    "clahe_work_scale": 1.0,        # full-resolution CLAHE: it fits the budget here
}
DERAIN_RANGES = {"median_ksize": (3, 255), "streak_threshold_base": (0.0, 255.0),
                 "streak_threshold_gain": (-255.0, 255.0), "streak_threshold": (0.0, 255.0),
                 "kernel_length": (1, 255), "rain_low": (0.0, 1.0), "rain_high": (0.0, 1.0),
                 "mask_dilation": (0, 50), "inpaint_radius": (1, 50), "inpaint_scale": (0.05, 1.0),
                 "blend_base": (0.0, 1.0), "blend_gain": (-1.0, 1.0), "blend_weight": (0.0, 1.0),
                 "gamma_target": (0.0, 255.0), "gamma_l_floor": (1.0, 255.0), "gamma_min": (0.1, 10.0),
                 "gamma_max": (0.1, 10.0), "clahe_clip": (0.0, 40.0), "tile_grid": (1, 64),
                 "bilateral_d": (0, 31), "bilateral_sigma_color": (0.0, 1000.0),
                 "bilateral_sigma_space": (0.0, 1000.0), "bilateral_on_luma": (0, 1), "lab_exact": (0, 1),
                 "clahe_work_scale": (0.05, 1.0)}


def streak_mask(grey: np.ndarray, threshold: float, median_ksize: int = 5, kernel_length: int = 7) -> np.ndarray:
    """uint8 0/255 mask of bright, vertical, >= ``kernel_length`` px tall thin structures."""
    residual = cv2.subtract(grey, cv2.medianBlur(grey, median_ksize))  # saturates: bright only
    _, mask = cv2.threshold(residual, threshold, 255, cv2.THRESH_BINARY)
    vertical = cv2.getStructuringElement(cv2.MORPH_RECT, (1, kernel_length))
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, vertical)


def inpaint_streaks(bgr: np.ndarray, mask: np.ndarray, fill_mask: np.ndarray, radius: int,
                    scale: float) -> np.ndarray:
    """
    TELEA inpainting of the streaks.

    Below full scale, on a smaller copy (inpainting the cells ``mask`` touches) whose upsampled result replaces the
    ``fill_mask`` pixels (``mask`` widened for the halo) at full resolution. Both masks 0/255 uint8.
    """
    if scale >= 1.0:
        return cv2.inpaint(bgr, fill_mask, radius, cv2.INPAINT_TELEA)
    height, width = mask.shape
    small, _ = downscaled(bgr, width * scale)
    # any streak in a cell marks the cell: the small copy's value there is contaminated
    small_mask = cv2.resize(mask, (small.shape[1], small.shape[0]), interpolation=cv2.INTER_AREA)
    _, small_mask = cv2.threshold(small_mask, 0, 255, cv2.THRESH_BINARY)
    filled = cv2.resize(cv2.inpaint(small, small_mask, radius, cv2.INPAINT_TELEA), (width, height),
                        interpolation=cv2.INTER_LINEAR)
    return cv2.copyTo(filled, fill_mask, bgr.copy())


@pad_tiny_frames
def morphological_derain(bgr: np.ndarray, severity: float = 0.5, **params) -> Enhancement:
    """Rain branch (see the module doc for the stages and what severity scales)."""
    timer = StageTimer()
    bgr = check_bgr(bgr)
    s = check_severity(severity)
    p = resolve_parameters("morphological_derain", DERAIN_DEFAULTS, params,
                           ("streak_threshold", "blend_weight"), DERAIN_RANGES)
    p.setdefault("streak_threshold", max(0.0, p["streak_threshold_base"] - p["streak_threshold_gain"] * s))
    p.setdefault("blend_weight", min(1.0, max(0.0, p["blend_base"] + p["blend_gain"] * s)))
    median_ksize = odd_size(p["median_ksize"])

    mask = streak_mask(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), p["streak_threshold"], median_ksize,
                       int(p["kernel_length"]))
    rain_fraction = cv2.countNonZero(mask) / mask.size
    timer.lap("streak_mask")
    branch = 0.0
    if p["rain_low"] < rain_fraction < p["rain_high"]:
        branch = 1.0
        fill_mask = mask
        if p["mask_dilation"] > 0:
            width = 2 * int(p["mask_dilation"]) + 1
            fill_mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_RECT, (width, 1)))
        cleaned = inpaint_streaks(bgr, mask, fill_mask, int(p["inpaint_radius"]), p["inpaint_scale"])
        timer.lap("inpaint")
    elif rain_fraction >= p["rain_high"]:
        branch = 2.0
        cleaned = cv2.addWeighted(bgr, 1.0 - p["blend_weight"], cv2.medianBlur(bgr, median_ksize),
                                  p["blend_weight"], 0.0)
        timer.lap("median_blend")
    else:
        cleaned = bgr

    l_mean = lab_lightness_mean(cleaned)
    gamma = 1.0
    if l_mean < p["gamma_target"]:
        gamma = min(p["gamma_max"], max(p["gamma_min"], p["gamma_target"] / max(l_mean, p["gamma_l_floor"])))
    on_luma = bool(p["bilateral_on_luma"])
    bilateral_d = int(p["bilateral_d"])
    out = process_lightness(cleaned, p["clahe_clip"], int(p["tile_grid"]), bool(p["lab_exact"]),
                            p["clahe_work_scale"], gamma_lut(gamma) if gamma != 1.0 else None,
                            bilateral_d if on_luma else 0, p["bilateral_sigma_color"], p["bilateral_sigma_space"])
    if bilateral_d > 0 and not on_luma:
        out = cv2.bilateralFilter(out, bilateral_d, p["bilateral_sigma_color"], p["bilateral_sigma_space"])
    timer.lap("gamma_clahe_bilateral")
    info = {"severity": s, "rain_fraction": float(rain_fraction), "streak_branch": branch,
            "l_mean": l_mean, "gamma": float(gamma), "gamma_applied": float(gamma != 1.0)}
    return Enhancement(out, "morphological_derain", p, info, timer.times)
