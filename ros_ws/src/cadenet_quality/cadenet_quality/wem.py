"""
WEM, the paper's Weather Estimation Module (section 3, Module 1): condition and severity of one frame.

Five features, computed on a frame downscaled to ``analysis_width`` (320) px wide, for speed: they
are means and ratios, so they barely change with scale (the edge density grows as the frame
shrinks, but stays far below its 0.1 threshold on DAWN at every scale; DAWN accuracy is 39.3 % at
320 px, 39.5 % at 640, 39.6 % at full resolution):

- ``mu_L``, ``sigma_L``: mean and standard deviation of the LAB L channel, scaled 0-255 (OpenCV's
  8-bit LAB);
- ``mu_S``: mean of the HSV S channel, 0-255;
- ``rho_e``: Canny edge density, the fraction of pixels that are Canny edges (thresholds 100/200);
- ``r_v``: vertical-edge ratio. Among the Canny edge pixels, those whose Sobel gradient lies within
  22.5 degrees of horizontal (a *vertical* edge, as a rain streak makes: ``|gx| > tan(67.5) |gy|``)
  against those within 22.5 degrees of vertical (a horizontal edge); the two bins are Canny's own
  direction quantisation. ``r_v = (n_vertical + 1) / (n_horizontal + 1)`` (add-one smoothing: a
  frame without edges has ratio 1, no evidence either way).

and an auxiliary one for the fallback rule, ``b_star``: the mean LAB b* offset (b - 128, >0 = yellow).

The paper's rules, each a conjunction of thresholds (haze maps to the fog branch)::

    fog : sigma_L < 35  and rho_e < 0.1
    rain: r_v > 3.0     and mu_S < 60
    haze: mu_S < 40     and sigma_L < 45

Fallback where none fires (the paper names no sand or snow rule; its Table I shows everything
that fits no rule lands on snow, "WEM's LAB-space snow bias under uniform-grey scenes"): sand if
the frame has a clear yellow cast, ``b_star > 10`` (a LAB distance of 10 is a plainly visible
colour difference; this threshold is ours, not tuned to DAWN), else snow. "clear" is optional
(``include_clear``, off by default since DAWN and Table I have no clear class): where no rule
fires and the frame has contrast and colour, ``sigma_L > 45`` and ``mu_S > 40`` (the haze bounds).

Soft scores and probabilities. Each threshold test ``x < t`` has the relative margin
``(t - x) / t`` (``(x - t) / t`` for ``x > t``), positive exactly when the test passes; a rule's
score is the minimum of its tests' margins (fuzzy AND), so it is positive exactly when the rule
fires. fog = max(fog rule, haze rule); the fallback classes score
``min(none_fired, +-warm[, -clear])`` with ``none_fired = -max(rule scores)``, so exactly one class
scores positive (up to ties) and the arg-max of the scores is the rule-based label. The class
probabilities are ``softmax(score / temperature)`` (temperature 0.1: a 10 % margin is one nat of
log-odds); ``top2_spread`` is p(first) - p(second).

Severity in [0, 1] from the winning rule's leading feature: fog ``1 - sigma_L/35``, haze
``1 - sigma_L/45``, rain ``1 - 3.0/r_v`` (0 at the threshold, towards 1 as streaks dominate),
sand/snow/clear ``1 - sigma_L/73.6`` (73.6 = 255/sqrt(12), the contrast of an evenly spread
histogram), all clamped to [0, 1].

:func:`resolve_condition` is the paper's disambiguation: when the spread is under
``top2_threshold`` (0.15) the latched label of the experience stream (CLIP / k-NN) is taken if it
is present and fresh.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math

import numpy as np

from cadenet_common.conditions import CONDITIONS, CONDITIONS_WITH_CLEAR, SOURCE_CLIP, SOURCE_HEURISTIC
from cadenet_common.image_statistics import wem_features
from cadenet_common.parameters import check_fields, parameter

UNIFORM_HISTOGRAM_STD = 255.0 / math.sqrt(12.0)  # 73.6: std of a uniformly spread 0-255 histogram


@dataclass(frozen=True)
class WemConfig:
    """The paper's thresholds (section 3, Module 1) and our few additions, named as the paper names them."""

    fog_sigma_l: float = parameter(35.0, "paper fog rule: sigma_L < 35 (LAB L, 0-255) ...", (1e-6, 255.0),
                                   dynamic=True)
    fog_rho_e: float = parameter(0.1, "... and Canny edge density rho_e < 0.1", (1e-6, 1.0), dynamic=True)
    rain_r_v: float = parameter(3.0, "paper rain rule: vertical-edge ratio r_v > 3.0 ...", (1e-6, 1e6), dynamic=True)
    rain_mu_s: float = parameter(60.0, "... and HSV S mean mu_S < 60", (1e-6, 255.0), dynamic=True)
    haze_mu_s: float = parameter(40.0, "paper haze rule (-> fog): mu_S < 40 ...", (1e-6, 255.0), dynamic=True)
    haze_sigma_l: float = parameter(45.0, "... and sigma_L < 45", (1e-6, 255.0), dynamic=True)
    sand_b_star: float = parameter(10.0, "fallback (no rule fired): sand if mean LAB b* offset > this, else snow "
                                         "(ours; the paper names no sand/snow rule)", (1e-6, 127.0), dynamic=True)
    include_clear: bool = parameter(False, "let WEM answer 'clear' (off: the paper's four classes)", dynamic=True)
    temperature: float = parameter(0.1, "softmax temperature on the relative rule margins", (1e-6, 100.0),
                                   dynamic=True, name="wem_temperature")
    analysis_width: int = parameter(320, "px the WEM features are computed at (0 = full frame; DAWN accuracy "
                                         "39.3 % at 320, 39.6 % full)", (0, 100000), dynamic=True)
    canny_low: float = parameter(100.0, "Canny low threshold of the WEM edge features", (0.0, 10000.0),
                                 dynamic=True)
    canny_high: float = parameter(200.0, "Canny high threshold (above canny_low)", (0.0, 10000.0), dynamic=True)

    def __post_init__(self):
        check_fields(self)
        if self.canny_low > self.canny_high:
            raise ValueError(f"canny_low {self.canny_low} must not exceed canny_high {self.canny_high}")


@dataclass
class WeatherEstimate:
    """One frame's weather: label, severity, class probabilities and where the label came from."""

    condition: str
    severity: float
    probabilities: dict
    top2_spread: float
    source: int = SOURCE_HEURISTIC
    features: dict = field(default_factory=dict)
    rule: str = ""                                   # the rule that decided (fog, haze, rain, fallback, latched)
    severities: dict = field(default_factory=dict)   # severity per condition, from this frame's features


@dataclass
class LatchedWeather:
    """The last WeatherState from the experience stream, ROS-free; ``received_at`` on the node's clock (s)."""

    condition: str
    received_at: float
    severity: float = float("nan")
    source: int = SOURCE_CLIP
    recommended_filter: str = ""
    filter_parameters: dict = field(default_factory=dict)

    def is_fresh(self, now: float, max_age_s: float) -> bool:
        # A receipt time after ``now`` means the clock went back (a bag replayed): not fresh.
        return 0.0 <= now - self.received_at <= max_age_s


def weather_features(bgr: np.ndarray, config: WemConfig = WemConfig()) -> dict:
    """Return the five WEM features (and b*) of a uint8 BGR frame at the config's analysis width and Canny bounds."""
    return wem_features(bgr, config.analysis_width, config.canny_low, config.canny_high)


def _below(value: float, threshold: float) -> float:
    return (threshold - value) / threshold


def _above(value: float, threshold: float) -> float:
    return (value - threshold) / threshold


def _clamp01(value: float) -> float:
    return float(min(1.0, max(0.0, value)))


def softmax(scores: np.ndarray, temperature: float) -> np.ndarray:
    z = np.asarray(scores, np.float64) / temperature
    z = np.exp(z - z.max())
    return z / z.sum()


def rule_scores(features: dict, config: WemConfig = WemConfig()) -> dict:
    """Signed rule margins: positive exactly where the paper's rule (or our fallback) fires."""
    sigma_l, mu_s, rho_e, r_v = features["sigma_L"], features["mu_S"], features["rho_e"], features["r_v"]
    fog = min(_below(sigma_l, config.fog_sigma_l), _below(rho_e, config.fog_rho_e))
    rain = min(_above(r_v, config.rain_r_v), _below(mu_s, config.rain_mu_s))
    haze = min(_below(mu_s, config.haze_mu_s), _below(sigma_l, config.haze_sigma_l))
    none_fired = -max(fog, rain, haze)
    warm = _above(features["b_star"], config.sand_b_star)
    scores = {"fog_rule": fog, "haze_rule": haze, "rain": rain, "none_fired": none_fired}
    if config.include_clear:
        clear_evidence = min(_above(sigma_l, config.haze_sigma_l), _above(mu_s, config.haze_mu_s))
        scores["clear"] = min(none_fired, clear_evidence)
        scores["sand"] = min(none_fired, warm, -clear_evidence)
        scores["snow"] = min(none_fired, -warm, -clear_evidence)
    else:
        scores["sand"] = min(none_fired, warm)
        scores["snow"] = min(none_fired, -warm)
    scores["fog"] = max(fog, haze)
    return scores


def condition_severities(features: dict, config: WemConfig = WemConfig(), haze: bool = False) -> dict:
    """Severity per condition from its leading feature (see the module doc), clamped to [0, 1]."""
    sigma_l = features["sigma_L"]
    fog_reference = config.haze_sigma_l if haze else config.fog_sigma_l
    contrast_loss = _clamp01(1.0 - sigma_l / UNIFORM_HISTOGRAM_STD)
    return {
        "fog": _clamp01(1.0 - sigma_l / fog_reference),
        "rain": _clamp01(1.0 - config.rain_r_v / max(features["r_v"], 1e-9)),
        "sand": contrast_loss,
        "snow": contrast_loss,
        "clear": contrast_loss,
    }


def estimate_from_features(features: dict, config: WemConfig = WemConfig()) -> WeatherEstimate:
    """Return the rule-based estimate for given features (separate from the image work so tests can pin rules)."""
    scores = rule_scores(features, config)
    names = CONDITIONS_WITH_CLEAR if config.include_clear else CONDITIONS
    vector = np.array([scores[name] for name in names])
    probabilities = softmax(vector, config.temperature)
    order = np.argsort(-probabilities, kind="stable")
    condition = names[int(order[0])]
    top2_spread = float(probabilities[order[0]] - probabilities[order[1]])
    if condition == "fog":
        rule = "haze" if scores["haze_rule"] > scores["fog_rule"] else "fog"
    elif condition == "rain":
        rule = "rain"
    else:
        rule = "fallback"
    severities = condition_severities(features, config, haze=rule == "haze")
    return WeatherEstimate(
        condition=condition, severity=severities[condition],
        probabilities={name: float(p) for name, p in zip(names, probabilities)},
        top2_spread=top2_spread, source=SOURCE_HEURISTIC, features=dict(features), rule=rule,
        severities=severities)


def estimate_weather(bgr: np.ndarray, config: WemConfig = WemConfig()) -> WeatherEstimate:
    """WEM on one uint8 BGR frame."""
    return estimate_from_features(weather_features(bgr, config), config)


def resolve_condition(wem_estimate: WeatherEstimate, latched_weather: LatchedWeather | None, now: float,
                      max_age_s: float, top2_threshold: float = 0.15, prefer_latched: bool = False) -> WeatherEstimate:
    """
    Return the condition CAPE routes by: WEM's own, or the latched label.

    The paper's rule: the latched label is taken only when WEM's top-2 spread is under
    ``top2_threshold``; with ``prefer_latched`` it is taken whenever it is usable (the experience
    stream's label is the better estimate: about twice WEM's accuracy on DAWN). Usable: present, a
    known condition, received at most ``max_age_s`` ago (``now`` and ``received_at`` on the same
    clock). The severity stays this frame's, computed for the resolved condition from WEM's features.
    """
    ambiguous = prefer_latched or wem_estimate.top2_spread < top2_threshold
    if not ambiguous or latched_weather is None:
        return wem_estimate
    condition = (latched_weather.condition or "").strip().lower()
    if condition not in CONDITIONS_WITH_CLEAR or not latched_weather.is_fresh(now, max_age_s):
        return wem_estimate
    severity = wem_estimate.severities.get(condition)
    if severity is None:
        severity = latched_weather.severity if math.isfinite(latched_weather.severity) else wem_estimate.severity
    return replace(wem_estimate, condition=condition, severity=_clamp01(severity),
                   source=int(latched_weather.source), rule="latched")
