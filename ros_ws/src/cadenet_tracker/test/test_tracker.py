"""
Known-answer tests of the KTT (cadenet_tracker.tracker).

Identities, time-based prediction and death, late-detection fusion (projection and history), resets, and the batched
Kalman filter.
"""
import numpy as np
import pytest

from cadenet_common.detections import Detections, STREAM_FUSED, STREAM_SAFETY
from cadenet_tracker.config import make_config, PRESETS, TrackerConfig
from cadenet_tracker.kalman import (boxes_to_measurements, kalman_predict, kalman_update, measurement_noise,
                                    process_noise, states_to_boxes, transition_matrix)
from cadenet_tracker.tracker import TemporalTracker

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
    The out-of-sequence update brings the correction forward.

    With the same measurements the state is the one of a tracker that had the quality detections on time, to first
    order: a replaced measurement's change is carried through the gains the frames in between were updated with
    (the noise scales with the box height, which the on-time tracker knew a little better).
    """
    rng = np.random.default_rng(3)
    truth = [box(100 + 5.0 * i, 200 + 1.0 * i) for i in range(30)]
    safety = [dets(np.array(b) + rng.normal(0, 2, 4)) if i % 4 else dets() for i, b in enumerate(truth)]
    quality = [dets(np.array(b) + rng.normal(0, 1, 4), score=0.8) for b in truth]
    results = {}
    for k in (0, 3):
        t = tracker(late_fusion="history", late_grace=False, max_age=10, late_births=False)  # births: elsewhere
        for i in range(len(truth) + 3):
            if 0 <= i - k < len(truth):
                t.add_late((i - k) * PERIOD, quality[i - k])
            t.update(i * PERIOD, safety[i] if i < len(truth) else dets())
        results[k] = t
    assert results[0].tracks.ids.tolist() == results[3].tracks.ids.tolist() == [1]
    # px, of ~1 px noise
    np.testing.assert_allclose(results[3].tracks.x[:, :4], results[0].tracks.x[:, :4], rtol=1e-4, atol=0.02)
    np.testing.assert_allclose(results[3].tracks.x[:, 4:], results[0].tracks.x[:, 4:], rtol=1e-3, atol=0.05)
    np.testing.assert_allclose(results[3].tracks.P, results[0].tracks.P, rtol=1e-2)
    ignored = tracker(late_fusion="ignore", max_age=10)
    for i in range(len(truth) + 3):
        ignored.update(i * PERIOD, safety[i] if i < len(truth) else dets())
    assert np.abs(results[3].tracks.x[0, :2] - ignored.tracks.x[0, :2]).max() > 0.1, "the late detections changed it"
    assert results[3].tracks.hits.tolist() == results[0].tracks.hits.tolist()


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


def test_a_late_detection_starts_a_track_when_there_is_none_if_configured():
    for method in ("history", "projection"):
        for births, expected in ((False, 0), (True, 1)):
            t = tracker(late_fusion=method, late_births=births)
            for i in range(5):
                t.update(i * PERIOD, dets())
            t.add_late(3 * PERIOD, dets(box(400, 400)))
            t.update(5 * PERIOD, dets())
            assert len(t) == expected, (method, births)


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


# --------------------------------------------------------------------------- fusing only what is new

def _moving_scene(frames=20, n=3, seed=0):
    """Return per frame the safety detections of n boxes moving right, jittered."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(frames):
        boxes = [np.array(box(100 + 150 * j + 4.0 * i, 200 + 30 * j)) + rng.normal(0, 2, 4) for j in range(n)]
        out.append(dets(*boxes, score=0.9))
    return out


def _labelled(detections, stream):
    return Detections(detections.boxes.copy(), detections.scores.copy(), detections.class_ids.copy(), streams=stream)


@pytest.mark.parametrize("mode", ["history", "projection"])
@pytest.mark.parametrize("stream", [1, 2, 3], ids=["safety", "quality", "fused"])
@pytest.mark.parametrize("k", [0, 3])
def test_a_quality_array_equal_to_the_safety_array_changes_nothing(mode, stream, k):
    # The quality node republishes the safety boxes (labelled STREAM_SAFETY, or relabelled as quality when the
    # choice keeps the original frame): the tracker applied them on time; absorbing them again would count one
    # measurement twice and make the covariance overconfident.
    scene = _moving_scene()
    plain, fed = tracker(late_fusion=mode), tracker(late_fusion=mode)
    for i, detections in enumerate(scene):
        if i - k >= 0:
            fed.add_late((i - k) * PERIOD, _labelled(scene[i - k], stream))
        a, b = plain.update(i * PERIOD, detections), fed.update(i * PERIOD, detections)
        assert b.late_fused == 0 and (i < k or b.late_known == len(scene[i - k]))
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(plain.tracks.x, fed.tracks.x)
        np.testing.assert_array_equal(plain.tracks.P, fed.tracks.P)
        np.testing.assert_array_equal(a.hits, b.hits)


def test_a_fused_box_replaces_the_safety_measurement_of_its_frame():
    # The fused array's box of an object is that object's measurement at its stamp, seen better: it replaces the
    # safety measurement (one measurement per object and frame), so the covariance is the one of one measurement.
    scene = _moving_scene(n=1)
    k = 2
    shifted = [Detections(d.boxes + np.array([3.0, 0.0, 3.0, 0.0], np.float32), d.scores, d.class_ids, streams=3)
               for d in scene]
    plain, fed = tracker(), tracker()
    for i, detections in enumerate(scene):
        if i - k >= 0:
            fed.add_late((i - k) * PERIOD, shifted[i - k])
        a, b = plain.update(i * PERIOD, detections), fed.update(i * PERIOD, detections)
    assert b.late_fused == 1 and b.hits[0] == a.hits[0], "a replaced measurement is not a new hit"
    np.testing.assert_allclose(fed.tracks.P, plain.tracks.P, rtol=2e-2)  # not shrunk by a second measurement per frame
    assert fed.tracks.x[0, 0] - plain.tracks.x[0, 0] > 1.0, "the state follows the fused boxes, 3 px to the right"
    # A quality-only box (the safety stream missed the object there) is a new measurement: a hit, and P shrinks.
    missed = tracker()
    for i, detections in enumerate(scene):
        if i - k >= 0:
            missed.add_late((i - k) * PERIOD, _labelled(scene[i - k], 2))
        out = missed.update(i * PERIOD, detections if i % 3 else dets())
    skipped = tracker()
    for i, detections in enumerate(scene):
        skipped.update(i * PERIOD, detections if i % 3 else dets())
    assert out.hits[0] > skipped.tracks.hits[0]
    assert np.trace(missed.tracks.P[0]) < np.trace(skipped.tracks.P[0])


# --------------------------------------------------------------------------- camera motion

def _camera(i):
    """Return the motion of a camera panning 6 px per frame to the left and zooming 1 % per frame."""
    scale = 1.01
    return np.array([[scale, 0.0, (1 - scale) * 320 - 6.0], [0.0, scale, (1 - scale) * 240]])


def _panned_scene(frames=30):
    """Two static objects seen by a panning, zooming camera: (detections per frame, motion per frame)."""
    from cadenet_common.camera_motion import compose, IDENTITY, transform_points

    world = np.array([box(300, 200), box(420, 260)], np.float64)
    camera, out, motions = IDENTITY.copy(), [], []
    for i in range(frames):
        motion = _camera(i) if i else None
        if i:
            camera = compose(motion, camera)
        corners = transform_points(camera, world.reshape(-1, 2)).reshape(-1, 4)
        out.append(dets(*corners))
        motions.append(motion)
    return out, motions


def test_propagate_is_predict_then_camera_motion():
    from cadenet_tracker.projection import propagate, warp_states

    rng = np.random.default_rng(2)
    x = np.c_[rng.uniform(0, 500, (4, 2)), rng.uniform(0.3, 0.6, 4), rng.uniform(50, 200, 4),
              rng.normal(0, 50, (4, 2)), rng.normal(0, 0.05, 4)]
    A = rng.normal(0, 1, (4, 7, 7))
    P = A @ A.transpose(0, 2, 1) + np.eye(7)
    motion = np.array([[1.02, -0.01, 5.0], [0.01, 1.02, -3.0]])
    for heights in (True, False):
        config = make_config("tuned", camera_motion_scale=heights)
        expected = warp_states(*kalman_predict(x, P, 0.05, config), motion, heights)
        got = propagate(x, P, 0.05, config, motion)
        np.testing.assert_allclose(got[0], expected[0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(got[1], expected[1], rtol=1e-10, atol=1e-9)
        assert (got[0][:, 3] > x[:, 3]).all() == heights, "the camera's zoom scales the heights only if asked"


def test_camera_motion_keeps_the_tracks_on_static_objects():
    # Objects standing in the scene the camera pans and zooms over: their boxes scale with it (camera_motion_scale).
    scene, motions = _panned_scene()
    with_motion, without = tracker(camera_motion_scale=True), tracker()
    for i, detections in enumerate(scene):
        a = with_motion.update(i * PERIOD, detections, motions[i])
        without.update(i * PERIOD, detections)
    assert a.ids.tolist() == [1, 2], "one id per object under a moving camera"
    # The objects do not move: with the camera's motion taken out, their own velocity is about zero.
    assert np.abs(with_motion.tracks.x[:, 4:6]).max() < 5.0
    assert np.abs(without.tracks.x[:, 4]).max() > 50.0, "without it, the pan looks like the objects' motion"
    # A missed frame: the prediction of the compensated tracker is where the objects are.
    missed = len(scene) - 1
    predicted = tracker(camera_motion_scale=True)
    for i, detections in enumerate(scene[:missed]):
        predicted.update(i * PERIOD, detections, motions[i])
    predicted.update(missed * PERIOD, dets(), motions[missed])
    np.testing.assert_allclose(states_to_boxes(predicted.tracks.x), scene[missed].boxes, atol=2.0)


def test_late_corrections_are_brought_forward_through_the_camera_motion():
    # The out-of-sequence update re-runs the frames in between with their camera motion: the state is the one
    # on-time delivery gives (to first order), not one that forgot the camera moved.
    k = 3
    scene, motions = _panned_scene(33)
    rng = np.random.default_rng(5)
    quality = [_labelled(Detections(d.boxes + rng.normal(0, 1.5, d.boxes.shape), d.scores, d.class_ids), 2)
               for d in scene[:-k]]
    # Every 4th frame missed by the safety stream; the last k frames none (so every quality array has arrived).
    safety = [d if i % 4 and i < len(quality) else dets() for i, d in enumerate(scene)]
    results = {}
    for delay in (0, k):
        t = tracker(late_grace=False, max_age=10)
        for i in range(len(scene)):
            if 0 <= i - delay < len(quality):
                t.add_late((i - delay) * PERIOD, quality[i - delay])
            t.update(i * PERIOD, safety[i], motions[i])
        results[delay] = t
    assert results[0].tracks.ids.tolist() == results[k].tracks.ids.tolist() == [1, 2]
    np.testing.assert_allclose(results[k].tracks.x[:, :4], results[0].tracks.x[:, :4], rtol=1e-3, atol=0.05)
    np.testing.assert_allclose(results[k].tracks.P, results[0].tracks.P, rtol=2e-2)


# --------------------------------------------------------------------------- scene changes

def test_a_scene_change_ends_every_track_and_confident_detections_are_reported_at_once():
    t = tracker(scene_start_min_score=0.6)
    for i in range(5):
        out = t.update(i * PERIOD, dets(box(100, 100)))
    assert out.ids.tolist() == [1]
    t.add_late(3 * PERIOD, dets(box(100, 100)))  # late evidence of the old scene
    new = Detections(boxes=[box(102, 100), box(400, 300), box(600, 300)], scores=[0.9, 0.7, 0.4],
                     class_ids=[0, 0, 0])
    out = t.update(5 * PERIOD, new, new_scene=True)
    assert out.new_scene and t.scene_changes == 1
    assert 1 not in out.ids.tolist(), "no association across a scene change, even at the same place"
    assert sorted(out.ids.tolist()) == [2, 3], "confident detections of the first frame are reported at once"
    assert out.late_dropped == 1, "late detections of the old scene are not fused"
    out = t.update(6 * PERIOD, new)
    assert sorted(out.ids.tolist()) == [2, 3], "no new scene: the 0.4 box waits for its confirmation"


def test_every_frame_a_new_scene_reports_the_detections():
    # DAWN: unrelated stills. Each frame's detections (from the scene start score) are the tracks.
    t = tracker()
    rng = np.random.default_rng(0)
    for i in range(10):
        boxes = [box(*rng.uniform(100, 500, 2)) for _ in range(3)]
        out = t.update(i * 0.1, Detections(boxes=boxes, scores=[0.3, 0.6, 0.9], class_ids=[2, 2, 7]), new_scene=True)
        np.testing.assert_allclose(np.sort(out.boxes, axis=0), np.sort(np.array(boxes), axis=0), atol=1e-4)
        assert sorted(out.class_ids.tolist()) == [2, 2, 7]


# --------------------------------------------------------------------------- what the quality stream says

def test_reports_follow_what_the_quality_stream_saw():
    k = 2
    scene = _moving_scene(frames=25, n=2)
    t = tracker(report_max_quality_misses=3, coast_max_quality_misses=1)
    for i, detections in enumerate(scene):
        if i - k >= 0:
            # The quality stream sees only object 0 (object 1 is a false safety track).
            seen = scene[i - k].select(np.array([0]))
            t.add_late((i - k) * PERIOD, Detections(seen.boxes + 0.5, seen.scores, seen.class_ids, streams=2))
        out = t.update(i * PERIOD, detections)
    assert out.ids.tolist() == [1], "the track the quality stream keeps missing is not reported"
    assert t.tracks.quality_misses[0] == 0 and t.tracks.quality_misses[1] >= 3
    # Coasting: a track the quality stream saw in its newest frame is reported while the safety stream misses it.
    out = t.update(len(scene) * PERIOD, dets(), None)
    assert 1 in out.ids.tolist()


def test_a_track_back_from_hiding_is_reported_while_the_quality_stream_still_shows_it_hidden():
    # Object 1 is hidden from both streams for 6 frames, then the safety stream finds it again. The quality stream's
    # frames come 4 frames late, so for a while its newest frames are the hidden ones: 3+ misses in a row, none of
    # which contradicted the safety stream (it missed the object there too). The track is reported at once; a track
    # the safety stream detects in frames where the quality stream misses it (a false track) is not.
    k = 4
    scene = _moving_scene(frames=40, n=3)
    hidden = range(10, 16)
    shown = [d.select(np.array([0, 2])) if i in hidden else d for i, d in enumerate(scene)]
    t = tracker(report_max_quality_misses=3, coast_max_quality_misses=1)
    back = []
    for i, detections in enumerate(shown):
        if i - k >= 0:
            seen = shown[i - k]
            keep = np.arange(len(seen)) < len(seen) - 1  # the last object (2) is a false safety track
            seen = seen.select(keep)
            t.add_late((i - k) * PERIOD, Detections(seen.boxes + 0.5, seen.scores, seen.class_ids, streams=2))
        out = t.update(i * PERIOD, detections)
        if i >= hidden[-1] + 1:
            back.append(2 in out.ids.tolist())
            if i <= hidden[-1] + k:
                assert t.tracks.quality_misses[1] >= 3 and not t.tracks.quality_contradicted[1]
    assert all(back), "the track the safety stream found again is reported while the quality stream lags"
    assert 3 not in out.ids.tolist() and t.tracks.quality_contradicted[2], "the false track is not reported"


def test_a_fused_box_equal_to_its_safety_box_confirms_the_object():
    # Snow's routing leaves the frame unchanged, so the quality stream re-detects object 1 exactly as the safety stream
    # did and the fusion's mean of the two is the safety box itself, labelled STREAM_FUSED: nothing new to measure,
    # but the quality stream saw the object. A box republished as STREAM_SAFETY (no quality view behind it) is no
    # such evidence. Object 0 is found a little differently (new evidence), so the arrays are never all republished.
    k = 2
    scene = _moving_scene(frames=25, n=2)
    for label, confirmed in ((STREAM_FUSED, True), (STREAM_SAFETY, False)):
        t = tracker(report_max_quality_misses=3, coast_max_quality_misses=1)
        for i, detections in enumerate(scene):
            if i - k >= 0:
                source = scene[i - k]
                boxes = source.boxes.copy()
                boxes[0] += 0.5
                t.add_late((i - k) * PERIOD, Detections(boxes, source.scores, source.class_ids,
                                                        streams=np.array([STREAM_FUSED, label])))
            out = t.update(i * PERIOD, detections)
        assert t.tracks.quality_misses[0] == 0
        if confirmed:
            assert t.tracks.quality_misses[1] == 0 and len(out) == 2
        else:
            assert t.tracks.quality_misses[1] >= 3 and out.ids.tolist() == [1], "the unconfirmed track is not reported"


def test_the_virtual_path_of_a_re_found_track_survives_late_re_runs():
    # OC-SORT's re-update after a gap, stored in the history's missed frames: a late array of another frame
    # re-runs the filter through them and keeps it, so history mode ends where plain SORT with it ends.
    def run(mode):
        t = tracker(late_fusion=mode, late_grace=False)
        for i in range(20):
            missed = 8 <= i < 12
            if mode == "history" and i >= 3:
                t.add_late((i - 3) * PERIOD, dets())  # the quality stream is live but sees nothing new
            t.update(i * PERIOD, dets() if missed else dets(box(100 + 6.0 * i, 200)))
        return t

    history, plain = run("history"), run("ignore")
    assert history.tracks.ids.tolist() == plain.tracks.ids.tolist() == [1]
    # the velocity the observations imply
    np.testing.assert_allclose(history.tracks.x[0, 4], plain.tracks.x[0, 4], rtol=0.05)
    assert history.tracks.x[0, 4] == pytest.approx(6.0 * FPS, rel=0.1)


def quality(*boxes, score=0.9):
    from cadenet_common.detections import STREAM_QUALITY

    found = dets(*boxes, score=score)
    return found.with_stream(STREAM_QUALITY)


def test_low_score_candidates_keep_a_track_updated_but_never_start_one():
    # ByteTrack's second stage: the object's score falls below the detections' threshold for a few frames.
    for use_candidates in (False, True):
        t = tracker(max_age=3, report_max_coast=1)
        for i in range(5):
            t.update(i * PERIOD, dets(box(100 + 2 * i, 200)))
        for i in range(5, 12):
            low = dets(box(100 + 2 * i, 200), box(400, 400), score=0.2) if use_candidates else None
            out = t.update(i * PERIOD, dets(), low_detections=low)
        if use_candidates:
            assert out.ids.tolist() == [1], "the candidate box kept the track, the other candidate started none"
            assert out.time_since_update[0] == pytest.approx(0.0)
            np.testing.assert_allclose(out.boxes[0], box(100 + 2 * 11, 200), atol=2.0)
        else:
            assert len(out) == 0 and len(t) == 0, "without the candidates the track coasted and died"


def test_candidates_below_low_score_min_or_not_overlapping_are_ignored():
    t = tracker(max_age=3, low_score_min=0.3)
    for i in range(5):
        t.update(i * PERIOD, dets(box(100, 200)))
    t.update(5 * PERIOD, dets(), low_detections=dets(box(100, 200), score=0.2))
    assert t.tracks.last_measurement.tolist() == [pytest.approx(4 * PERIOD)], "0.2 < low_score_min: not used"
    t = tracker(max_age=3, low_score_iou=0.5)
    for i in range(5):
        t.update(i * PERIOD, dets(box(100, 200)))
    t.update(5 * PERIOD, dets(), low_detections=dets(box(130, 200), score=0.2))  # IoU 0.14
    assert t.tracks.last_measurement.tolist() == [pytest.approx(4 * PERIOD)]
    t.update(6 * PERIOD, dets(), low_detections=dets(box(101, 200), score=0.2))
    assert t.tracks.last_measurement.tolist() == [pytest.approx(6 * PERIOD)], "the same test passes with an overlap"


def test_a_quality_only_object_is_reported_at_once_moved_by_the_camera_motion_since():
    # The quality stream found, in frame 3, an object the safety stream never saw; the camera panned 5 px a frame.
    pan = np.array([[1.0, 0.0, -5.0], [0.0, 1.0, 0.0]])
    t = tracker(late_fusion="history", late_births=True, late_birth_min_score=0.5)
    for i in range(6):
        t.update(i * PERIOD, dets(box(100, 100)), motion=pan if i else None)
    t.add_late(3 * PERIOD, quality(box(400, 300)))
    out = t.update(6 * PERIOD, dets(box(100, 100)), motion=pan)
    born = out.ids[out.ids != 1]
    assert len(born) == 1, "reported in the update that fused it, without report_min_hits quality frames"
    row = int(np.flatnonzero(out.ids == born[0])[0])
    # three frames of camera motion since its source frame: 15 px to the left
    np.testing.assert_allclose(out.boxes[row], box(385, 300), atol=1.5)
    assert out.updated_by[row] & 2
    # a weak quality-only box starts nothing
    t = tracker(late_fusion="history", late_births=True, late_birth_min_score=0.5)
    for i in range(6):
        t.update(i * PERIOD, dets(box(100, 100)))
    t.add_late(3 * PERIOD, quality(box(400, 300), score=0.3))
    assert t.update(6 * PERIOD, dets(box(100, 100))).ids.tolist() == [1]


def test_a_quality_born_track_lives_on_candidates_and_ends_when_the_quality_stream_stops_seeing_it():
    t = tracker(late_fusion="history", late_births=True, max_age=3, report_max_quality_misses=2)
    quality_frames = range(2, 30, 4)
    for i in range(30):
        if i - 2 in quality_frames:  # arrives two frames late
            seen = i - 2 < 14  # the quality stream sees it until frame 14
            # the fused array: the safety object seen again (fused), and the quality-only box while it sees it
            both = dets(box(101, 100)).with_stream(STREAM_FUSED)
            t.add_late((i - 2) * PERIOD, Detections.concatenate([both, quality(box(400, 300))]) if seen else both)
        out = t.update(i * PERIOD, dets(box(100, 100)), low_detections=dets(box(400, 300), score=0.15))
        if 6 <= i <= 16:
            assert len(out) == 2, f"frame {i}: the quality-born track is reported, kept by the candidates"
    assert out.ids.tolist() == [1], "two quality frames in a row without it: no longer reported"


def test_inside_frame_cuts_boxes_and_keeps_those_mostly_in_view():
    from cadenet_tracker.reporting import inside_frame

    boxes = np.array([[10, 10, 50, 50], [600, 10, 680, 50], [630, 10, 710, 50], [-5, -5, 0, 0]], np.float64)
    cut, kept = inside_frame(boxes, (640, 480), 0.5)
    assert kept.tolist() == [True, True, False, False]
    assert cut[1].tolist() == [600, 10, 640, 50] and cut[0].tolist() == boxes[0].tolist()


def test_a_prediction_that_leaves_the_frame_is_no_longer_reported_but_lives_on():
    size = (640, 480)
    t = tracker(report_max_coast=20, report_max_uncertainty=0.0, max_age=30, late_fusion="ignore")
    for i in range(10):  # 40 px wide, 5 px a frame to the right, last seen at 535-575
        out = t.update(i * PERIOD, dets(box(510 + 5.0 * i, 200)), image_size=size)
    assert len(out) == 1
    reported = []
    for i in range(10, 30):
        out = t.update(i * PERIOD, dets(), image_size=size)
        reported.append(len(out))
        if len(out):
            assert out.boxes[0, 2] <= 640, "a reported box is cut to the frame"
            visible = (640 - out.boxes[0, 0]) / 40.0
            assert visible >= 0.8 - 1e-6
    assert reported[0] == 1 and reported[-1] == 0, reported
    assert len(t) == 1, "the track lives on (max_age) though it is not reported"
    # without the frame's size, or with the rule off, the prediction is reported as it is
    for kwargs, overrides in (({}, {}), ({"image_size": size}, {"report_min_visible": 0.0})):
        t = tracker(report_max_coast=20, report_max_uncertainty=0.0, max_age=30, late_fusion="ignore", **overrides)
        for i in range(10):
            t.update(i * PERIOD, dets(box(510 + 5.0 * i, 200)), **kwargs)
        for i in range(10, 30):
            out = t.update(i * PERIOD, dets(), **kwargs)
        assert len(out) == 1 and out.boxes[0, 2] > 640
