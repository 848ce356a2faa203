"""benchmark_tracker: the issue's bar per sequence, with each seed's share, and sequences seen by another camera."""
import math

import numpy as np
import pytest

from cadenet_evaluation.benchmark_tracker import (camera_path, kept_share, mot17_verdict, seen_differently, Sequence,
                                                  sequence_motion, simulate_streams, stream_models)


def metrics(mota, idf1):
    return {"mota": mota, "idf1": idf1}


def test_kept_share_is_the_late_share_of_the_on_time_gain():
    assert kept_share(metrics(0, 0.55), metrics(0, 0.60), metrics(0, 0.40)) == pytest.approx(0.75)
    assert math.isnan(kept_share(metrics(0, 0.5), metrics(0, 0.4), metrics(0, 0.4)))  # no gain to keep


def test_verdict_on_the_mean_with_each_seeds_share():
    # Two seeds of one sequence at k = 4: shares 0.5 and 0.9; the mean tables give 0.7 (met), and a late method
    # worse than ignoring at another k fails the bar whatever the share.
    per_seed = {
        "ignore": [{"S": metrics(0.5, 0.40)}, {"S": metrics(0.5, 0.40)}],
        "on time (k=0)": [{"S": metrics(0.8, 0.60)}, {"S": metrics(0.8, 0.60)}],
        "history k=4": [{"S": metrics(0.6, 0.50)}, {"S": metrics(0.6, 0.58)}],
    }
    results = {"S": {"ignore": metrics(0.5, 0.40), "on time (k=0)": metrics(0.8, 0.60),
                     "history k=4": metrics(0.6, 0.54), "history k=5": metrics(0.49, 0.45)}}
    verdict = mot17_verdict(results, ["S"], [4], 1, "history", per_seed)["S"]
    assert verdict["per_k"][4]["kept_idf1_gain"] == pytest.approx(0.7)
    assert verdict["met"]
    assert verdict["kept_per_seed"] == pytest.approx([0.5, 0.9])
    worse = mot17_verdict(results, ["S"], [4, 5], 1, "history", per_seed)["S"]
    assert not worse["per_k"][5]["not_worse"] and not worse["met"]


def test_a_sequence_seen_by_a_moving_slower_camera():
    boxes = {f: (np.array([1]), np.array([[100.0 + f, 200.0, 140.0 + f, 300.0]]), np.ones(1)) for f in range(1, 11)}
    static = Sequence("S", 30.0, 10, 640, 480, boxes)
    moved = seen_differently(static, 1.0, 1)
    path = camera_path(11, (320, 240), (64, 14.4), 0.1, cumulative=True)
    corners = boxes[7][1].reshape(-1, 2) @ path[7][:, :2].T + path[7][:, 2]
    np.testing.assert_allclose(moved.ground_truth[7][1], corners.reshape(-1, 4))
    assert moved.camera != "static" and moved.frames == 10 and not np.allclose(moved.ground_truth[7][1], boxes[7][1])
    slower = seen_differently(static, 0.0, 3)  # frames 1, 4, 7, 10 as 1..4, at 10 fps
    assert slower.frames == 4 and slower.fps == 10.0 and slower.camera == "static"
    np.testing.assert_array_equal(slower.ground_truth[3][1], boxes[7][1])


def panning_sequence(camera: str = "moving") -> Sequence:
    """Four people walking left to right under a camera that pans 6 px a frame: their common motion is the camera's."""
    frames = 60
    out = {}
    for f in range(1, frames + 1):
        left = np.array([100.0, 400.0, 700.0, 1000.0]) - 6.0 * f + 0.5 * np.arange(4) * f
        out[f] = (np.arange(4), np.c_[left, np.full(4, 300.0), left + 60, np.full(4, 480.0)], np.ones(4))
    return Sequence("P", 30.0, frames, 1920, 1080, out, camera=camera)


def test_the_tracker_is_given_an_estimate_with_the_estimators_error_not_the_oracle():
    sequence = panning_sequence()
    oracle = sequence_motion(sequence, "ground-truth")
    estimate = sequence_motion(sequence, "auto", seed=0)
    assert len(oracle) >= 55 and set(estimate) <= set(oracle)
    shifts = np.array([estimate[f][0, 2] - oracle[f][0, 2] for f in estimate])
    assert np.any(shifts != 0.0) and np.median(np.abs(shifts)) < 0.01 * 1080  # noisy, within the measured error
    wider = sequence_motion(sequence, "estimated-dashcam", seed=0)
    assert np.median(np.abs([wider[f][0, 2] - oracle[f][0, 2] for f in wider])) > np.median(np.abs(shifts))
    assert sequence_motion(sequence, "auto", seed=1)[10][0, 2] != estimate[10][0, 2]  # one draw per seed
    assert sequence_motion(panning_sequence("static"), "auto") is None


def test_the_calibrated_streams_miss_alike_and_err_alike():
    sequence = panning_sequence()
    models = stream_models("calibrated")
    if models is None:
        pytest.skip("the calibrated streams need MOT15's TUD pair in ../shared/mot")
    safety, quality = simulate_streams(sequence, 0, 0, fused=False, models=models)
    assert models.shared_error == pytest.approx(0.8) and 0.8 < models.quality.miss_scale < 0.9
    from cadenet_evaluation.detector_noise import match_frame

    missed = {"safety": [], "quality": []}
    for f in range(1, 61):
        truth = sequence.ground_truth[f][1]
        for name, stream in (("safety", safety), ("quality", quality)):
            hit = np.zeros(len(truth), bool)
            hit[match_frame(truth, stream[f].boxes)[0]] = True
            missed[name].append(~hit)
    safety_missed, quality_missed = np.concatenate(missed["safety"]), np.concatenate(missed["quality"])
    assert 0 < safety_missed.sum() < len(safety_missed)
    assert quality_missed[~safety_missed].mean() < 0.1 < quality_missed[safety_missed].mean()  # one detector's misses
    again, _ = simulate_streams(sequence, 0, 0, fused=False, models=models)
    np.testing.assert_array_equal(again[7].boxes, safety[7].boxes)  # one seed, the same streams


def test_set_puts_typed_tracker_values_on_top_of_the_mot17_preset_and_refuses_unknown_ones():
    from cadenet_evaluation.benchmark_tracker import mot17_config, parse_args
    from cadenet_tracker.config import PRESETS

    args = parse_args(["mot17", "--mot17-preset", "mot15", "--set", "report_max_quality_misses=6",
                       "--set", "report_quality_confirmed=false", "--set", "second_stage_distance=0.25"])
    config = mot17_config(args)
    assert config.report_max_quality_misses == 6 and config.report_quality_confirmed is False
    assert config.second_stage_distance == 0.25
    assert config.birth_min_score == PRESETS["mot15"].birth_min_score, "the preset's own values stay"
    with pytest.raises(SystemExit, match="report_max_qualty_misses"):
        parse_args(["mot17", "--set", "report_max_qualty_misses=6"])
