"""peer_trackers: SORT, ByteTrack, OC-SORT and BoT-SORT (Roboflow's trackers) on the KTT's detections."""
import importlib
import sys

import numpy as np
import pytest

from cadenet_common.detections import Detections, iou_matrix
from cadenet_evaluation import peer_trackers
from cadenet_evaluation.peer_trackers import confirmed_tracks, PEERS, run_peer, time_peer

if not peer_trackers.numpy_allows_trackers():  # only a system ROS 2 install (numpy 1.26): make setup leaves them out
    pytest.skip(f"trackers 2.6.1 needs numpy >= 2, this environment has {np.__version__}", allow_module_level=True)

FRAMES = 30
FPS = 30.0


def two_objects(frames: int = FRAMES) -> np.ndarray:
    """Return the true xyxy boxes (frames, 2, 4) of a person walking right and a car driving down, far apart."""
    step = np.arange(1, frames + 1)[:, None]
    person = np.c_[100 + 4 * step, np.full_like(step, 200), 150 + 4 * step, np.full_like(step, 320)]
    car = np.c_[np.full_like(step, 900), 100 + 6 * step, np.full_like(step, 1020), 180 + 6 * step]
    return np.stack([person, car], axis=1).astype(np.float64)


def detections_of(truth: np.ndarray, skip=()) -> dict:
    """Return frame (from 1) -> Detections of the true boxes (confident; person, car), none for ``skip``."""
    return {frame: Detections(boxes=boxes, scores=[0.9, 0.85], class_ids=[0, 2])
            for frame, boxes in enumerate(truth, start=1) if frame not in skip}


def ids_per_object(tracks: dict, truth: np.ndarray) -> np.ndarray:
    """Return the id (frames, 2) each true object is reported with (-1: none), by the reported box on it."""
    out = np.full(truth.shape[:2], -1, np.int64)
    for frame, (ids, boxes) in tracks.items():
        if len(ids):
            overlap = iou_matrix(truth[frame - 1], boxes)
            on_object = overlap.max(axis=1) >= 0.5
            out[frame - 1, on_object] = ids[overlap.argmax(axis=1)[on_object]]
    return out


def assert_two_stable_ids(ids: np.ndarray) -> None:
    """Check each object keeps one id from its first report on, the two distinct, both reported at the end."""
    for column in ids.T:
        reported = column[column != -1]
        assert len(reported) and np.all(reported == reported[0])
    assert ids[-1, 0] != ids[-1, 1] and np.all(ids[-1] != -1)


@pytest.mark.parametrize("name", PEERS)
def test_each_peer_follows_two_objects_with_two_stable_ids(name):
    truth = two_objects()
    tracks = run_peer(name, detections_of(truth), FPS)
    assert sorted(tracks) == list(range(1, FRAMES + 1))
    assert all(np.all(ids >= 0) for ids, _ in tracks.values())  # unconfirmed (-1) never reported
    ids = ids_per_object(tracks, truth)
    assert_two_stable_ids(ids)
    assert np.all(ids[5:] != -1)  # confirmed within the first frames, then reported every frame


@pytest.mark.parametrize("name", PEERS)
def test_frames_without_detections_age_the_tracks(name):
    truth = two_objects()
    gap = range(12, 15)
    tracks = run_peer(name, detections_of(truth, skip=gap), FPS, frame_count=FRAMES + 4)
    assert sorted(tracks) == list(range(1, FRAMES + 5))  # frame_count adds empty frames at the end
    for frame in [*gap, *range(FRAMES + 1, FRAMES + 5)]:
        ids, boxes = tracks[frame]
        assert ids.shape == (0,) and boxes.shape == (0, 4)  # the peers report detections only
    ids = ids_per_object(tracks, truth)
    assert_two_stable_ids(ids)  # a 3-frame gap is within every peer's lost-track buffer: same ids after it
    assert np.all(ids[-4:] != -1)


@pytest.mark.parametrize("name", PEERS)
def test_a_gap_longer_than_the_lost_track_buffer_ends_the_tracks(name):
    # Two still objects seen in frames 1-10 and 51-60: the 40 empty frames in between are more than the
    # peers' default buffer (30 frames at 30 fps), so only a peer updated on the empty frames forgets them.
    still = np.repeat(two_objects()[:1], 60, axis=0)
    tracks = run_peer(name, detections_of(still, skip=range(11, 51)), FPS)
    before, after = ids_per_object(tracks, still)[[9, 59]]
    assert np.all(before != -1) and np.all(after != -1)
    assert not set(before) & set(after)


def test_no_detections_at_all():
    for name in PEERS:
        tracks = run_peer(name, {}, FPS, frame_count=3)
        assert sorted(tracks) == [1, 2, 3]
        assert all(ids.shape == (0,) and boxes.shape == (0, 4) for ids, boxes in tracks.values())
    assert run_peer("SORT", {}, FPS) == {}


@pytest.mark.parametrize("name", PEERS)
def test_output_format_is_run_trackers(name):
    truth = two_objects()
    tracks = run_peer(name, detections_of(truth), FPS)
    ids, boxes = tracks[FRAMES]
    assert ids.dtype == np.int64 and ids.shape == (2,)
    assert boxes.dtype == np.float64 and boxes.shape == (2, 4)
    np.testing.assert_allclose(boxes[np.argsort(ids)], truth[-1][np.argsort(ids_per_object(tracks, truth)[-1])],
                               atol=1e-3)  # the detector's boxes of the matched detections


def test_unconfirmed_tracks_are_dropped():
    import supervision

    reported = supervision.Detections(xyxy=np.array([[0, 0, 10, 10], [20, 20, 30, 30], [40, 40, 50, 50.0]]),
                                      tracker_id=np.array([-1, 7, 3]))
    ids, boxes = confirmed_tracks(reported)
    np.testing.assert_array_equal(ids, [7, 3])
    np.testing.assert_array_equal(boxes, [[20, 20, 30, 30], [40, 40, 50, 50]])
    ids, boxes = confirmed_tracks(supervision.Detections.empty())
    assert ids.shape == (0,) and boxes.shape == (0, 4)


def test_unknown_peer():
    with pytest.raises(ValueError, match="one of SORT, ByteTrack, OC-SORT, BoT-SORT"):
        run_peer("DeepSORT", {}, FPS)


def test_time_peer_counts_updates_per_second():
    frames_list = list(detections_of(two_objects()).values())
    rate = time_peer("SORT", frames_list, FPS, repeats=2)
    assert np.isfinite(rate) and rate > 0


def test_a_missing_trackers_package_names_the_pip_package(monkeypatch):
    monkeypatch.setitem(sys.modules, "trackers", None)  # `import trackers` raises ImportError
    module = importlib.reload(peer_trackers)  # the module itself imports without it
    with pytest.raises(ImportError, match=r"pip install trackers==2\.6\.1"):
        module.run_peer("SORT", {}, FPS, frame_count=1)
    with pytest.raises(ImportError, match="'trackers' package"):
        module.make_peer("BoT-SORT", FPS)
