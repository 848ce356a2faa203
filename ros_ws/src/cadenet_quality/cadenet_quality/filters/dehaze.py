"""
Fog branch.

Dark channel prior dehazing (He et al., CVPR 2009 / TPAMI 2011) as the paper parameterises it, plus a guided-filter
refinement of the transmission (He et al., TPAMI 2013) and the paper's proposed night brightness gate, each switchable
so its effect can be measured.

Model: I = J T + A (1 - T). With the dark channel of I / A over a ``patch_size`` window,
T = 1 - alpha dark(I / A), alpha = alpha_base + alpha_gain s = 0.5 + 0.4 s (paper), A the mean
colour of the top ``top_fraction`` (0.1 %) pixels by dark channel, T clamped to [t_min, t_max]
= [0.1, 1], J = (I - A) / T + A, then CLAHE (clip 2.0) on the lightness.

Speed: T and A are smooth, so they are estimated on a copy at most ``work_width`` px wide (the
patch and the guided-filter radius scale with it, both given in input pixels). The guided
filter runs there too and its linear coefficients are upsampled and applied to the
full-resolution grey guide (the "fast guided filter", He and Sun 2015), so T follows the
full-resolution edges without a full-resolution filter. Only J is computed per full pixel.

Brightness gate: the paper's DCP failure is night fog, where lamps win the top-0.1 % vote for
A and J = (I - A)/T + A pushes the dark scene darker still. With ``brightness_gate`` on, a frame
whose mean LAB L (0-255) is below ``night_l_mean`` gets CLAHE (``post_clahe_clip``) instead of
DCP. The threshold 80 was read off the 300 DAWN fog frames (mean L measured as here, median
151): the 12 below 80 are all night or dusk scenes with lamps (haze-104 53, -007, -010, -103,
-057, -050, -101, -016, -026, -049, -099, foggy-073 79). Between 80 and 100 night frames
(haze-036, -022, -072, 89-93) mix with dark daytime fog (foggy-077, mist-190, haze-011,
foggy-099, foggy-062), which DCP helps, so a higher threshold trades one for the other (on
YOLO11n, gating at 100 instead of 80 changed fog F1 by +0.001). This copy's foggy-060, the
paper's failure example, is a dense *daytime* fog frame (mean L 153): no brightness gate
catches it.
"""
from __future__ import annotations

import cv2
import numpy as np

from cadenet_common.image_statistics import atmospheric_light, dark_channel  # noqa: F401 (part of this module's API)

from .base import (check_bgr, check_severity, downscaled, Enhancement, lab_lightness_mean, odd_size, pad_tiny_frames,
                   resolve_parameters, StageTimer, workspace)
from .luminance import process_lightness

DEHAZE_DEFAULTS: dict[str, float] = {
    "alpha_base": 0.5,          # alpha = alpha_base + alpha_gain * s (paper)
    "alpha_gain": 0.4,
    "patch_size": 15,           # dark-channel window, input px (paper: 15x15)
    "top_fraction": 0.001,      # A = mean of the top 0.1 % pixels by dark channel (paper)
    "t_min": 0.1,               # T clamped to [t_min, t_max] (paper)
    "t_max": 1.0,
    "post_clahe_clip": 2.0,     # post-DCP CLAHE on L (paper); also the gate's CLAHE
    "tile_grid": 8,
    "guided_filter": 1,         # 1: refine T with the guided filter (He et al. 2013)
    "guided_radius": 40,        # guided-filter window radius, input px
    "guided_eps": 1e-3,         # guided-filter regulariser (guide in [0, 1])
    "brightness_gate": 1,       # 1: night frames (mean L < night_l_mean) get CLAHE instead of DCP
    "night_l_mean": 80.0,       # theta_night, mean LAB L on 0-255 (see module doc)
    "work_width": 320,          # T and A are estimated at most this wide, px
    "lab_exact": 0,             # post-CLAHE on exact LAB L (1) or luma (0), see luminance.py
    "clahe_work_scale": 0.5,
}
DEHAZE_RANGES = {"alpha_base": (0.0, 1.0), "alpha_gain": (-1.0, 1.0), "alpha": (0.0, 1.0),
                 "patch_size": (1, 255), "top_fraction": (1e-6, 1.0), "t_min": (1e-3, 1.0),
                 "t_max": (1e-3, 1.0), "post_clahe_clip": (0.0, 40.0), "tile_grid": (1, 64),
                 "guided_filter": (0, 1), "guided_radius": (1, 1000), "guided_eps": (1e-8, 10.0),
                 "brightness_gate": (0, 1), "night_l_mean": (0.0, 255.0), "work_width": (8, 100000),
                 "lab_exact": (0, 1), "clahe_work_scale": (0.05, 1.0)}


def _box(image: np.ndarray, radius: int) -> np.ndarray:
    return cv2.boxFilter(image, -1, (2 * radius + 1, 2 * radius + 1), borderType=cv2.BORDER_REFLECT)


def guided_filter_coefficients(guide: np.ndarray, source: np.ndarray, radius: int,
                               eps: float) -> tuple[np.ndarray, np.ndarray]:
    """
    He et al.'s guided filter with a grey guide.

    The window-averaged linear coefficients (a, b) such that ``a * guide + b`` is the filtered ``source``. float32 in
    and out.
    """
    mean_guide = _box(guide, radius)
    mean_source = _box(source, radius)
    covariance = _box(guide * source, radius) - mean_guide * mean_source
    variance = _box(guide * guide, radius) - mean_guide * mean_guide
    a = covariance / (variance + np.float32(eps))
    b = mean_source - a * mean_guide
    return _box(a, radius), _box(b, radius)


def recover_radiance(bgr: np.ndarray, transmission: np.ndarray, light: np.ndarray) -> np.ndarray:
    """
    J = (I - A) / T + A, rounded and saturated to uint8 by OpenCV.

    Channel by channel into reused buffers: OpenCV's single-channel float arithmetic is ~3x faster here than numpy's
    3-channel broadcasting.
    """
    shape = bgr.shape[:2]
    difference = workspace("recover_difference", shape)
    channels = []
    for index, a in enumerate(light.tolist()):
        channel = cv2.extractChannel(bgr, index, dst=workspace("recover_channel", shape, np.uint8))
        cv2.subtract(channel, a, dst=difference, dtype=cv2.CV_32F)
        cv2.divide(difference, transmission, dst=difference)
        channels.append(cv2.add(difference, a, dst=workspace(f"recover_out{index}", shape, np.uint8),
                                dtype=cv2.CV_8U))
    return cv2.merge(channels)


def _resolve(params) -> dict[str, float]:
    return resolve_parameters("dark_channel_dehaze", DEHAZE_DEFAULTS, params, ("alpha",), DEHAZE_RANGES)


def _alpha(p: dict[str, float], severity: float) -> dict[str, float]:
    p.setdefault("alpha", min(1.0, max(0.0, p["alpha_base"] + p["alpha_gain"] * severity)))
    if p["t_min"] > p["t_max"]:
        raise ValueError(f"dark_channel_dehaze: t_min={p['t_min']:g} > t_max={p['t_max']:g}")
    return p


def estimate_transmission(bgr: np.ndarray, small: np.ndarray, scale: float, p: dict[str, float],
                          timer: StageTimer | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Estimate the transmission: (full-resolution T clamped to [t_min, t_max], A, the working-scale T).

    From ``small`` = ``bgr`` downscaled by ``scale``; ``p`` as resolved, with ``alpha``. The
    full-resolution T is a per-thread workspace buffer: copy it to keep it.
    """
    timer = timer or StageTimer()
    height, width = bgr.shape[:2]
    patch = odd_size(p["patch_size"] * scale)
    light = atmospheric_light(small, dark_channel(small, patch), p["top_fraction"])
    timer.lap("atmospheric_light")
    normalised = small.astype(np.float32) * (1.0 / light)
    transmission = 1.0 - np.float32(p["alpha"]) * dark_channel(normalised, patch)
    timer.lap("transmission")
    full = (height, width)
    if p["guided_filter"]:
        grey_small = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY).astype(np.float32) * np.float32(1 / 255)
        radius = max(1, int(round(p["guided_radius"] * scale)))
        a, b = guided_filter_coefficients(grey_small, transmission, radius, p["guided_eps"])
        # T = a * grey + b at full resolution, a and b upsampled (the fast guided filter)
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY, dst=workspace("grey", full, np.uint8))
        a_full = cv2.resize(a * np.float32(1 / 255), (width, height), dst=workspace("guided_a", full),
                            interpolation=cv2.INTER_LINEAR)
        refined = cv2.resize(b, (width, height), dst=workspace("transmission", full),
                             interpolation=cv2.INTER_LINEAR)
        cv2.multiply(a_full, grey, dst=a_full, dtype=cv2.CV_32F)
        cv2.add(refined, a_full, dst=refined)
    else:
        refined = cv2.resize(transmission, (width, height), dst=workspace("transmission", full),
                             interpolation=cv2.INTER_LINEAR)
    np.clip(refined, p["t_min"], p["t_max"], out=refined)
    timer.lap("guided_filter" if p["guided_filter"] else "upsample")
    return refined, light, transmission


def transmission_map(bgr: np.ndarray, severity: float = 0.5, **params) -> np.ndarray:
    """
    Return the full-resolution float32 transmission T that ``dark_channel_dehaze`` would use.

    The brightness gate aside; for diagnostics and tests.
    """
    bgr = check_bgr(bgr)
    p = _alpha(_resolve(params), check_severity(severity))
    small, scale = downscaled(bgr, p["work_width"])
    return estimate_transmission(bgr, small, scale, p)[0].copy()


@pad_tiny_frames
def dark_channel_dehaze(bgr: np.ndarray, severity: float = 0.5, **params) -> Enhancement:
    """
    Fog branch (see the module doc).

    Severity sets alpha = alpha_base + alpha_gain s, the haze fraction removed; the resolved value is reported (and may
    be given) as ``alpha``.
    """
    timer = StageTimer()
    bgr = check_bgr(bgr)
    s = check_severity(severity)
    p = _alpha(_resolve(params), s)
    lab_exact, tile_grid = bool(p["lab_exact"]), int(p["tile_grid"])
    info = {"severity": s, "gate_taken": 0.0}

    small, scale = downscaled(bgr, p["work_width"])
    info["l_mean"] = lab_lightness_mean(small)
    timer.lap("gate_check")
    if p["brightness_gate"] and info["l_mean"] < p["night_l_mean"]:
        info["gate_taken"] = 1.0
        out = process_lightness(bgr, p["post_clahe_clip"], tile_grid, lab_exact, p["clahe_work_scale"])
        timer.lap("clahe")
        return Enhancement(out, "dark_channel_dehaze", p, info, timer.times)

    transmission, light, raw = estimate_transmission(bgr, small, scale, p, timer)
    dehazed = recover_radiance(bgr, transmission, light)
    timer.lap("recover")
    out = process_lightness(dehazed, p["post_clahe_clip"], tile_grid, lab_exact, p["clahe_work_scale"])
    timer.lap("post_clahe")
    info.update({"atmospheric_light_mean": float(light.mean()), "atmospheric_light_b": float(light[0]),
                 "atmospheric_light_g": float(light[1]), "atmospheric_light_r": float(light[2]),
                 "transmission_mean": float(raw.mean())})
    return Enhancement(out, "dark_channel_dehaze", p, info, timer.times)
