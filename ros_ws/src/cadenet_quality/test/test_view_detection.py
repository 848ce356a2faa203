"""ViewDetection: a frame's views through one detector or several at once, the faster way chosen by measuring."""
import threading
import time

import numpy as np
import pytest

from cadenet_common.detections import Detections, STREAM_SAFETY
from cadenet_quality.pipeline import QualityConfig, QualityPipeline
from cadenet_quality.view_detection import ViewDetection


class SleepingDetector:
    """Detections that name the image they came from (its mean), after ``seconds``; notes concurrent calls."""

    active = 0
    most_active = 0
    lock = threading.Lock()

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.calls = 0

    def detect(self, image):
        with SleepingDetector.lock:
            SleepingDetector.active += 1
            SleepingDetector.most_active = max(SleepingDetector.most_active, SleepingDetector.active)
        self.calls += 1
        time.sleep(self.seconds)
        with SleepingDetector.lock:
            SleepingDetector.active -= 1
        value = float(np.mean(image))
        return Detections(boxes=np.array([[0, 0, 10, 10 + value]], np.float32), scores=np.array([0.5], np.float32),
                          class_ids=np.array([0], np.int32))


def images(count=5):
    return [np.full((8, 8, 3), i, np.uint8) for i in range(count)]


def test_both_ways_give_every_view_its_own_detections_in_order():
    for mode in ("sequential", "parallel"):
        views = ViewDetection(SleepingDetector(0.0).detect, mode=mode)
        views.add(SleepingDetector(0.0).detect)
        found = views.start(images()).results()
        assert [float(d.boxes[0, 3]) for d in found] == [10.0 + i for i in range(5)]
    assert ViewDetection(SleepingDetector(0.0).detect).start([]).results() == []


def test_parallel_uses_every_detector_at_once_and_sequential_only_the_first():
    SleepingDetector.most_active = 0
    first, second = SleepingDetector(0.02), SleepingDetector(0.02)
    views = ViewDetection(first.detect, mode="parallel")
    views.add(second.detect)
    views.start(images(6)).results()
    assert SleepingDetector.most_active == 2 and first.calls > 0 and second.calls > 0
    first, second = SleepingDetector(0.0), SleepingDetector(0.0)
    views = ViewDetection(first.detect, mode="sequential")
    views.add(second.detect)
    views.start(images(6)).results()
    assert (first.calls, second.calls) == (6, 0)


def test_auto_keeps_the_faster_way_and_probes_the_other():
    # two free "cores": parallel halves the time, so auto settles on it (50 ms views: a 100 ms difference a frame,
    # beyond a busy machine's scheduling delays; with 10 ms ones, the first parallel frame once measured slower)
    views = ViewDetection(SleepingDetector(0.05).detect, mode="auto", probe_every=5)
    views.add(SleepingDetector(0.05).detect)
    ways = []
    for _ in range(12):
        ways.append(views.choose())
        views.start(images(4)).results()
    assert views.per_view["parallel"] < views.per_view["sequential"]
    assert ways[:2] == ["parallel", "sequential"] and ways[2:6] == ["parallel"] * 4
    assert "sequential" in ways[6:]  # the other way is measured again, as the load may have changed
    # a second detector that is slow (its core busy): sequential wins
    views = ViewDetection(SleepingDetector(0.002).detect, mode="auto", probe_every=5)
    views.add(SleepingDetector(0.05).detect)
    for _ in range(8):
        views.start(images(4)).results()
    assert views.per_view["sequential"] < views.per_view["parallel"]
    assert views.choose() == "sequential" or views.frames["sequential"] >= 5
    # one detector: always the calling thread
    single = ViewDetection(SleepingDetector(0.0).detect, mode="parallel")
    assert single.choose() == "sequential"


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="mode"):
        ViewDetection(print, mode="fastest")
    with pytest.raises(ValueError, match="probe_every"):
        ViewDetection(print, probe_every=1)


def test_the_pipeline_fuses_the_same_detections_either_way():
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 255, (180, 320, 3), np.uint8)
    safety = Detections(boxes=np.array([[10, 10, 60, 60]], np.float32), scores=np.array([0.8], np.float32),
                        class_ids=np.array([2], np.int32), streams=STREAM_SAFETY)
    config = QualityConfig()  # the node's defaults: the enhanced frame and 2 x 2 tiles
    assert config.tile_rows and config.tile_cols
    results = []
    for mode in ("sequential", "parallel"):
        views = ViewDetection(SleepingDetector(0.0).detect, mode=mode)
        views.add(SleepingDetector(0.0).detect)
        result = QualityPipeline(SleepingDetector(0.0), config, views=views).process(frame, lambda: safety, now=0.0)
        assert result.inferences == 1 + config.tile_rows * config.tile_cols and "detect" in result.stage_times
        results.append(result.fused)
    assert np.array_equal(results[0].boxes, results[1].boxes) and np.array_equal(results[0].scores, results[1].scores)
