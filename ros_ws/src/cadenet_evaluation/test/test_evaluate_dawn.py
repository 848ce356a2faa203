"""evaluate_dawn: the caching/dedup plumbing with a fake detector, and a real run on a few DAWN images."""
import json
import math

import cv2
import numpy as np
import pytest

from cadenet_common.detections import COCO_ID, Detections, STREAM_GROUND_TRUTH
from cadenet_common.shared_data import shared_dir
from cadenet_datasets.dawn import Sample
from cadenet_evaluation.dawn import cli as evaluate_dawn
from cadenet_evaluation.dawn.cache import EvaluationCache
from cadenet_evaluation.dawn.evaluator import DawnEvaluator, route_for
from cadenet_evaluation.dawn.fusion import choose_floor
from cadenet_evaluation.dawn.modes import MODES
from cadenet_quality.pipeline import choose_by_confidence_delta

DAWN = shared_dir() / "dawn"
CAR = COCO_ID["car"]


class CountingDetector:
    """One fixed car box per call; counts the calls."""

    def __init__(self):
        self.calls = 0

    def detect(self, bgr):
        self.calls += 1
        return Detections(np.array([[10, 10, 60, 60]], np.float32), np.array([0.9], np.float32),
                          np.array([CAR], np.int32))


def bright_fog_sample(tmp_path):
    rng = np.random.default_rng(1)
    scene = cv2.resize(rng.integers(0, 256, (12, 16, 3), np.uint8), (160, 120), interpolation=cv2.INTER_CUBIC)
    hazy = (0.4 * scene + 0.6 * 220).astype(np.uint8)  # bright: the night gate never fires
    path = tmp_path / "foggy-900.png"
    cv2.imwrite(str(path), hazy)
    truth = Detections(np.array([[10, 10, 60, 60]], np.float32), np.ones(1, np.float32), np.array([CAR], np.int32),
                       streams=STREAM_GROUND_TRUTH)
    return Sample(path, "fog", truth, 160, 120)


def test_each_distinct_image_is_detected_once_and_a_rerun_detects_nothing(tmp_path):
    sample = bright_fog_sample(tmp_path)
    modes = [MODES[m] for m in ("gt_paper", "gt", "gt_no_guided", "gt_no_gate")]
    cache = EvaluationCache(tmp_path / "cache.sqlite3")
    detector = CountingDetector()
    result = DawnEvaluator(detector, "fake", cache, modes).process(sample, 0)
    # the gate never fires on a bright frame, so gate on/off give the same pixels: the guided
    # filter alone decides -> 2 distinct enhanced images + the original = 3 inferences
    assert detector.calls == 3
    assert result.route_info["gt"]["content"] == result.route_info["gt_no_gate"]["content"]
    assert result.route_info["gt_paper"]["content"] == result.route_info["gt_no_guided"]["content"]
    assert result.route_info["gt"]["content"] != result.route_info["gt_paper"]["content"]
    assert set(result.detections) == {"c1", "gt_paper", "gt", "gt_no_guided", "gt_no_gate"}
    cache.close()

    cache = EvaluationCache(tmp_path / "cache.sqlite3")
    again = DawnEvaluator(detector, "fake", cache, modes)
    rerun = again.process(sample, 0)
    assert detector.calls == 3  # everything came from the cache, not even a decode
    assert "decode" not in again.clock.spent
    assert rerun.route_info == result.route_info
    np.testing.assert_array_equal(rerun.detections["gt"].boxes, result.detections["gt"].boxes)
    cache.close()
    # another detector id is another cache entry
    cache = EvaluationCache(tmp_path / "cache.sqlite3")
    DawnEvaluator(detector, "other", cache, modes[:1]).process(sample, 0)
    assert detector.calls == 5
    cache.close()


def test_routes_follow_the_label_source(tmp_path):
    sample = bright_fog_sample(tmp_path)
    evaluator = DawnEvaluator(CountingDetector(), "fake", EvaluationCache(None), [])
    wem, _ = evaluator._analysis(sample, lambda: cv2.imread(str(sample.image_path)))
    gt = route_for(MODES["gt_paper"], sample, wem)
    assert (gt.condition, gt.filter_name, gt.params) == ("fog", "dark_channel_dehaze",
                                                         {"guided_filter": 0, "brightness_gate": 0})
    assert gt.severity == pytest.approx(wem.severities["fog"])
    assert route_for(MODES["wem"], sample, wem).condition == wem.condition
    assert route_for(MODES["experience"], sample, wem, {}) is None  # no k-NN label: the mode has no route
    knn = route_for(MODES["experience"], sample, wem, {"knn": "rain"})
    assert (knn.condition, knn.filter_name, knn.source) == ("rain", "morphological_derain", "knn")


def one_car(score):
    return Detections(np.array([[10, 10, 60, 60]], np.float32), np.array([score], np.float32),
                      np.array([CAR], np.int32))


def test_the_confidence_choice_keeps_the_original_unless_a_candidate_is_more_confident():
    original = one_car(0.6)
    assert choose_by_confidence_delta(original, [one_car(0.5)]) == -1  # less confident: the original
    assert choose_by_confidence_delta(original, [one_car(0.6)]) == -1  # a tie keeps the original
    assert choose_by_confidence_delta(original, [one_car(0.5), one_car(0.8)]) == 1
    found_more = Detections.concatenate([one_car(0.6), Detections(np.array([[100, 10, 150, 60]], np.float32),
                                                                  np.array([0.4], np.float32),
                                                                  np.array([CAR], np.int32))])
    assert choose_by_confidence_delta(original, [found_more]) == 0  # a new object counts up


def test_the_floor_is_the_best_recall_within_the_precision_margin():
    point = lambda floor, p, r: {"floor": floor, "precision": p, "recall": r}  # noqa: E731
    curve = {"even": {"c1": {"precision": 0.80}, "fused": [point(0.0, 0.70, 0.70), point(0.1, 0.796, 0.65),
                                                           point(0.2, 0.85, 0.55)]}}
    assert choose_floor(curve, margin=0.005) == 0.1
    assert choose_floor(curve, margin=0.0) == 0.2
    curve["even"]["c1"]["precision"] = 0.99  # unreachable: the highest floor
    assert choose_floor(curve, margin=0.0) == 0.2


@pytest.mark.dawn
@pytest.mark.skipif(not DAWN.is_dir(), reason=f"DAWN not found at {DAWN}")
def test_a_small_dawn_run_writes_sane_metrics_and_a_report(tmp_path, monkeypatch):
    from cadenet_common.model_files import resolve_local_model

    if resolve_local_model("yolo11n") is None:
        pytest.skip("no local yolo11n weights ($CADENET_SHARED/models)")
    monkeypatch.setenv("CADENET_CACHE", str(tmp_path / "embeddings"))
    args = ["--dawn", str(DAWN), "--limit", "2", "--output", str(tmp_path), "--run", "small",
            "--cache", str(tmp_path / "cache.sqlite3"), "--no-progress",
            "--modes", "gt_paper", "gt", "wem", "experience", "experience_tuned", "experience_tuned_choice"]
    assert evaluate_dawn.main(args) == 0
    out = tmp_path / "small"
    metrics = json.loads((out / "metrics.json").read_text())
    report = (out / "report.md").read_text()
    assert metrics["images"] == 8 and len(metrics["per_image"]) == 8
    assert "Table II reproduced" in report and "paper C1" in report
    assert (out / "figures" / "f1_by_condition.png").stat().st_size > 1000
    gt_boxes = sum(r["gt_boxes"] for r in metrics["per_image"])
    for mode, entry in metrics["tables"].items():
        for stream in ("c2", "egnms", "egnms_floor"):
            row = entry[stream]["all"]
            # every ground-truth box is either found or missed, in every stream
            assert row["base"]["tp"] + row["base"]["fn"] == gt_boxes
            assert row["other"]["tp"] + row["other"]["fn"] == gt_boxes
            assert 0.0 <= row["other"]["macro_f1"] <= 1.0 and 0.0 <= row["other"]["recall"] <= 1.0
            assert sum(row["flags"].values()) == 8
    assert metrics["tables"]["gt"]["c2"]["all"]["base"]["tp"] > 0  # YOLO11n finds some DAWN objects
    assert metrics["wem"]["overall"]["n"] == 8
    assert metrics["headline"] == "experience_tuned_choice" and "experience_tuned" in metrics["goals"]
    assert all(0.0 <= floor <= 0.25 for floor in metrics["fusion"]["score_floors"].values())
    assert metrics["speed"]["images_per_s"] > 0 and math.isfinite(metrics["speed"]["wall_s"])
    # a rerun is served by the cache: no inference at all
    assert evaluate_dawn.main(args + ["--no-panels"]) == 0
    stages = json.loads((out / "metrics.json").read_text())["speed"]["stages"]
    assert stages["detect_c1"]["computed_this_run"] == 0 and stages["detect_c2"]["computed_this_run"] == 0
