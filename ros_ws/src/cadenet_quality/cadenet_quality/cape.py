"""
CAPE, the paper's Condition-Adaptive Parameterised Enhancement (module 3).

One training-free, severity-continuous filter per weather condition, each branch replaceable through a registry.

ROS-free: uint8 BGR numpy in, :class:`Enhancement` (uint8 BGR of the same shape) out.

Branches (defaults are the paper's constants, see each module's doc for details and speed):
- rain  -> ``morphological_derain`` (filters/derain.py): streak mask, TELEA / median blend,
  conditional gamma, CLAHE 1.5 on L, bilateral d=5;
- fog   -> ``dark_channel_dehaze`` (filters/dehaze.py): DCP with alpha = 0.5 + 0.4 s, 15x15 patch,
  top-0.1 % A, T in [0.1, 1], CLAHE 2.0; plus guided-filter T and the night brightness gate;
- sand, snow -> ``clahe_lab`` (filters/luminance.py): CLAHE 2.0 on L, 8x8 tiles;
- clear (and any unknown condition) -> ``identity``.

Tuned routing (``TUNED_ROUTING``, ``ROUTINGS["tuned"]``): chosen by ``evaluate_dawn --tune`` on
DAWN's even-index half (514 images, GT routing, the offline YOLO11n): every condition was tried
with each of derain, DCP (paper / project / alpha_base 0.7) and CLAHE (clip 1.5 / 2 / 3), and
keeps the candidate with the largest mean per-image delta-F1, the frame unchanged unless that
gain exceeds 0.005 (half the paper's flag deadband). Fog -> ``clahe_lab_strong`` (CLAHE clip 3:
+0.062 there, DCP +0.040; DCP's darkening costs this detector more than the haze it removes),
sand -> ``dark_channel_dehaze_strong`` (DCP, alpha_base 0.7, guided filter and gate: +0.037), rain
-> the paper's derain (+0.024), snow -> identity (every candidate lost F1 on snow, best -0.001).
The two presets are registered filters of their own (same functions, other defaults); an
``Enhancement.filter_name`` names the function, its ``parameters`` the preset's values.
``DEFAULT_ROUTING`` stays the paper's, so both can be run and reported.

``enhance(bgr, condition, severity)`` routes by condition; ``filter_name`` (the experience
stream's rec*) overrides the routing and ``params`` the defaults. Every key of an
``Enhancement.parameters`` is accepted back as a parameter, so a recorded call can be replayed.
"""
from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from .filters.base import check_severity, Enhancement, FilterSpec
from .filters.dehaze import dark_channel_dehaze, DEHAZE_DEFAULTS, DEHAZE_RANGES
from .filters.derain import DERAIN_DEFAULTS, DERAIN_RANGES, morphological_derain
from .filters.luminance import CLAHE_DEFAULTS, clahe_lab, CLAHE_RANGES, identity

__all__ = ["Enhancement", "FilterSpec", "FILTERS", "DEFAULT_ROUTING", "TUNED_ROUTING", "CLAHE_ROUTING", "ROUTINGS",
           "TUNED_ALTERNATIVES", "register_filter",
           "enhance", "morphological_derain", "dark_channel_dehaze", "clahe_lab", "identity", "filter_for"]

FILTERS: dict[str, FilterSpec] = {
    "morphological_derain": FilterSpec(
        morphological_derain, dict(DERAIN_DEFAULTS),
        "rain: median-difference streak mask (1x7 opening), TELEA inpaint / median blend, "
        "conditional gamma, CLAHE 1.5 on L, bilateral d=5", dict(DERAIN_RANGES)),
    "dark_channel_dehaze": FilterSpec(
        dark_channel_dehaze, dict(DEHAZE_DEFAULTS),
        "fog: dark channel prior, alpha = 0.5 + 0.4 s, guided-filter transmission, CLAHE 2.0; "
        "night frames (low mean L) get CLAHE instead", dict(DEHAZE_RANGES)),
    "clahe_lab": FilterSpec(clahe_lab, dict(CLAHE_DEFAULTS), "sand/snow: CLAHE 2.0 on L, 8x8 tiles",
                            dict(CLAHE_RANGES)),
    "identity": FilterSpec(identity, {}, "clear: the frame unchanged"),
    # presets of the tuned routing (module doc)
    "clahe_lab_strong": FilterSpec(clahe_lab, {**CLAHE_DEFAULTS, "clahe_clip": 3.0},
                                   "tuned fog: CLAHE clip 3.0 on L, 8x8 tiles", dict(CLAHE_RANGES)),
    "dark_channel_dehaze_strong": FilterSpec(
        dark_channel_dehaze, {**DEHAZE_DEFAULTS, "alpha_base": 0.7},
        "tuned sand: dark channel prior, alpha = 0.7 + 0.4 s (clamped to 1), guided filter, gate, CLAHE 2.0",
        dict(DEHAZE_RANGES)),
}

DEFAULT_ROUTING: dict[str, str] = {"rain": "morphological_derain", "fog": "dark_channel_dehaze",
                                   "sand": "clahe_lab", "snow": "clahe_lab", "clear": "identity"}
TUNED_ROUTING: dict[str, str] = {"rain": "morphological_derain", "fog": "clahe_lab_strong",
                                 "sand": "dark_channel_dehaze_strong", "snow": "identity", "clear": "identity"}
# The enhance-every-frame baseline: the paper's CLAHE (2.0, 8x8, on L) whatever the weather.
CLAHE_ROUTING: dict[str, str] = dict.fromkeys(DEFAULT_ROUTING, "clahe_lab")
ROUTINGS: dict[str, dict[str, str]] = {"default": DEFAULT_ROUTING, "tuned": TUNED_ROUTING, "clahe": CLAHE_ROUTING}
# Per condition the best ``evaluate_dawn --tune`` candidate of another filter than the tuned one
# (even half): the second candidate of the quality stream's test-time choice.
TUNED_ALTERNATIVES: dict[str, tuple[str, dict]] = {
    "fog": ("morphological_derain", {}), "sand": ("clahe_lab", {}),
    "rain": ("dark_channel_dehaze_strong", {}), "snow": ("clahe_lab", {"clahe_clip": 1.5})}


def register_filter(name: str, fn: Callable[..., Enhancement], default_params: Mapping[str, float],
                    description: str = "") -> None:
    """
    Add a CAPE branch, or replace the one of that name.

    ``fn(bgr, severity, **params)`` must return an :class:`Enhancement`; ``enhance`` calls it with ``default_params``
    updated by its ``params``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"filter name must be a non-empty string, got {name!r}")
    if not callable(fn):
        raise ValueError(f"filter {name!r}: fn must be callable, got {type(fn).__name__}")
    FILTERS[name] = FilterSpec(fn, dict(default_params), description)


def filter_for(condition: str, routing: Mapping[str, str] | None = None) -> str:
    """Return the filter name ``routing`` (default ``DEFAULT_ROUTING``) gives a condition; identity if none."""
    key = condition.strip().lower() if isinstance(condition, str) else ""
    return (DEFAULT_ROUTING if routing is None else routing).get(key, "identity")


def enhance(bgr: np.ndarray, condition: str, severity: float, filter_name: str | None = None,
            params: Mapping[str, float] | None = None,
            routing: Mapping[str, str] | None = None) -> Enhancement:
    """
    Enhance one frame for ``condition`` at ``severity`` in [0, 1] (clamped).

    ``filter_name`` overrides the routing; ``params`` override the filter's defaults. An unknown
    condition gets ``identity``; an unknown filter name (given, or from ``routing``) raises
    ValueError naming the registered ones; bad images and parameters raise ValueError too.
    """
    name = filter_name or filter_for(condition, routing)
    spec = FILTERS.get(name)
    if spec is None:
        raise ValueError(f"unknown CAPE filter {name!r}; registered: {sorted(FILTERS)}")
    result = spec.fn(bgr, check_severity(severity), **{**spec.default_params, **(params or {})})
    if not isinstance(result, Enhancement):
        raise TypeError(f"CAPE filter {name!r} returned {type(result).__name__}, not Enhancement")
    return result
