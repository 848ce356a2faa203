"""
Known-answer tests of the KTT (cadenet_tracker.tracker).

Identities, time-based prediction and death, late-detection fusion (projection and history), resets, and the batched
Kalman filter.
"""
import numpy as np
import pytest

from cadenet_common.detections import Detections
from cadenet_tracker.tracker import (boxes_to_measurements, kalman_predict, kalman_update, make_config,
                                     measurement_noise, PRESETS, process_noise, states_to_boxes, TemporalTracker,
                                     TrackerConfig, transition_matrix)

FPS = 25.0
PERIOD = 1.0 / FPS


def box(cx, cy, w=40.0, h=100.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(*boxes, score=0.99):
    return Detections(boxes=np.array(boxes, np.float64).reshape(-1, 4), scores=np.full(len(boxes), score),
                      class_ids=np.zeros(len(boxes), np.int32))


def tracker(preset="tuned", **overrides):
    return TemporalTracker(make_config(preset, frame_period=PERIOD, **overrides))


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_constant_velocity_box_keeps_one_id(preset):
    t = tracker(preset)
    ids = set()
    for i in range(40):
        out = t.update(i * PERIOD, dets(box(100 + 3.0 * i, 200)))
        ids.update(out.ids.tolist())
    assert ids == {1}
    assert len(t) == 1
    # 3 px per frame at 25 fps = 75 px/s, and the box is where the detection is.
    assert out.velocities[0, 0] == pytest.approx(75.0, abs=5.0)
    assert out.velocities[0, 1] == pytest.approx(0.0, abs=3.0)
    np.testing.assert_allclose(out.boxes[0], box(100 + 3.0 * 39, 200), atol=2.0)


def test_two_crossing_boxes_keep_their_ids():
    # Two boxes on the same line pass through each other; while they overlap the detector sees only
    # the front one. The velocities carry each track through, so each keeps its id on its own side.
    t = tracker()
    first = {}
    for i in range(40):
        xa, xb = 100 + 8.0 * i, 420 - 8.0 * i  # they meet at frame 20
        visible = [box(xa, 200)] if abs(xa - xb) < 20 else [box(xa, 200), box(xb, 204)]
        out = t.update(i * PERIOD, dets(*visible))
        if abs(xa - xb) < 60 or i < 3:  # ambiguous while they overlap; tuned reports from 3 hits on
            continue
        centres = (out.boxes[:, 0] + out.boxes[:, 2]) / 2
        for name, x in (("a", xa), ("b", xb)):
            nearest = out.ids[np.argmin(np.abs(centres - x))]
            assert abs(centres[out.ids == nearest][0] - x) < 10
            first.setdefault(name, nearest)
            assert nearest == first[name], f"frame {i}: {name} became track {nearest}"
    assert first["a"] != first["b"]
    assert set(out.ids.tolist()) == {first["a"], first["b"]}


def test_box_unseen_for_more_than_max_age_dies():
    max_age = 3
    t = tracker(max_age=max_age, late_fusion="ignore")
    for i in range(5):
        t.update(i * PERIOD, dets(box(100, 100)))
    for missed in range(1, max_age + 1):
        t.update((4 + missed) * PERIOD, dets())
        assert len(t) == 1, f"died after only {missed} missed frames"
    t.update((4 + max_age + 1) * PERIOD, dets())
    assert len(t) == 0


def test_death_is_in_time_not_in_calls():
    # One call after a long silence kills the track, though it is a single missed update.
    t = tracker(max_age=3, late_fusion="ignore")
    for i in range(5):
        t.update(i * PERIOD, dets(box(100, 100)))
    t.update(4 * PERIOD + 10 * PERIOD, dets())
    assert len(t) == 0


def test_dt_from_stamps_changes_the_prediction():
    fast, slow = tracker(), tracker()
    n = 40
    for i in range(n):
        d = dets(box(100 + 4.0 * i, 100))
        fast.update(i * 0.04, d)
        slow.update(i * 0.08, d)
    # Same detections: 4 px per 40 ms is 100 px/s, per 80 ms 50 px/s; both predicted 40 ms ahead.
    _, fast_box = fast.predict_boxes((n - 1) * 0.04 + 0.04)
    _, slow_box = slow.predict_boxes((n - 1) * 0.08 + 0.04)
    fast_dx = (fast_box[0, 0] + fast_box[0, 2]) / 2 - (100 + 4.0 * (n - 1))
    slow_dx = (slow_box[0, 0] + slow_box[0, 2]) / 2 - (100 + 4.0 * (n - 1))
    assert fast_dx == pytest.approx(4.0, abs=0.5)
    assert slow_dx == pytest.approx(2.0, abs=0.3)


def test_dropped_frame_is_a_longer_prediction():
    t = tracker()
    for i in range(10):
        t.update(i * PERIOD, dets(box(100 + 8.0 * i, 100)))
    # Frames 10 and 11 are dropped; frame 12 is where constant velocity puts it.
    out = t.update(12 * PERIOD, dets(box(100 + 8.0 * 12, 100)))
    assert out.ids.tolist() == [1]
    assert out.hits[0] == 11


def _late_scenario(mode, k=3, **overrides):
    """
    One box moving right.

    The safety stream misses frame 10, the quality stream's detection of frame 10 arrives k frames late. Returns
    (tracker, TrackSet at frame 10 + k, late box).
    """
    t = tracker(late_fusion=mode, **overrides)
    late_box = box(100 + 5.0 * 10 + 2.0, 200)  # a little ahead of where safety would have put it
    out = None
    for i in range(10 + k + 1):
        if i == 10 + k:
            t.add_late(10 * PERIOD, dets(late_box, score=0.6))
        safety = dets() if i == 10 else dets(box(100 + 5.0 * i, 200))
        out = t.update(i * PERIOD, safety)
    return t, out, late_box


@pytest.mark.parametrize("mode", ["projection", "history"])
def test_late_detection_updates_the_live_track(mode):
    t, out, _ = _late_scenario(mode)
    _, ignored, _ = _late_scenario("ignore")
    assert out.late_fused == 1
    assert out.mean_late_lag == pytest.approx(3 * PERIOD)
    assert out.ids.tolist() == [1], "the late detection must not start a new track"
    assert len(t) == 1
    assert out.hits[0] == ignored.hits[0] + 1
    assert out.updated_by[0] & 2, "quality bit set"
    assert out.updated_by[0] & 1, "and the safety bit of the same update"
    assert out.confidences[0] < ignored.confidences[0], "the 0.6 score entered the smoothed confidence"
    assert not np.allclose(out.boxes[0], ignored.boxes[0]), "the state moved"


def test_history_mode_equals_on_time_delivery():
    """
    The out-of-sequence update re-runs the filter.

    With the same measurements the state is the one of a tracker that had the quality detections on time.
    """
    rng = np.random.default_rng(3)
    truth = [box(100 + 5.0 * i, 200 + 1.0 * i) for i in range(30)]
    safety = [dets(np.array(b) + rng.normal(0, 2, 4)) if i % 4 else dets() for i, b in enumerate(truth)]
    quality = [dets(np.array(b) + rng.normal(0, 1, 4), score=0.8) for b in truth]
    results = {}
    for k in (0, 3):
        t = tracker(late_fusion="history", late_grace=False, max_age=10)
        for i in range(len(truth) + 3):
            if 0 <= i - k < len(truth):
                t.add_late((i - k) * PERIOD, quality[i - k])
            t.update(i * PERIOD, safety[i] if i < len(truth) else dets())
        results[k] = t
    assert results[0].ids.tolist() == results[3].ids.tolist() == [1]
    np.testing.assert_allclose(results[3].x, results[0].x, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(results[3].P, results[0].P, rtol=1e-9, atol=1e-6)
    assert results[3].hits.tolist() == results[0].hits.tolist()


def test_history_mode_tracks_born_later_do_not_take_older_detections():
    t = tracker(late_fusion="history")
    for i in range(5):
        t.update(i * PERIOD, dets(box(100, 100)) if i >= 3 else dets())  # born at frame 3
    t.add_late(1 * PERIOD, dets(box(100, 100)))  # the same place, but from frame 1
    out = t.update(5 * PERIOD, dets(box(100, 100)))
    assert out.late_fused == 0
    assert out.ids.tolist() == [1]


def test_ignore_mode_does_not_touch_tracks():
    plain = tracker(late_fusion="ignore")
    buffered = tracker(late_fusion="ignore")
    for i in range(15):
        d = dets(box(100 + 5.0 * i, 200)) if i != 7 else dets()
        if i >= 2:
            buffered.add_late((i - 2) * PERIOD, dets(box(300, 300), box(100 + 5.0 * (i - 2), 200)))
        a, b = plain.update(i * PERIOD, d), buffered.update(i * PERIOD, d)
        assert b.late_fused == 0
        assert a.ids.tolist() == b.ids.tolist()
        np.testing.assert_array_equal(a.boxes, b.boxes)
        np.testing.assert_array_equal(a.hits, b.hits)
    assert buffered.late_dropped_total == 2 * 13


def test_stamps_going_backwards_reset_the_tracker():
    t = tracker(report_min_hits=1)
    for i in range(5):
        t.update(10.0 + i * PERIOD, dets(box(100, 100)))
    out = t.update(2.0, dets(box(300, 300)))
    assert out.reset and t.resets == 1
    assert out.ids.tolist() == [2], "a fresh track, and ids are never reused"
    assert out.ages[0] == 0.0
    out = t.update(2.0 + PERIOD, dets(box(300, 300)))
    assert not out.reset and out.ids.tolist() == [2]


def test_unmatched_late_detections_birth_only_if_configured():
    for births, expected in ((False, 1), (True, 2)):
        t = tracker(late_fusion="history", late_births=births)
        for i in range(5):
            t.update(i * PERIOD, dets(box(100, 100)))
        t.add_late(3 * PERIOD, dets(box(400, 400)))
        t.update(5 * PERIOD, dets(box(100, 100)))
        assert len(t) == expected


def test_late_detections_older_than_the_history_are_dropped():
    t = tracker(late_fusion="history", history_duration=0.2)
    for i in range(20):
        t.update(i * PERIOD, dets(box(100, 100)))
    t.add_late(2 * PERIOD, dets(box(100, 100)))
    out = t.update(20 * PERIOD, dets(box(100, 100)))
    assert out.late_fused == 0 and out.late_dropped == 1


def test_invalid_boxes_are_ignored():
    t = tracker(report_min_hits=1)
    bad = Detections(boxes=[[10, 10, 5, 50], [np.nan, 0, 10, 10], [0, 0, 20, 50]], scores=[0.9, 0.9, 0.9],
                     class_ids=[0, 0, 0])
    out = t.update(0.0, bad)
    assert len(out) == 1 and out.invalid_detections == 2
    t.add_late(0.0, bad)
    assert t.update(PERIOD, dets(box(10, 25, 20, 50))).invalid_detections == 2


def test_class_is_the_majority_of_matched_detections():
    t = tracker()
    for i, class_id in enumerate([2, 2, 7, 2, 7]):
        out = t.update(i * PERIOD, Detections(boxes=[box(100, 100)], scores=[0.9], class_ids=[class_id]))
    assert out.class_ids.tolist() == [2]
    t = tracker(class_policy="last")
    for i, class_id in enumerate([2, 2, 7, 2, 7]):
        out = t.update(i * PERIOD, Detections(boxes=[box(100, 100)], scores=[0.9], class_ids=[class_id]))
    assert out.class_ids.tolist() == [7]


def test_confidence_is_smoothed_with_alpha():
    t = tracker(confidence_alpha=0.7, report_min_hits=1, birth_min_score=0.0)
    t.update(0.0, dets(box(100, 100), score=0.5))
    out = t.update(PERIOD, dets(box(100, 100), score=1.0))
    assert out.confidences[0] == pytest.approx(0.7 * 1.0 + 0.3 * 0.5)


def test_paper_preset_is_the_papers_constants():
    paper = PRESETS["paper"]
    assert (paper.iou_threshold, paper.min_hits, paper.max_age, paper.confidence_alpha) == (0.3, 1, 3, 0.7)
    assert paper.late_fusion == "projection"
    with pytest.raises(ValueError):
        TrackerConfig(late_fusion="sometimes")
    with pytest.raises(ValueError):
        TrackerConfig(iou_threshold=1.5)


def test_batched_kalman_agrees_with_filterpy():
    filterpy = pytest.importorskip("filterpy.kalman")
    config = PRESETS["tuned"]
    rng = np.random.default_rng(0)
    n = 5
    x = np.c_[rng.uniform(0, 500, (n, 2)), rng.uniform(0.3, 0.6, n), rng.uniform(50, 200, n),
              rng.normal(0, 50, (n, 2)), rng.normal(0, 0.05, n)]
    A = rng.normal(0, 1, (n, 7, 7))
    P = A @ A.transpose(0, 2, 1) + np.eye(7)
    dt = 0.07
    z = x[:, :4] + rng.normal(0, 2, (n, 4))
    xp, Pp = kalman_predict(x, P, dt, config)
    R = measurement_noise(config, xp[:, 3], 1.0)
    xu, Pu = kalman_update(xp, Pp, z, R)
    Q = process_noise(config, x[:, 3], dt)
    for i in range(n):
        kf = filterpy.KalmanFilter(dim_x=7, dim_z=4)
        kf.x, kf.P = x[i].copy(), P[i].copy()
        kf.F, kf.Q = transition_matrix(dt), np.diag(Q[i])
        kf.H = np.eye(4, 7)
        kf.predict()
        np.testing.assert_allclose(xp[i], kf.x, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(Pp[i], kf.P, rtol=1e-10, atol=1e-9)
        kf.update(z[i], R=np.diag(R[i]))
        np.testing.assert_allclose(xu[i], kf.x, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(Pu[i], kf.P, rtol=1e-7, atol=1e-7)


def test_box_state_round_trip():
    boxes = np.array([[10, 20, 50, 120], [0, 0, 1, 2]], np.float64)
    np.testing.assert_allclose(states_to_boxes(boxes_to_measurements(boxes)), boxes)
