"""QualityPipeline plumbing with a fake detector (no model), and the proxy quality signal."""
from dataclasses import replace
import math

import cv2
import numpy as np
import pytest

from cadenet_common.conditions import SOURCE_CLIP, SOURCE_HEURISTIC
from cadenet_common.detections import Detections, STREAM_FUSED, STREAM_QUALITY, STREAM_SAFETY
from cadenet_quality.node_parameters import node_values, pipeline_config
from cadenet_quality.pipeline import (confidence_delta, make_quality_detector, preset_values, QualityConfig,
                                      QualityPipeline, STAGES)
from cadenet_quality.wem import LatchedWeather

# The paper's pipeline: its routing, every enhanced frame's detections published, EG-NMS without a score floor.
PAPER = pipeline_config(node_values(overrides=preset_values("paper")))


def dets(boxes, scores, classes, stream=0):
    return Detections(np.array(boxes, np.float32), np.array(scores, np.float32), np.array(classes, np.int32),
                      streams=stream)


class FakeDetector:
    """Returns fixed boxes; remembers the frames it was given."""

    def __init__(self, detections):
        self.detections = detections
        self.frames = []

    def detect(self, bgr):
        self.frames.append(bgr)
        return self.detections


def hazy_frame():
    rng = np.random.default_rng(0)
    scene = cv2.resize(rng.integers(0, 256, (18, 32, 3), np.uint8), (320, 180), interpolation=cv2.INTER_CUBIC)
    return (0.3 * scene + 0.7 * 200).astype(np.uint8)


SAFETY = dets([[10, 10, 60, 60], [200, 100, 260, 160]], [0.8, 0.6], [2, 0], STREAM_SAFETY)
QUALITY = dets([[12, 12, 62, 62], [100, 20, 150, 70]], [0.9, 0.5], [2, 2])


def test_runs_every_stage_in_order_and_fuses_both_streams():
    detector = FakeDetector(QUALITY)
    frame = hazy_frame()
    result = QualityPipeline(detector, PAPER).process(frame, SAFETY, now=0.0)
    assert list(result.stage_times) == [s for s in STAGES
                                        if s not in ("wait_safety", "select", "detect_tiles")]
    assert all(t >= 0 for t in result.stage_times.values())
    assert result.total_time >= sum(result.stage_times.values()) * 0.99
    assert result.weather.condition == "fog" and result.weather.source == SOURCE_HEURISTIC
    assert result.filter_name == "dark_channel_dehaze"
    # the detector saw the enhanced frame, not the original
    assert len(detector.frames) == 1 and detector.frames[0] is result.enhancement.image
    assert not np.array_equal(detector.frames[0], frame)
    assert np.all(result.quality.streams == STREAM_QUALITY)
    # car at (10,10) is found by both: one survives (the quality box stands for the safety one: fused); the other
    # two are distinct objects
    assert len(result.fused) == 3
    assert set(result.fused.streams.tolist()) <= {STREAM_SAFETY, STREAM_QUALITY, STREAM_FUSED}
    assert np.all(np.isfinite(result.fused.reliability))
    assert math.isfinite(result.confidence_delta)


def test_missing_safety_detections():
    result = QualityPipeline(FakeDetector(QUALITY), PAPER).process(hazy_frame(), None, now=0.0)
    assert math.isnan(result.confidence_delta)
    assert result.original is None
    assert np.all(result.fused.streams == STREAM_QUALITY) and len(result.fused) == 2


def test_safety_provider_is_called_after_the_redetection():
    calls = []
    detector = FakeDetector(QUALITY)

    def provider():
        calls.append(len(detector.frames))  # how many inferences had run when it was asked
        return SAFETY

    result = QualityPipeline(detector, PAPER).process(hazy_frame(), provider, now=0.0)
    assert calls == [1]
    assert "wait_safety" in result.stage_times
    assert result.original is SAFETY and STREAM_SAFETY in result.fused.streams
    late = QualityPipeline(FakeDetector(QUALITY), PAPER).process(hazy_frame(), lambda: None, now=0.0)
    assert math.isnan(late.confidence_delta)


def test_redetect_original_runs_the_detector_on_both_frames():
    detector = FakeDetector(QUALITY)
    result = QualityPipeline(detector, replace(PAPER, redetect_original=True)).process(hazy_frame(), None, now=0.0)
    assert len(detector.frames) == 2 and result.inferences == 2 and "detect" in result.stage_times
    assert result.confidence_delta == 0.0  # same fake boxes on both frames


def test_latched_label_used_when_ambiguous():
    latched = LatchedWeather(condition="snow", received_at=5.0, source=SOURCE_CLIP)
    always_ambiguous = replace(PAPER, top2_threshold=1.01)
    result = QualityPipeline(FakeDetector(QUALITY), always_ambiguous).process(hazy_frame(), SAFETY, latched, now=5.5)
    assert result.weather.condition == "snow" and result.weather.source == SOURCE_CLIP
    assert result.wem.condition == "fog"
    assert result.filter_name == "clahe_lab"
    stale = QualityPipeline(FakeDetector(QUALITY), always_ambiguous).process(
        hazy_frame(), SAFETY, latched, now=5.0 + always_ambiguous.weather_max_age_s + 1.0)
    assert stale.weather.condition == "fog"


def test_recommendation_honoured_only_for_the_same_condition():
    recommend = LatchedWeather(condition="fog", received_at=0.0, recommended_filter="clahe_lab",
                               filter_parameters={"clahe_clip": 3.0})
    result = QualityPipeline(FakeDetector(QUALITY), PAPER).process(hazy_frame(), SAFETY, recommend, now=0.1)
    assert result.recommendation_used and result.filter_name == "clahe_lab"
    assert result.filter_parameters["clahe_clip"] == pytest.approx(3.0)
    other = LatchedWeather(condition="rain", received_at=0.0, recommended_filter="clahe_lab")
    result = QualityPipeline(FakeDetector(QUALITY), PAPER).process(hazy_frame(), SAFETY, other, now=0.1)
    assert not result.recommendation_used and result.filter_name == "dark_channel_dehaze"


def test_rejected_recommendation_falls_back_to_routing():
    bad = LatchedWeather(condition="fog", received_at=0.0, recommended_filter="dark_channel_dehaze",
                         filter_parameters={"no_such_parameter": 1.0})
    result = QualityPipeline(FakeDetector(QUALITY), PAPER).process(hazy_frame(), SAFETY, bad, now=0.0)
    assert not result.recommendation_used and result.filter_name == "dark_channel_dehaze"
    assert result.notes and "no_such_parameter" in result.notes[0]


def test_cape_switches_reach_the_filter():
    result = QualityPipeline(FakeDetector(QUALITY), replace(PAPER, guided_filter=False)).process(
        hazy_frame(), SAFETY, now=0.0)
    assert result.filter_parameters["guided_filter"] == 0.0
    assert result.filter_parameters["brightness_gate"] == 1.0


def test_plain_callable_detector_and_bad_detector_output():
    result = QualityPipeline(lambda bgr: QUALITY, PAPER).process(hazy_frame(), SAFETY, now=0.0)
    assert len(result.quality) == 2
    with pytest.raises(TypeError):
        QualityPipeline(lambda bgr: [[0, 0, 1, 1]], PAPER).process(hazy_frame(), SAFETY, now=0.0)
    with pytest.raises(ValueError):
        QualityPipeline(lambda bgr: QUALITY, PAPER).process(np.zeros((10, 10), np.uint8), SAFETY, now=0.0)


def test_config_validation():
    with pytest.raises(ValueError):
        QualityConfig(reliability_mode="inverse")
    with pytest.raises(ValueError):
        QualityConfig(nms_iou=1.5)


def test_confidence_delta_cases():
    car = [[0, 0, 50, 50]]
    assert confidence_delta(Detections.empty(), Detections.empty()) == 0.0
    assert confidence_delta(dets(car, [0.5], [2]), dets(car, [0.5], [2])) == 0.0
    assert confidence_delta(dets(car, [0.5], [2]), dets(car, [0.7], [2])) == pytest.approx(0.2)   # re-found, surer
    assert confidence_delta(dets(car, [0.5], [2]), Detections.empty()) == pytest.approx(-0.5)       # lost
    assert confidence_delta(Detections.empty(), dets(car, [0.6], [2])) == pytest.approx(0.6)        # new
    # another class at the same place is a different object: one lost (-0.5), one new (+0.6), mean 0.05
    assert confidence_delta(dets(car, [0.5], [2]), dets(car, [0.6], [7])) == pytest.approx(0.05)
    # one re-found (+0.1) and one new (+0.4) over two objects
    both = dets(car + [[100, 100, 150, 150]], [0.6, 0.4], [2, 2])
    assert confidence_delta(dets(car, [0.5], [2]), both) == pytest.approx(0.25)


def test_missing_model_falls_back_or_raises(monkeypatch, tmp_path):
    from cadenet_common.model_files import ModelNotFoundError

    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path))
    monkeypatch.setenv("CADENET_SHARED", str(tmp_path))
    with pytest.raises(ModelNotFoundError):
        make_quality_detector(str(tmp_path / "nothing_here"), fallback="", allow_download=False)


def test_benchmark_command_writes_a_verdict_per_module(tmp_path, capsys):
    import json

    from cadenet_evaluation.benchmark_quality import main

    assert main(["--repeat", "1", "--warmup", "0", "--dawn", str(tmp_path / "no_dawn"),
                 "--output", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "benchmark_quality.json").read_text())
    modules = [row["module"] for row in report["rows"]]
    assert modules[0] == "WEM" and modules[-1].startswith("EG-NMS") and len(modules) == 7
    assert all(row["verdict"] in ("PASS", "MISS", "-") and row["median_ms"] > 0 for row in report["rows"])
    assert "synthetic" in report["frame_source"]
    assert (tmp_path / "benchmark_quality.png").stat().st_size > 0
    assert "80 +- 21" in capsys.readouterr().out


def test_gate_keeps_the_original_frame_when_enhancement_loses_confidence():
    weaker = dets([[10, 10, 60, 60], [200, 100, 260, 160]], [0.5, 0.3], [2, 0])
    gate = replace(PAPER, enhancement_selection="gate")
    result = QualityPipeline(FakeDetector(weaker), gate).process(hazy_frame(), SAFETY, now=0.0)
    assert result.filter_name == "identity" and result.confidence_delta == 0.0
    np.testing.assert_array_equal(result.quality.scores, SAFETY.scores)
    assert np.all(result.quality.streams == STREAM_QUALITY) and "select" in result.stage_times
    stronger = dets([[10, 10, 60, 60], [200, 100, 260, 160]], [0.9, 0.8], [2, 0])
    result = QualityPipeline(FakeDetector(stronger), gate).process(hazy_frame(), SAFETY, now=0.0)
    assert result.filter_name == "dark_channel_dehaze" and result.confidence_delta > 0


def test_choice_tries_the_alternative_filter_with_one_more_inference():
    class Alternating(FakeDetector):
        def detect(self, bgr):  # the second (alternative) enhanced frame gains more confidence
            self.frames.append(bgr)
            return dets([[10, 10, 60, 60], [200, 100, 260, 160]], [0.85, 0.65] if len(self.frames) == 1
                        else [0.95, 0.9], [2, 0])

    detector = Alternating(None)
    choice = replace(PAPER, cape_routing="tuned", enhancement_selection="choice")
    result = QualityPipeline(detector, choice).process(hazy_frame(), SAFETY, now=0.0)
    assert len(detector.frames) == 2
    from cadenet_quality.cape import TUNED_ALTERNATIVES
    assert result.filter_name == TUNED_ALTERNATIVES["fog"][0]
    np.testing.assert_allclose(result.quality.scores, [0.95, 0.9])


def test_unknown_routing_or_selection_is_rejected():
    with pytest.raises(ValueError, match="cape_routing"):
        QualityConfig(cape_routing="fancy")
    with pytest.raises(ValueError, match="enhancement_selection"):
        QualityConfig(enhancement_selection="sometimes")
