"""The graph evaluation's scoring, goals and offline helpers (ROS-free parts; the graph itself is a command)."""
import numpy as np
import pytest

from cadenet_common.detections import Detections
from cadenet_datasets.dawn import Sample, split_index, split_samples
from cadenet_evaluation.dawn import streams
from cadenet_evaluation.dawn.node_pipeline import latched_from_label, latched_sequence
from cadenet_evaluation.evaluate_graph import CONFIGURATIONS, detections_equal, quality_overrides, yaml_value
from cadenet_evaluation.evaluate_pipeline import parse_config


def dets(boxes, scores=None, classes=None):
    boxes = np.array(boxes, np.float32).reshape(-1, 4)
    return Detections(boxes, np.ones(len(boxes)) if scores is None else scores,
                      np.full(len(boxes), 2) if classes is None else classes)


def test_split_is_per_condition_by_name():
    import pathlib

    samples = [Sample(pathlib.Path(f"/x/{c}-{i:03d}.jpg"), c, Detections.empty()) for c in ("fog", "rain")
               for i in (3, 1, 2)] + [Sample(pathlib.Path("/x/snow-1.jpg"), "snow", Detections.empty())]
    assert split_index(samples) == [2, 0, 1, 2, 0, 1, 0]
    assert [s.image_path.name for s in split_samples(samples, "odd")] == ["fog-002.jpg", "rain-002.jpg"]
    assert len(split_samples(samples, "even")) == 5 and len(split_samples(samples, "all")) == 7
    with pytest.raises(ValueError):
        split_samples(samples, "third")


def test_tables_gains_and_goals():
    truth = [dets([[0, 0, 10, 10], [20, 20, 30, 30]]), dets([[0, 0, 10, 10]])]
    conditions = ["fog", "rain"]
    safety = streams.stream_table(conditions, streams.counts_of(truth, [dets([[0, 0, 10, 10]]), dets([])], 0.25))
    fused = streams.stream_table(conditions, streams.counts_of(
        truth, [dets([[0, 0, 10, 10], [20, 20, 30, 30]]), dets([[0, 0, 10, 10]])], 0.0))
    assert safety["all"]["recall"] == pytest.approx(1 / 3) and fused["all"]["recall"] == 1.0
    assert safety["macro_f1"] == pytest.approx((2 / 3 + 0.0) / 2)  # pooled F1 per condition, then their mean
    gain = streams.gains(safety, fused)
    assert gain["worst_condition"] == "fog" and gain["worst_condition_f1"] == pytest.approx(1 / 3)
    goals = streams.goal_check({"safety": safety, "ours": fused, "union": safety}, "ours")
    assert goals["recall_gain_vs_safety"]["met"] and goals["recall_gain_vs_union"]["met"]
    assert "recall_gain_vs_clahe" not in goals  # a baseline that did not run is left out, not invented
    worse = streams.goal_check({"safety": fused, "ours": safety}, "ours")
    assert not worse["recall_gain_vs_safety"]["met"] and worse["recall_gain_vs_safety"]["margin"] < 0
    assert "| ours |" in streams.format_table({"safety": safety, "ours": fused})


def test_the_node_holds_the_previous_frames_weather_in_a_paced_run():
    held = latched_sequence(["fog", None, "rain"])
    assert held[0] is None and held[1].condition == "fog" and held[2].condition == "fog"
    same = latched_sequence(["fog", None, "rain"], previous_frame=False)
    assert [h.condition for h in same] == ["fog", "fog", "rain"]
    assert latched_from_label("") is None and latched_from_label("snow", 1, "clahe_lab").recommended_filter


def test_overrides_are_spelled_as_the_node_reads_them():
    assert yaml_value(0.0) == "0.0" and yaml_value(0.25) == "0.25" and yaml_value(False) == "false"
    assert yaml_value(["a", "b"]) == '["a", "b"]' and yaml_value("tuned") == '"tuned"' and yaml_value(3) == "3"
    assert quality_overrides({"score_floor": 0.0}) == ["quality_node:score_floor:=0.0"]
    assert set(CONFIGURATIONS) == {"defaults", "paper", "clahe", "union"} and CONFIGURATIONS["defaults"] == {}
    expected = ("t", {"tile_rows": 0, "fusion": "nms", "nms_iou": 0.5})
    assert parse_config("t:tile_rows=0,fusion=nms,nms_iou=0.5") == expected
    with pytest.raises(ValueError):
        parse_config("t:tile_rows")


def test_every_configuration_is_a_valid_node_configuration():
    from cadenet_quality.node_parameters import node_values, pipeline_config

    for name, overrides in CONFIGURATIONS.items():
        config = pipeline_config(node_values(overrides=overrides))
        assert (config.fusion.fusion == "wbf") == (name == "defaults")
    with pytest.raises(ValueError, match="declares no parameter"):
        node_values(overrides={"no_such_parameter": 1})
    with pytest.raises(ValueError):
        node_values(overrides={"fusion": "average"})


def test_detections_equal():
    a = dets([[0, 0, 10, 10]], np.array([0.5]))
    assert detections_equal(a, dets([[0, 0, 10, 10.0005]], np.array([0.5])))
    assert not detections_equal(a, dets([[0, 0, 10, 11]], np.array([0.5])))
    assert not detections_equal(a, dets([[0, 0, 10, 10]], np.array([0.5]), np.array([7])))
    assert not detections_equal(a, Detections.empty())
