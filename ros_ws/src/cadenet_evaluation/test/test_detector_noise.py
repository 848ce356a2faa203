"""detector_noise: matching, known parameters recovered from simulated streams, the model reproducing itself."""
from collections import namedtuple
import json
import math
import pathlib

import numpy as np
import pytest
from scipy.special import logit, ndtri

from cadenet_common.detections import Detections, iou_matrix
from cadenet_evaluation import detector_noise as dn
from cadenet_evaluation.benchmark_tracker import shared_root

EVENTS = pathlib.Path(__file__).resolve().parents[4] / dn.DEFAULT_EVENTS
ClipFrame = namedtuple("ClipFrame", "index stamp name ground_truth")  # what evaluate_graph.Frame has that is read


def gaussian_quantiles(std: float, bias: float = 0.0) -> tuple:
    return tuple(bias + std * z for z in dn.Z_GRID)


def background_rows(rng: np.random.Generator, n: int = 60) -> tuple:
    """False-positive rows away from any GT box: scores ~ U(0.3, 0.6), heights ~ the frame's median x e^N(0, 0.3)."""
    return tuple((rng.uniform(0.3, 0.6), 0.0, 0.0, 0.0, rng.normal(0.0, 0.3), -0.9) + (math.nan,) * 4
                 for _ in range(n))


STD, BIAS, AR1 = (0.03, 0.02, 0.05, 0.04), (0.01, 0.0, 0.02, 0.0), (0.6, 0.3, 0.8, 0.5)


def known_model(**overrides) -> dn.CalibratedStreamModel:
    values = {"error_quantiles": tuple(gaussian_quantiles(s, b) for s, b in zip(STD, BIAS)), "error_ar1": AR1,
              "error_height_exponent": (0.0, 0.0, 0.0, 0.0), "reference_height": 100.0,
              "miss_intercept": float(logit(0.2)), "miss_log_height": 0.0, "miss_knots": (), "miss_hinges": (),
              "miss_occlusion": 0.0, "miss_persistence": 0.7,
              "true_score_quantiles": tuple(float(np.clip(0.7 + 0.1 * z, 0.05, 1.0)) for z in dn.Z_GRID),
              "true_score_ar1": 0.5, "false_positives_per_frame": 2.0, "false_positive_dispersion": 1.8,
              "false_positive_rows": background_rows(np.random.default_rng(1))}
    values.update(overrides)
    return dn.CalibratedStreamModel(**values)


def scene(frames: int = 300, seed: int = 0, visibility: bool = False) -> dict:
    """
    Return a ground truth of 20 cells of a 1920 x 1080 frame, each with one walking box at a time, never overlapping.

    Each cell hosts identity k for the first half and k + 20 for the second (identities end and begin); heights
    log-uniform in 30..240 px; ``visibility`` a slow random value in [0.2, 1] per box, else all ones.
    """
    rng = np.random.default_rng(seed)
    cells = np.array([(x * 384.0, y * 270.0) for x in range(5) for y in range(4)])
    heights = np.exp(rng.uniform(np.log(30), np.log(240), 40))
    phase = rng.uniform(0, 2 * np.pi, 40)
    out = {}
    for frame in range(1, frames + 1):
        ids = np.arange(20) + (20 if frame > frames // 2 else 0)
        h = np.minimum(heights[ids], 250.0)
        w = 0.4 * h
        x = cells[:, 0] + 10 + (370 - w) * (0.5 + 0.45 * np.sin(frame / 40.0 + phase[ids]))
        y = cells[:, 1] + 10 + (255 - h) * 0.5
        vis = (0.6 + 0.4 * np.sin(frame / 25.0 + 3 * phase[ids])) if visibility else np.ones(20)
        out[frame] = (ids, np.c_[x, y, x + w, y + h], np.clip(vis, 0.0, 1.0))
    return out


# --------------------------------------------------------------------------- matching and helpers

def test_hungarian_matching_beats_greedy_on_a_hand_built_frame():
    # GT A and B side by side; detection 1 overlaps A most and B enough, detection 2 overlaps only A. Greedy
    # would leave B unmatched; the assignment matches A-2 and B-1. A third detection far away is a false positive.
    gt = np.array([[0.0, 0.0, 10.0, 20.0], [4.0, 0.0, 14.0, 20.0]])
    det = np.array([[1.0, 0.0, 11.0, 20.0], [-2.0, 0.0, 8.0, 20.0], [100.0, 100.0, 110.0, 120.0]])
    iou = iou_matrix(gt, det)
    assert iou[0, 0] > iou[1, 0] >= 0.5 and iou[0, 1] >= 0.5 and iou[1, 1] < 0.5  # the premise
    rows, cols = dn.match_frame(gt, det)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 1), (1, 0)]
    # class-aware: a detection of another class is no match
    rows, cols = dn.match_frame(gt, det, np.array([0, 2]), np.array([0, 0, 0]))
    assert rows.tolist() == [0] and cols.tolist() in ([0], [1])
    # below the threshold: nothing
    assert len(dn.match_frame(gt[:1], gt[:1] + [6.0, 0.0, 6.0, 0.0])[0]) == 0


def test_measure_counts_and_errors_on_hand_built_frames():
    gt = {1: (np.array([7, 8]), np.array([[0.0, 0.0, 50.0, 100.0], [200.0, 0.0, 250.0, 100.0]]), np.ones(2)),
          2: (np.array([7, 8]), np.array([[0.0, 0.0, 50.0, 100.0], [200.0, 0.0, 250.0, 100.0]]), np.ones(2))}
    shifted = np.array([[2.0, 1.0, 52.0, 101.0]])  # centre +2 px, +1 px on a 100 px box: 0.02, 0.01
    det = {1: Detections(np.r_[shifted, [[600.0, 0.0, 650.0, 100.0]]], np.array([0.9, 0.3]), np.zeros(2)),
           2: Detections(shifted, np.array([0.8]), np.zeros(1))}
    stats = dn.measure(gt, det, frames=[1, 2, 3])
    assert stats.counts["matched"] == 2 and stats.counts["missed"] == 2 and stats.counts["false_positives"] == 1
    assert stats.box_error["x"]["bias"] == pytest.approx(0.02) and stats.box_error["y"]["bias"] == pytest.approx(0.01)
    assert stats.box_error["log_w"]["bias"] == pytest.approx(0.0, abs=1e-12)
    assert stats.miss["markov"]["p_miss_given_miss"] == 1.0 and stats.miss["markov"]["p_miss_given_hit"] == 0.0
    assert stats.false_positives["per_frame_mean"] == pytest.approx(1 / 3)  # frame 3 has nothing and counts
    assert stats.counts["error_pairs"] == 1 and stats.counts["transitions"] == 2
    np.testing.assert_allclose(dn.box_errors(gt[1][1][:1], shifted), [[0.02, 0.01, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(dn.apply_box_errors(gt[1][1][:1], np.array([[0.02, 0.01, 0.0, 0.0]])), shifted)


def test_occlusion_by_nearer_boxes():
    far = [0.0, 0.0, 10.0, 10.0]
    near = [5.0, 2.0, 20.0, 30.0]  # bottom edge lower: covers the right half of the far box below y = 2
    occlusion = dn.nearer_box_occlusion(np.array([far, near]))
    assert occlusion[0] == pytest.approx(0.5 * 0.8, abs=0.02) and occlusion[1] == 0.0
    truth = {1: (np.array([1, 2]), np.array([far, near]), np.ones(2))}
    assert dn.occlusion_source(truth) == "boxes"
    assert dn.occlusion_source({1: (np.array([1]), np.array([far]), np.array([0.5]))}) == "visibility"


def test_bivariate_normal_cdf_against_scipy():
    from scipy.stats import multivariate_normal

    h, k = np.array([-1.2, 0.3, 1.5, -0.8]), np.array([-0.5, 0.3, -2.0, -0.8])
    for rho in (0.0, 0.5, 0.95):
        expected = [multivariate_normal.cdf([a, b], cov=[[1, rho], [rho, 1]]) for a, b in zip(h, k)]
        np.testing.assert_allclose(dn.bivariate_normal_cdf(h, k, rho), expected, atol=2e-5)


# --------------------------------------------------------------------------- known parameters recovered

def test_known_parameters_are_recovered_from_a_simulated_stream():
    truth = scene()
    model = known_model()
    stats = dn.measure(truth, dn.simulate(truth, model, np.random.default_rng(3)), frames=range(1, 301))
    assert stats.counts["matched"] > 3500
    for component, std, bias, ar1 in zip(dn.COMPONENTS, STD, BIAS, AR1):
        error = stats.box_error[component]
        assert error["robust_std"] == pytest.approx(std, rel=0.1), component
        assert error["std"] == pytest.approx(std, rel=0.1), component
        assert error["bias"] == pytest.approx(bias, abs=0.2 * std), component
        assert error["ar1"] == pytest.approx(ar1, abs=0.06), component
        assert abs(error["height_exponent"]) < 0.1, component
    # misses: constant rate 0.2, a latent AR(1) of 0.7 -> the two-state chain's probabilities
    q = float(ndtri(0.2))
    both = float(dn.bivariate_normal_cdf(np.array([q]), np.array([q]), 0.7)[0])
    markov = stats.miss["markov"]
    assert stats.miss["rate"] == pytest.approx(0.2, abs=0.03)
    assert markov["p_miss_given_miss"] == pytest.approx(both / 0.2, abs=0.06)
    assert markov["p_miss_given_hit"] == pytest.approx((0.2 - both) / 0.8, abs=0.015)
    assert stats.miss["persistence"] == pytest.approx(0.7, abs=0.08)
    assert abs(stats.miss["logistic"]["log_height"]) < 3 * stats.miss["logistic"]["se_log_height"] + 0.05
    # false positives: negative binomial, mean 2 and variance / mean 1.8
    fp = stats.false_positives
    assert fp["per_frame_mean"] == pytest.approx(2.0, rel=0.1)
    assert fp["dispersion"] == pytest.approx(1.8, abs=0.35)
    assert fp["near_fraction"] < 0.25  # background rows: near a GT box only by chance
    assert 0.3 <= fp["scores"]["q5"] and fp["scores"]["q95"] <= 0.6
    # true scores: the quantile function and its AR(1)
    assert stats.true_scores["q50"] == pytest.approx(0.7, abs=0.02) and stats.true_scores["ar1"] == pytest.approx(
        0.5, abs=0.07)


def test_a_poisson_stream_and_a_scaled_one():
    truth = scene(200)
    poisson = known_model(false_positive_dispersion=1.0, miss_persistence=0.0, false_positives_per_frame=1.0)
    stats = dn.measure(truth, dn.simulate(truth, poisson, np.random.default_rng(4)), frames=range(1, 201))
    assert stats.false_positives["dispersion"] == pytest.approx(1.0, abs=0.25)
    assert stats.miss["markov"]["p_miss_given_miss"] == pytest.approx(0.2, abs=0.05)  # no persistence: i.i.d.
    assert stats.miss["persistence"] < 0.1
    scaled = poisson.scaled(miss_ratio=0.5, jitter_ratio=2.0, false_positive_ratio=0.5)
    again = dn.measure(truth, dn.simulate(truth, scaled, np.random.default_rng(5)), frames=range(1, 201))
    assert again.miss["rate"] == pytest.approx(0.1, abs=0.02)
    assert again.box_error["x"]["robust_std"] == pytest.approx(2 * STD[0], rel=0.1)
    assert again.false_positives["per_frame_mean"] == pytest.approx(0.5, rel=0.15)
    relative = dn.relative_statistics(again, stats)
    assert relative["miss_rate_ratio"] == pytest.approx(0.5, abs=0.12)
    assert relative["jitter_ratio_x"] == pytest.approx(2.0, rel=0.12)


def test_the_model_of_a_measurement_reproduces_it():
    # A stream with size- and occlusion-dependent misses, errors growing for small boxes and near false positives:
    # measured, turned into a model, simulated with another seed and measured again, within sampling error.
    truth = scene(400, seed=1, visibility=True)
    rng = np.random.default_rng(2)
    near_rows = tuple((rng.uniform(0.3, 0.9), 0.0, 1.0, 1.0, 0.0, -0.9, rng.normal(0.0, 0.3), rng.normal(0.3, 0.1),
                       rng.normal(-0.3, 0.2), rng.normal(-0.4, 0.2)) for _ in range(40))
    source = known_model(miss_intercept=2.0, miss_log_height=-0.8, miss_occlusion=2.5,
                         error_height_exponent=(-0.4, -0.3, 0.0, 0.0),
                         false_positive_rows=background_rows(np.random.default_rng(3)) + near_rows)
    frames = range(1, 401)
    first = dn.measure(truth, dn.simulate(truth, source, np.random.default_rng(6)), frames=frames)
    assert first.miss["occlusion_source"] == "visibility"
    assert first.box_error["x"]["height_exponent"] == pytest.approx(-0.4, abs=0.1)
    assert first.miss["logistic"]["occlusion"] == pytest.approx(2.5, abs=3 * first.miss["logistic"]["se_occlusion"])
    model = dn.CalibratedStreamModel.from_statistics(first)
    second = dn.measure(truth, dn.simulate(truth, model, np.random.default_rng(7)), frames=frames)
    for component in dn.COMPONENTS:
        a, b = first.box_error[component], second.box_error[component]
        assert b["robust_std"] == pytest.approx(a["robust_std"], rel=0.1), component
        assert b["ar1"] == pytest.approx(a["ar1"], abs=0.06), component
        assert b["height_exponent"] == pytest.approx(a["height_exponent"], abs=0.1), component
    assert second.miss["rate"] == pytest.approx(first.miss["rate"], abs=0.03)
    for key in ("log_height", "occlusion"):
        se = math.hypot(first.miss["logistic"][f"se_{key}"], second.miss["logistic"][f"se_{key}"])
        assert second.miss["logistic"][key] == pytest.approx(first.miss["logistic"][key], abs=3.5 * se), key
    for key, tolerance in (("p_miss_given_miss", 0.05), ("p_miss_given_hit", 0.02)):
        assert second.miss["markov"][key] == pytest.approx(first.miss["markov"][key], abs=tolerance), key
    fp_a, fp_b = first.false_positives, second.false_positives
    assert fp_b["per_frame_mean"] == pytest.approx(fp_a["per_frame_mean"], rel=0.12)
    assert fp_b["near_fraction"] == pytest.approx(fp_a["near_fraction"], abs=0.08)
    assert second.true_scores["q50"] == pytest.approx(first.true_scores["q50"], abs=0.02)


def test_model_and_statistics_serialise():
    truth = scene(60)
    stats = dn.measure(truth, dn.simulate(truth, known_model(), np.random.default_rng(0)))
    model = dn.CalibratedStreamModel.from_statistics(stats)
    text = json.dumps(model.to_dict())
    assert json.dumps(dn.CalibratedStreamModel.from_dict(json.loads(text)).to_dict()) == text
    again = dn.NoiseStatistics.from_dict(json.loads(json.dumps(stats.to_dict())))
    assert again.counts == stats.counts and again.miss["logistic"] == stats.miss["logistic"]
    # what the lead swaps in: the frames asked for, each a Detections labelled with the stream
    stream = dn.simulate(truth, model, np.random.default_rng(1), stream=2, frames=range(1, 65))
    assert sorted(stream) == list(range(1, 65)) and all((d.streams == 2).all() for d in stream.values())
    assert len(stream[64]) == len(stream[64].scores) and not any(
        ((d.scores < 0) | (d.scores > 1)).any() for d in stream.values())


# --------------------------------------------------------------------------- DAWN clip identities

def test_clip_identities_are_the_still_rows_the_boxes_come_from():
    from cadenet_bag.moving_clips import ClipMotion, crop_windows, transform_ground_truth, window_affine

    width, height = 1280, 720
    rng = np.random.default_rng(0)
    frames, truth, index = [], [], 0
    for clip in range(6):
        corner = rng.uniform([0, 0], [width - 120, height - 80], (12, 2))
        corner[:3, 0] = [2.0, width - 70.0, 600.0]  # at the borders: cut and dropped as the crop zooms in
        size = rng.uniform([20, 15], [120, 80], (12, 2))
        still = np.c_[corner, np.minimum(corner + size, [width, height])]
        # the row index rides in the scores, which transform_ground_truth keeps for the boxes it keeps
        boxes = Detections(still, np.arange(12, dtype=np.float32), rng.choice([0, 2, 7], 12))
        motion = ClipMotion(seconds=1.0, zoom=1.3, pan=0.08, shake=2.0)
        for frame, window in enumerate(crop_windows(motion, width, height, 10, rng)):
            kept = transform_ground_truth(boxes, window_affine(window, width, height), width, height, motion)
            frames.append(ClipFrame(index, index, f"still-{clip}#{frame:03d}", kept))
            truth.append(kept.scores.astype(int))
            index += 1
    identities, counts = dn.clip_identities(frames)
    for frame, rows in zip(frames, truth):
        clip = int(frame.name.split("-")[1].split("#")[0])
        first = truth[10 * clip]  # the first frame of the clip is the whole still
        np.testing.assert_array_equal(identities[frame.index], 10000 * clip + np.searchsorted(first, rows))
    assert counts["order_violations"] == 0 and counts["new"] == 0 and counts["clipped"] > 0


def test_absent_sources_give_none(tmp_path):
    assert dn.mot15_statistics(tmp_path) is None
    assert dn.dawn_clip_statistics(tmp_path / "events.pkl") is None


# --------------------------------------------------------------------------- real data

@pytest.mark.skipif(not (shared_root() / "mot" / "MOT15" / "TUD-Campus" / "gt" / "gt.txt").is_file(),
                    reason=f"needs the MOT15 TUD sequences (gt + det) under {shared_root() / 'mot'}")
def test_mot15_tud_faster_rcnn_statistics_are_plausible_and_the_model_reproduces_them():
    ground_truth, detections, frames, names = dn.mot15_data()
    stats = dn.measure(ground_truth, detections, frames=frames)
    assert names == ["TUD-Campus", "TUD-Stadtmitte"] and stats.counts["matched"] > 800
    for component in ("x", "y"):
        assert 0.005 < stats.box_error[component]["robust_std"] < 0.1
        assert 0.2 < stats.box_error[component]["ar1"] < 0.95  # real errors persist over frames
    assert 0.05 < stats.miss["rate"] < 0.5 and stats.miss["logistic"]["occlusion"] > 0  # occluded: missed more
    assert stats.miss["markov"]["p_miss_given_miss"] > 3 * stats.miss["markov"]["p_miss_given_hit"]
    assert 0.05 < stats.false_positives["per_frame_mean"] < 5
    assert stats.true_scores["q50"] > stats.false_positives["scores"]["q50"]
    check = dn.check_model(stats, ground_truth, frames, False, seed=1)
    for component in dn.COMPONENTS:
        assert check.box_error[component]["robust_std"] == pytest.approx(stats.box_error[component]["robust_std"],
                                                                         rel=0.15)
    assert check.miss["rate"] == pytest.approx(stats.miss["rate"], abs=0.05)
    assert check.false_positives["per_frame_mean"] == pytest.approx(stats.false_positives["per_frame_mean"], rel=0.35)


@pytest.mark.skipif(not EVENTS.is_file(), reason=f"needs a recorded clip run at {EVENTS} "
                    "(evaluate_clips --split even --rates 10 --save-events --run clip_even_fast)")
def test_dawn_clip_statistics_are_plausible():
    streams = dn.dawn_clip_statistics(EVENTS)
    safety, quality = streams["safety"], streams["quality detector"]
    counts = safety.notes["identity_counts"]
    assert counts["order_violations"] == 0 and counts["exact"] > 0.8 * safety.counts["ground_truth_boxes"]
    for stats in (safety, quality):
        assert 0.005 < stats.box_error["x"]["robust_std"] < 0.1 and stats.box_error["x"]["ar1"] > 0.3
        assert 0.1 < stats.miss["rate"] < 0.9
        assert stats.box_error["x"]["height_exponent"] < 0  # small boxes jitter more, in box heights
    assert quality.miss["rate"] < safety.miss["rate"]  # the quality stream's purpose


@pytest.mark.parametrize("share", [0.0, 0.8])
def test_two_streams_given_one_shared_generator_err_alike_by_the_share(share):
    truth = scene(200)
    model = known_model(false_positives_per_frame=0.0)
    frames = range(1, 201)

    def stream(seed, label):
        return dn.simulate(truth, model, np.random.default_rng(seed), stream=label, frames=frames,
                           miss_rng=np.random.default_rng(7), shared_rng=np.random.default_rng(8), shared_error=share)

    first, second = stream(1, 1), stream(2, dn.STREAM_QUALITY)
    correlations = dn.error_correlation(truth, first, second, frames, class_aware=False)
    assert np.allclose(correlations, share, atol=0.1)  # the raw streams' errors correlate by the share
