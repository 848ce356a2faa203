"""The tracker's small array kernels, rewritten for speed, against their plain definitions."""
import numpy as np
from scipy.optimize import linear_sum_assignment

from cadenet_common.detections import Detections
from cadenet_tracker.association import assign
from cadenet_tracker.config import make_config, UPDATED_BY_QUALITY, UPDATED_BY_SAFETY
from cadenet_tracker.kalman import boxes_to_measurements, measurement_noise, states_to_boxes
from cadenet_tracker.late_fusion import known_boxes
from cadenet_tracker.tracks import PER_TRACK, TrackTable, usable_detections


def test_boxes_and_states_convert_both_ways():
    boxes = np.array([[10.0, 20.0, 30.0, 60.0], [0.0, 0.0, 5.0, 1.0]])
    z = boxes_to_measurements(boxes)
    np.testing.assert_allclose(z, [[20.0, 40.0, 0.5, 40.0], [2.5, 0.5, 5.0, 1.0]])
    np.testing.assert_allclose(states_to_boxes(np.c_[z, np.zeros((2, 3))]), boxes)
    assert boxes_to_measurements(np.zeros((0, 4))).shape == (0, 4) and states_to_boxes(np.zeros((0, 7))).shape == (0, 4)


def test_measurement_noise_scales_by_height_and_stream():
    config = make_config()
    R = measurement_noise(config, np.array([10.0, 0.2]), np.array([1.0, 2.0]))
    m, ma = config.measurement_noise ** 2, config.measurement_noise_aspect ** 2
    np.testing.assert_allclose(R, [[100 * m, 100 * m, ma, 100 * m], [4 * m, 4 * m, 4 * ma, 4 * m]])  # h floored at 1


def test_assign_takes_the_unique_pairs_and_solves_conflicts_optimally():
    rng = np.random.default_rng(3)
    for _ in range(200):
        cost = rng.uniform(0, 1, (rng.integers(1, 7), rng.integers(1, 7)))
        feasible = rng.uniform(0, 1, cost.shape) < 0.35
        rows, cols = assign(cost, feasible)
        assert feasible[rows, cols].all()
        assert len(set(rows)) == len(rows) and len(set(cols)) == len(cols)
        # as many pairs as the best assignment over the feasible pairs, at its cost
        big = 1e6
        r, c = linear_sum_assignment(np.where(feasible, cost, big))
        keep = feasible[r, c]
        assert len(rows) == keep.sum()
        np.testing.assert_allclose(cost[rows, cols].sum(), cost[r[keep], c[keep]].sum())


def test_known_boxes_are_the_matched_and_the_republished():
    new = np.array([True, False, True, True, False])
    np.testing.assert_array_equal(known_boxes(np.array([3, 0]), new), [0, 1, 3, 4])
    np.testing.assert_array_equal(known_boxes(np.zeros(0, np.intp), new), [1, 4])


def test_bookkeeping_votes_once_per_row_and_only_for_new_hits():
    tracks = TrackTable()
    tracks.append(**_rows(3))
    config = make_config()
    rows = np.array([2, 0])
    tracks.bookkeep(rows, np.array([0.9, 0.5]), np.array([2, 0]), UPDATED_BY_SAFETY, 1.0, 1.0, config, 0.1)
    assert tracks.votes[2, 2] == 1 and tracks.votes[0, 0] == 1 and tracks.hits.tolist() == [1, 0, 1]
    tracks.bookkeep(rows, np.array([0.9, 0.5]), np.array([2, 0]), UPDATED_BY_QUALITY, 1.0, 1.0, config, 0.1,
                    counted=np.array([False, True]))
    assert tracks.votes[2, 2] == 1 and tracks.votes[0, 0] == 2 and tracks.hits.tolist() == [2, 0, 1]
    np.testing.assert_allclose(tracks.confidence[2], 0.7 * 0.9)  # a replaced measurement is no new score


def test_usable_detections_drop_non_finite_empty_and_unclassed_boxes():
    boxes = np.array([[0, 0, 1, 1], [0, 0, np.inf, 1], [2, 2, 2, 3], [0, 0, 1, 1], [0, 0, 1, 1]], np.float32)
    d = Detections(boxes=boxes, scores=[0.9, 0.9, 0.9, np.nan, 0.1], class_ids=[0, 0, 0, 0, 0])
    usable, invalid = usable_detections(d, 0.2)
    assert invalid == 3 and len(usable) == 1  # the low score is not invalid, only unused
    clean, invalid = usable_detections(d.select([0, 4]), 0.0)
    assert invalid == 0 and clean is not None and len(clean) == 2


def _rows(n):
    """Every ``PER_TRACK`` array of n zeroed tracks, ids 0..n-1, as ``TrackTable.append`` takes them."""
    empty = TrackTable()
    out = {name: np.zeros((n,) + getattr(empty, name).shape[1:]) for name in PER_TRACK}  # votes: one class, grown
    out["ids"] = np.arange(n)
    return out
