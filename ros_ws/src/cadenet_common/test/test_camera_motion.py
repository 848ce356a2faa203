"""
The camera-motion estimate (cadenet_common.camera_motion) against known affines, and its scene-change signal.

Real dash-cam frames (../shared/video/*.mp4, skipped where absent) and a synthetic textured frame are warped by
known similarities; the estimate must give the same image motion to a fraction of a pixel.
"""
import cv2
import numpy as np
import pytest

from cadenet_common.camera_motion import (CameraMotionConfig, CameraMotionEstimator, compose, fraction, IDENTITY,
                                          invert, read_video_frames, scale_of, transform_points)
from cadenet_common.shared_data import shared_dir

VIDEOS = sorted((shared_dir() / "video").glob("*.mp4"))


def similarity(angle_deg: float, scale: float, tx: float, ty: float, centre) -> np.ndarray:
    affine = cv2.getRotationMatrix2D(tuple(float(c) for c in centre), angle_deg, scale)
    affine[:, 2] += (tx, ty)
    return affine


def grid_error(estimate: np.ndarray, truth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Return the px distance between where the two affines put a 9 x 9 grid over the frame."""
    grid = np.stack(np.meshgrid(np.linspace(0, width, 9), np.linspace(0, height, 9)), -1).reshape(-1, 2)
    return np.linalg.norm(transform_points(estimate, grid) - transform_points(truth, grid), axis=1)


def textured_frame(seed: int = 0, height: int = 360, width: int = 640) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = cv2.resize(rng.integers(0, 255, (height // 8, width // 8, 3), dtype=np.uint8), (width, height),
                       interpolation=cv2.INTER_CUBIC)
    for _ in range(40):  # corners to track
        x, y = rng.integers(0, width - 40), rng.integers(0, height - 40)
        colour = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.rectangle(noise, (int(x), int(y)), (int(x) + 30, int(y) + 20), colour, -1)
    return noise


def estimate_between(first: np.ndarray, second: np.ndarray, config=None):
    estimator = CameraMotionEstimator(config)
    estimator.update(first)
    return estimator.update(second)


@pytest.mark.parametrize("angle, scale, tx, ty",
                         [(0.0, 1.0, 12.0, -7.0), (1.5, 1.02, -20.0, 5.0), (-2.0, 0.97, 3.0, 15.0)])
def test_known_affine_on_a_synthetic_frame(angle, scale, tx, ty):
    frame = textured_frame()
    truth = similarity(angle, scale, tx, ty, (320, 180))
    warped = cv2.warpAffine(frame, truth, (640, 360), borderMode=cv2.BORDER_REFLECT)
    estimate = estimate_between(frame, warped)
    assert estimate.valid and not estimate.scene_change
    assert grid_error(estimate.affine, truth, 640, 360).max() < 0.5  # px, at full resolution


@pytest.mark.skipif(not VIDEOS, reason=f"needs dash-cam clips in {shared_dir() / 'video'}")
@pytest.mark.parametrize("path", VIDEOS, ids=lambda p: p.name)
def test_known_affines_on_real_dash_cam_frames(path):
    rng = np.random.default_rng(1)
    errors = []
    for frame in read_video_frames(path, 40)[::8]:
        height, width = frame.shape[:2]
        truth = similarity(rng.uniform(-2, 2), rng.uniform(0.97, 1.03), *rng.uniform(-25, 25, 2),
                           (width / 2, height / 2))
        warped = cv2.warpAffine(frame, truth, (width, height), borderMode=cv2.BORDER_REFLECT)
        estimate = estimate_between(frame, warped)
        assert estimate.valid and not estimate.scene_change
        errors.append(grid_error(estimate.affine, truth, width, height))
    errors = np.concatenate(errors)
    print(f"{path.name}: mean error {errors.mean():.3f} px, max {errors.max():.3f} px over a 9x9 grid")
    assert errors.mean() < 0.3 and errors.max() < 1.0


@pytest.mark.skipif(not VIDEOS, reason=f"needs dash-cam clips in {shared_dir() / 'video'}")
def test_consecutive_real_frames_are_one_scene_and_a_cut_is_not():
    frames = read_video_frames(VIDEOS[0], 12)
    estimator = CameraMotionEstimator()
    first = estimator.update(frames[0])
    assert first.scene_change, "the first frame starts a scene"
    for frame in frames[1:]:
        estimate = estimator.update(frame)
        assert estimate.valid and not estimate.scene_change
    other = read_video_frames(VIDEOS[-1], 1)[0] if len(VIDEOS) > 1 else textured_frame(3, *frames[0].shape[:2])
    other = cv2.resize(other, (frames[0].shape[1], frames[0].shape[0]))
    cut = estimator.update(np.ascontiguousarray(other[::-1]))  # another scene, same size
    assert cut.scene_change and not cut.valid
    assert np.allclose(cut.affine, IDENTITY)


def test_a_new_frame_size_is_a_new_scene():
    estimator = CameraMotionEstimator()
    estimator.update(textured_frame(0, 360, 640))
    estimate = estimator.update(textured_frame(0, 480, 640))
    assert estimate.scene_change and not estimate.valid and estimate.previous_size == (640, 360)


def test_a_featureless_frame_is_not_a_scene_change():
    # Fog or a white-out: nothing to track, but the frame still resembles the last one.
    flat = np.full((360, 640, 3), 128, np.uint8)
    flat[180:, :] = 110  # a horizon
    estimate = estimate_between(flat, flat.copy())
    assert not estimate.valid and not estimate.scene_change


def test_detected_boxes_are_left_out_of_the_corners():
    frame = textured_frame()
    masked = CameraMotionEstimator(CameraMotionConfig(mask_detections=True))
    masked.update(frame, np.array([[0, 0, 640, 360]], np.float32))  # a box over everything: no corner left
    assert masked._points is None or len(masked._points) == 0
    plain = CameraMotionEstimator(CameraMotionConfig(mask_detections=False))
    plain.update(frame, np.array([[0, 0, 640, 360]], np.float32))
    assert len(plain._points) > 50


def test_affine_helpers():
    a = similarity(10.0, 1.1, 5.0, -3.0, (100, 50))
    b = similarity(-4.0, 0.9, -2.0, 8.0, (10, 20))
    points = np.array([[0.0, 0.0], [100.0, 40.0], [-30.0, 7.0]])
    twice = transform_points(b, transform_points(a, points))
    np.testing.assert_allclose(transform_points(compose(b, a), points), twice)
    np.testing.assert_allclose(compose(a, invert(a)), IDENTITY, atol=1e-12)
    assert scale_of(a) == pytest.approx(1.1)
    np.testing.assert_allclose(fraction(a, 0.0), IDENTITY)
    np.testing.assert_allclose(fraction(a, 1.0), a)


def test_affine_to_frame_undoes_a_per_axis_scaling():
    from cadenet_common.camera_motion import affine_to_frame

    truth = similarity(1.2, 1.02, 14.0, -9.0, (640, 360))
    sx, sy = 0.5, 338 / 675  # a rounded resize: slightly different scales per axis
    scale = np.diag([sx, sy])
    view = np.empty((2, 3))
    view[:, :2] = scale @ truth[:, :2] @ np.linalg.inv(scale)
    view[:, 2] = scale @ truth[:, 2]
    np.testing.assert_allclose(affine_to_frame(view, sx, sy), truth, atol=1e-12)


@pytest.mark.skipif(not VIDEOS, reason=f"needs dash-cam clips in {shared_dir() / 'video'}")
@pytest.mark.parametrize("path", VIDEOS, ids=lambda p: p.name)
def test_estimate_on_the_detectors_downscaled_view_is_as_exact(path):
    """What safety_node does: the motion estimated on the detector's letterboxed copy, mapped back to the frame."""
    from cadenet_common.camera_motion import affine_to_frame
    from cadenet_common.detector import Letterbox, PAD_VALUE

    rng = np.random.default_rng(1)
    errors, direct = [], []
    for frame in read_video_frames(path, 40)[::8]:
        height, width = frame.shape[:2]
        truth = similarity(rng.uniform(-2, 2), rng.uniform(0.97, 1.03), *rng.uniform(-25, 25, 2),
                           (width / 2, height / 2))
        warped = cv2.warpAffine(frame, truth, (width, height), borderMode=cv2.BORDER_REFLECT)
        box = Letterbox(height, width, 384, 640)
        views = []
        for image in (frame, warped):
            canvas = box.apply(image, np.full((384, 640, 3), PAD_VALUE, np.uint8))
            views.append(canvas[box.top:box.top + box.resized[1], box.left:box.left + box.resized[0]].copy())
        estimate = estimate_between(*views)
        assert estimate.valid and not estimate.scene_change
        errors.append(grid_error(affine_to_frame(estimate.affine, *box.scale_xy), truth, width, height))
        direct.append(grid_error(estimate_between(frame, warped).affine, truth, width, height))
    errors, direct = np.concatenate(errors), np.concatenate(direct)
    print(f"{path.name}: from the view mean error {errors.mean():.3f} px (from the frame {direct.mean():.3f})")
    assert errors.mean() < 0.3 and errors.max() < 1.0 and errors.mean() < direct.mean() + 0.05
