"""The tracker's parts on their own: the track table, the frame period, the late arrays' intake, a config change."""
import numpy as np
import pytest

from cadenet_common.detections import Detections
from cadenet_tracker.config import make_config, STAMP_EPS, UPDATED_BY_QUALITY, UPDATED_BY_SAFETY
from cadenet_tracker.history import FrameHistory
from cadenet_tracker.kalman import boxes_to_measurements, initial_state
from cadenet_tracker.late_fusion import LateFusion
from cadenet_tracker.tracker import TemporalTracker
from cadenet_tracker.tracks import FramePeriod, PER_TRACK, TrackTable, usable_detections


def _table(config, boxes) -> TrackTable:
    table = TrackTable()
    z = boxes_to_measurements(np.asarray(boxes, np.float64))
    x, P = initial_state(config, z)
    n = len(z)
    table.append(ids=np.arange(1, n + 1), x=x, P=P, born=np.zeros(n), last_measurement=np.zeros(n),
                 last_quality=np.full(n, -np.inf), quality_misses=np.zeros(n),
                 quality_contradicted=np.zeros(n, bool), last_frame_hit=np.zeros(n),
                 hits=np.ones(n), streak=np.ones(n), confidence=np.full(n, 0.5), last_class=np.zeros(n),
                 votes=np.ones((n, 1)), updated_by=np.zeros(n), cycle_bits=np.zeros(n), announced=np.zeros(n, bool),
                 obs_x=x, obs_P=P, obs_z=z)
    table.stamp = 0.0
    return table


def test_the_track_table_keeps_its_rows_in_step():
    config = make_config("tuned", frame_period=0.1)
    table = _table(config, [[0, 0, 10, 20], [50, 50, 60, 80], [100, 0, 120, 40]])
    assert len(table) == 3 and table.rows_of(np.array([3, 1])).tolist() == [2, 0]
    table.keep(np.array([True, False, True]))
    assert table.ids.tolist() == [1, 3] and all(len(getattr(table, name)) == 2 for name in PER_TRACK)
    table.ensure_class_columns(np.array([4]))
    assert table.votes.shape == (2, 5) and table.votes[:, 0].tolist() == [1, 1]
    rows = np.array([1])
    before = table.P[1].copy()
    gain = table.measure(rows, boxes_to_measurements(np.array([[102.0, 2, 122, 42]])), 1.0, config)
    assert gain.shape == (1, 7, 4) and np.trace(table.P[1]) < np.trace(before)
    assert table.obs_z[1, 0] == pytest.approx(112.0)
    table.bookkeep(rows, np.array([0.9]), np.array([4]), UPDATED_BY_SAFETY, 0.1, 0.1, config, 0.1)
    assert table.hits.tolist() == [1, 2] and table.streak.tolist() == [1, 2] and table.votes[1, 4] == 1
    assert table.classes("vote").tolist() == [0, 0] and table.classes("last").tolist() == [0, 4]
    assert table.cycle_bits.tolist() == [0, UPDATED_BY_SAFETY] and table.last_measurement[1] == pytest.approx(0.1)
    # a replaced measurement (counted False) is no new hit; a quality update does not touch the safety streak
    table.bookkeep(rows, np.array([0.1]), np.array([4]), UPDATED_BY_QUALITY, 0.05, 0.1, config, 0.1,
                   counted=np.array([False]))
    assert table.hits[1] == 2 and table.streak[1] == 2 and table.last_measurement[1] == pytest.approx(0.1)


def test_the_frame_period_is_the_configured_one_or_the_median_of_the_stamps():
    period = FramePeriod()
    for dt in (0.1, 0.1, 0.3, 0.1):
        period.observe(dt, STAMP_EPS)
    assert period.value == pytest.approx(0.1)
    period.configured = 0.05
    assert period.value == 0.05


def test_unusable_boxes_are_counted_and_low_scores_dropped_silently():
    detections = Detections(np.array([[0, 0, 10, 10], [5, 5, 5, 9], [0, 0, np.nan, 3], [1, 1, 4, 4]], np.float32),
                            np.array([0.9, 0.9, 0.9, 0.01], np.float32), np.zeros(4, np.int32))
    usable, invalid = usable_detections(detections, min_score=0.05)
    assert len(usable) == 1 and invalid == 2
    assert usable_detections(None, 0.0)[1] == 0


def test_late_arrays_wait_for_their_stamp_and_old_ones_are_dropped_and_counted():
    config = make_config("tuned", frame_period=0.1, history_duration=1.0)
    tracks, timing = TrackTable(), FramePeriod(0.1)
    fusion = LateFusion(config, tracks, FrameHistory(config, tracks, timing), timing)
    one = Detections(np.array([[0, 0, 10, 10]], np.float32), np.array([0.9], np.float32), np.zeros(1, np.int32))
    for stamp in (0.5, 2.9, 3.0, 3.2):
        fusion.add(stamp, one)
    older, on_time, invalid = fusion.take_pending(3.0, scene_start=None)
    assert [s for s, _ in older] == [2.9] and [s for s, _ in on_time] == [3.0] and invalid == 0
    assert [s for s, _ in fusion.pending] == [3.2], "a newer array waits for its frame"
    assert fusion.quality_seen == 3.0 and fusion.quality_newest == 3.0
    lags, dropped, known = fusion.take_counts()
    assert dropped == 1 and fusion.late_dropped == 0, "the 0.5 s array was older than the history"


def test_a_run_time_configuration_reaches_every_part_and_outlives_a_scene_change():
    tracker = TemporalTracker(make_config("tuned"))
    paper = make_config("paper", frame_period=0.2)
    tracker.config = paper
    assert tracker.history.config is paper and tracker.fusion.config is paper and tracker.period == 0.2
    tracker.update(0.0, new_scene=True)
    tracker.update(0.2, new_scene=True)  # a second scene: new parts, the same configuration
    assert tracker.scene_changes == 1 and tracker.fusion.config is paper and tracker.history.config is paper
