"""
motion_error: the error measure, the error model's fit and draws, and the estimator's error on real DAWN clips.

The fit is checked on errors the model itself draws (simulate, re-measure, fit: the parameters come back); the
real-data test runs three DAWN stills of the even half as 10 fps clips (skipped where ../shared/dawn is absent).
"""
import cv2
import numpy as np
import pytest

from cadenet_common.camera_motion import compose, IDENTITY
from cadenet_datasets.dawn import default_dawn_root
from cadenet_evaluation.motion_error import (apply, dawn_samples, displacement_error, fit_model, measure_dawn_clips,
                                             measure_motion, motion_magnitude, MotionErrorModel, ReferenceConfig,
                                             ReferenceMotion, similarity_affines, similarity_parameters, simulate,
                                             summarise, warp)

WIDTH, HEIGHT = 1920, 1080
DAWN = default_dawn_root()


def translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])


def oracle_motion(rng: np.random.Generator, frames: int, gap_every: int = 0) -> dict:
    """Return frame -> a random similarity of the kind a moving camera gives (up to ~5 % of the height a frame)."""
    parameters = np.c_[rng.uniform(-0.04, 0.04, (frames, 2)), rng.uniform(-0.01, 0.01, frames),
                       rng.uniform(-0.005, 0.005, frames)]
    affines = similarity_affines(parameters, WIDTH, HEIGHT)
    keys = [f for f in range(2, frames + 2) if not gap_every or f % gap_every]  # gaps: no oracle for a frame
    return {f: affines[i] for i, f in enumerate(keys)}


def test_error_is_zero_for_identical_affines_and_the_offset_for_a_shift():
    affine = similarity_affines(np.array([0.01, -0.02, 0.005, 0.003]), WIDTH, HEIGHT)[0]
    assert displacement_error(affine, affine, WIDTH, HEIGHT) == pytest.approx(0.0, abs=1e-12)
    # a 3-4-5 px offset everywhere: 5 px over the height, whatever the motion it is added to
    assert displacement_error(compose(translation(3, 4), affine), affine, WIDTH, HEIGHT) == pytest.approx(5 / HEIGHT)
    assert motion_magnitude(translation(-6, 8), WIDTH, HEIGHT) == pytest.approx(10 / HEIGHT)
    assert motion_magnitude(IDENTITY, WIDTH, HEIGHT) == 0.0


def test_similarity_parameters_are_about_the_centre_and_invert_similarity_affines():
    parameters = np.array([0.02, -0.01, np.log(1.03), 0.004])
    affine = similarity_affines(parameters, WIDTH, HEIGHT)[0]
    assert similarity_parameters(affine, WIDTH, HEIGHT) == pytest.approx(parameters, abs=1e-12)
    zoom = similarity_affines(np.array([0.0, 0.0, np.log(1.1), 0.0]), WIDTH, HEIGHT)[0]
    assert zoom[:, :2] @ [WIDTH / 2, HEIGHT / 2] + zoom[:, 2] == pytest.approx([WIDTH / 2, HEIGHT / 2])  # fixed


def test_model_round_trips_through_a_dict_and_refuses_unknown_fields():
    model = MotionErrorModel(1e-4, 0.01, 2e-4, 0.0, 1e-5, 0.0, 0.02, 5.0, 0.3, 0.01, 0.9, 0.002)
    assert MotionErrorModel.from_dict(model.to_dict()) == model
    with pytest.raises(ValueError, match="unknown"):
        MotionErrorModel.from_dict({"translation_sd": 1e-4})
    with pytest.raises(ValueError):
        MotionErrorModel(failure_probability=0.01, scene_change_probability=0.02)
    with pytest.raises(ValueError):  # fails 80 % of the time, but never twice in a row: impossible
        MotionErrorModel(failure_probability=0.8, failure_persistence=0.0)


def test_apply_keeps_the_oracle_when_the_model_has_no_error():
    motion = oracle_motion(np.random.default_rng(1), 50, gap_every=7)
    noisy = apply(motion, MotionErrorModel(correlation=0.5), np.random.default_rng(2), WIDTH, HEIGHT)
    assert noisy.keys() == motion.keys()
    assert all(np.allclose(noisy[f], motion[f], atol=1e-12) for f in motion)
    assert apply({}, MotionErrorModel(), np.random.default_rng(0), WIDTH, HEIGHT) == {}


def test_simulated_errors_measured_again_give_back_the_model():
    truth = MotionErrorModel(translation_std=2e-4, translation_std_per_motion=0.02, log_scale_std=3e-4,
                             log_scale_std_per_motion=0.01, rotation_std=1e-4, rotation_std_per_motion=0.0,
                             outlier_probability=0.04, outlier_scale=8.0, correlation=0.4,
                             failure_probability=0.05, failure_persistence=0.8, scene_change_probability=0.01)
    motion = oracle_motion(np.random.default_rng(3), 12000, gap_every=400)
    noisy, cuts = simulate(motion, truth, np.random.default_rng(4), WIDTH, HEIGHT)
    measured = measure_motion(noisy, motion, WIDTH, HEIGHT, cuts)
    fitted = fit_model(measured)
    assert fitted.failure_probability == pytest.approx(truth.failure_probability, abs=0.012)
    assert fitted.failure_persistence == pytest.approx(truth.failure_persistence, abs=0.05)
    assert fitted.scene_change_probability == pytest.approx(truth.scene_change_probability, abs=0.005)
    assert fitted.outlier_probability == pytest.approx(truth.outlier_probability, abs=0.01)
    assert fitted.outlier_scale == pytest.approx(truth.outlier_scale, rel=0.15)
    assert fitted.correlation == pytest.approx(truth.correlation, abs=0.06)
    m = np.array([0.005, 0.02, 0.04])  # the stds over the range of the motion, not each coefficient alone
    assert fitted.stds(m) == pytest.approx(truth.stds(m), rel=0.1)
    stats = summarise(measured)
    assert stats["pairs"] == len(motion) and stats["failure_rate"] == pytest.approx(1 - len(noisy) / len(motion))


def test_a_model_without_outliers_fits_none():
    truth = MotionErrorModel(translation_std=5e-4, log_scale_std=1e-4, rotation_std=1e-4)
    motion = oracle_motion(np.random.default_rng(5), 3000)
    fitted = fit_model(measure_motion(apply(motion, truth, np.random.default_rng(6), WIDTH, HEIGHT), motion,
                                      WIDTH, HEIGHT))
    assert fitted.outlier_probability < 0.005 and fitted.failure_probability == 0.0
    assert fitted.stds([0.01])[0] == pytest.approx(truth.stds([0.01])[0], rel=0.1, abs=2e-5)


def test_reference_recovers_a_known_warp_of_a_textured_frame():
    rng = np.random.default_rng(7)
    image = cv2.resize(rng.integers(0, 255, (60, 80, 3), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_CUBIC)
    true = similarity_affines(np.array([0.02, -0.015, 0.01, 0.004]), 640, 480)[0]
    reference = ReferenceMotion(ReferenceConfig("sift", 2000))
    estimate = reference.motion(reference.features(image), reference.features(warp(image, true)))
    assert estimate is not None and displacement_error(estimate, true, 640, 480) < 0.2 / 480  # a fifth of a px


@pytest.mark.skipif(not DAWN.is_dir(), reason=f"DAWN is absent ({DAWN}): no real frames to measure on")
def test_estimator_error_on_real_dawn_clips_is_a_small_fraction_of_the_height():
    samples = dawn_samples(DAWN, 1)[:3]  # the first even still of three conditions
    measured, starts = measure_dawn_clips(samples, 10.0)
    stats = summarise(measured)
    assert stats["pairs"] == 9 * len(samples) and starts["clips"] == len(samples)
    assert stats["failure_rate"] <= 0.2
    assert stats["error_median"] < 0.001  # 0.1 % of the height: ~1 px at 1080p (measured: ~0.01 %)
    assert stats["motion_median"] > 5 * stats["error_median"]  # the estimate explains the motion
