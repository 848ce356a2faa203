"""WEM: features on synthetic frames, the paper's rules on synthetic feature cases, resolve_condition."""
import math

import cv2
import numpy as np
import pytest

from cadenet_common.conditions import CONDITIONS, CONDITIONS_WITH_CLEAR, SOURCE_CLIP, SOURCE_HEURISTIC
from cadenet_quality.wem import (estimate_from_features, estimate_weather, LatchedWeather, resolve_condition,
                                 weather_features, WemConfig)


def features(**overrides):
    # A contrasty, colourful, neutral frame on which no rule fires (snow by the fallback).
    base = {"mu_L": 120.0, "sigma_L": 60.0, "mu_S": 80.0, "rho_e": 0.05, "r_v": 1.0, "b_star": 0.0}
    base.update(overrides)
    return base


def test_flat_frame_features():
    f = weather_features(np.full((90, 160, 3), 128, np.uint8))
    assert f["sigma_L"] == pytest.approx(0.0, abs=1e-6)
    assert f["rho_e"] == 0.0
    assert f["r_v"] == 1.0  # no edges: no evidence either way
    assert f["mu_S"] == pytest.approx(0.0, abs=1e-6)
    assert abs(f["b_star"]) < 1.0


def test_lab_l_is_scaled_0_255():
    white = weather_features(np.full((40, 40, 3), 255, np.uint8))
    assert white["mu_L"] == pytest.approx(255.0, abs=0.5)


def test_vertical_ratio_follows_stripe_orientation():
    stripes = np.zeros((160, 320, 3), np.uint8)
    stripes[:, ::8] = 255  # vertical lines: vertical edges
    vertical = weather_features(stripes, WemConfig(analysis_width=0))
    horizontal = weather_features(np.ascontiguousarray(stripes.transpose(1, 0, 2)), WemConfig(analysis_width=0))
    assert vertical["r_v"] > 10.0
    assert horizontal["r_v"] < 0.1
    assert vertical["rho_e"] > 0.1


def test_yellow_cast_has_positive_b_star():
    sand = np.zeros((40, 40, 3), np.uint8)
    sand[:] = (60, 170, 210)  # BGR ochre
    assert weather_features(sand)["b_star"] > 20.0


@pytest.mark.parametrize("overrides, condition, rule", [
    ({"sigma_L": 20.0, "rho_e": 0.02, "mu_S": 50.0}, "fog", "fog"),
    ({"sigma_L": 40.0, "mu_S": 20.0}, "fog", "haze"),            # haze maps to the fog branch
    ({"r_v": 5.0, "mu_S": 30.0}, "rain", "rain"),
    ({"b_star": 25.0}, "sand", "fallback"),
    ({"b_star": -3.0}, "snow", "fallback"),
])
def test_rules_fire_on_feature_cases(overrides, condition, rule):
    estimate = estimate_from_features(features(**overrides))
    assert estimate.condition == condition
    assert estimate.rule == rule
    assert set(estimate.probabilities) == set(CONDITIONS)
    assert sum(estimate.probabilities.values()) == pytest.approx(1.0)
    assert max(estimate.probabilities, key=estimate.probabilities.get) == condition
    assert 0.0 <= estimate.top2_spread <= 1.0
    assert 0.0 <= estimate.severity <= 1.0


def test_rules_need_both_tests():
    # fog's sigma_L test alone (edges too dense) does not fire; nor does rain's r_v on a colourful frame.
    assert estimate_from_features(features(sigma_L=20.0, rho_e=0.3, mu_S=50.0)).condition != "fog"
    assert estimate_from_features(features(r_v=5.0, mu_S=90.0)).condition != "rain"


def test_wider_margin_wins_when_two_rules_fire():
    # fog (sigma_L 10 of 35) and rain (r_v 3.3 of 3.0) both fire; fog's margin is larger.
    estimate = estimate_from_features(features(sigma_L=10.0, rho_e=0.01, mu_S=50.0, r_v=3.3))
    assert estimate.condition == "fog"


def test_clear_only_when_included():
    assert estimate_from_features(features()).condition == "snow"  # the paper's snow bias
    estimate = estimate_from_features(features(), WemConfig(include_clear=True))
    assert estimate.condition == "clear"
    assert set(estimate.probabilities) == set(CONDITIONS_WITH_CLEAR)


def test_severity_from_leading_feature():
    assert estimate_from_features(features(sigma_L=17.5, rho_e=0.01, mu_S=50.0)).severity == pytest.approx(0.5)
    assert estimate_from_features(features(r_v=6.0, mu_S=30.0)).severity == pytest.approx(0.5)
    assert estimate_from_features(features(sigma_L=0.0, rho_e=0.0, mu_S=50.0)).severity == 1.0


def test_margin_sets_confidence():
    clear_cut = estimate_from_features(features(sigma_L=5.0, rho_e=0.0, mu_S=50.0))
    borderline = estimate_from_features(features(sigma_L=34.5, rho_e=0.0, mu_S=50.0))
    assert clear_cut.top2_spread > 0.9
    assert borderline.top2_spread < 0.15


def test_synthetic_hazy_frame_is_fog():
    rng = np.random.default_rng(0)
    scene = rng.integers(0, 256, (36, 64, 3), np.uint8)
    scene = cv2.resize(scene, (640, 360), interpolation=cv2.INTER_CUBIC)
    hazy = (0.25 * scene + 0.75 * 200).astype(np.uint8)  # 75 % airlight: low contrast, grey
    estimate = estimate_weather(hazy)
    assert estimate.condition == "fog"
    assert estimate.severity > 0.3


def test_synthetic_streak_frame_is_rain():
    rng = np.random.default_rng(1)
    frame = np.full((360, 640, 3), 90, np.uint8)
    frame[:, :, 0] = 100  # slightly blue-grey, desaturated
    for x, y in zip(rng.integers(0, 640, 400), rng.integers(0, 330, 400)):
        frame[y:y + 30, x] = 230  # thin vertical streaks
    estimate = estimate_weather(frame, WemConfig(analysis_width=0))
    assert estimate.features["r_v"] > 3.0
    assert estimate.condition == "rain"


def test_rejects_non_bgr_input():
    with pytest.raises(ValueError):
        weather_features(np.zeros((10, 10), np.uint8))


def ambiguous_estimate():
    estimate = estimate_from_features(features(sigma_L=34.9, rho_e=0.0, mu_S=50.0))
    assert estimate.top2_spread < 0.15
    return estimate


def test_resolve_prefers_fresh_latched_label_when_ambiguous():
    latched = LatchedWeather(condition="rain", received_at=10.0, source=SOURCE_CLIP)
    resolved = resolve_condition(ambiguous_estimate(), latched, now=10.5, max_age_s=2.0)
    assert resolved.condition == "rain"
    assert resolved.source == SOURCE_CLIP
    assert resolved.severity == ambiguous_estimate().severities["rain"]


@pytest.mark.parametrize("latched, now", [
    (None, 10.0),
    (LatchedWeather(condition="rain", received_at=10.0), 13.0),     # stale
    (LatchedWeather(condition="rain", received_at=10.0), 9.0),      # clock went back
    (LatchedWeather(condition="tornado", received_at=10.0), 10.1),  # unknown label
])
def test_resolve_keeps_wem_without_usable_latched_label(latched, now):
    estimate = ambiguous_estimate()
    resolved = resolve_condition(estimate, latched, now=now, max_age_s=2.0)
    assert resolved.condition == estimate.condition
    assert resolved.source == SOURCE_HEURISTIC


def test_resolve_keeps_confident_wem():
    confident = estimate_from_features(features(sigma_L=5.0, rho_e=0.0, mu_S=50.0))
    latched = LatchedWeather(condition="snow", received_at=10.0)
    resolved = resolve_condition(confident, latched, now=10.0, max_age_s=2.0, top2_threshold=0.15)
    assert resolved.condition == "fog" and resolved.source == SOURCE_HEURISTIC
    # ... unless the threshold says everything is ambiguous
    assert resolve_condition(confident, latched, 10.0, 2.0, top2_threshold=1.01).condition == "snow"


def test_config_validation():
    with pytest.raises(ValueError):
        WemConfig(temperature=0.0)
    assert math.isclose(WemConfig().fog_sigma_l, 35.0)


def test_evaluate_wem_on_a_few_dawn_images(tmp_path, capsys):
    import json

    from cadenet_datasets.dawn import default_dawn_root
    from cadenet_evaluation.evaluate_wem import main

    root = default_dawn_root()
    if not root.is_dir():
        pytest.skip(f"DAWN not found at {root} (set $CADENET_SHARED)")
    assert main(["--limit", "2", "--output", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "evaluate_wem.json").read_text())
    assert report["overall"]["n"] == 8
    assert {row["condition"] for row in report["rows"]} == set(CONDITIONS)
    assert all(row["n"] == 2 and 0 <= row["correct"] <= 2 for row in report["rows"])
    assert (tmp_path / "confusion.png").stat().st_size > 0
    assert "40.4%" in capsys.readouterr().out  # printed next to the paper's Table I
