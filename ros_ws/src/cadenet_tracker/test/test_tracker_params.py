"""
tracker_node declares every TrackerConfig field, and its preset files layered over its defaults are the presets.

tools/render_parameters.py writes config/tracker.yaml from those declarations; tests/test_docs.py
checks it is current.
"""
import pytest


def test_every_tracker_field_is_a_parameter():
    from dataclasses import fields

    from cadenet_tracker.config import TrackerConfig
    from cadenet_tracker.node_parameters import TRACKER_PARAMETERS

    assert [spec.name for spec in TRACKER_PARAMETERS] == [f.name for f in fields(TrackerConfig)]
    assert all(spec.description and spec.dynamic for spec in TRACKER_PARAMETERS)


def test_a_preset_file_layered_over_the_defaults_is_the_preset_and_any_value_goes_on_top():
    import pathlib

    import yaml

    from cadenet_tracker.config import describe_config, PRESETS
    from cadenet_tracker.node_parameters import PARAMETER_PRESETS, PARAMETERS, tracker_config

    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert tracker_config(defaults) == PRESETS["tuned"] and describe_config(PRESETS["tuned"]) == "preset tuned"
    assert set(PARAMETER_PRESETS) == set(PRESETS) - {"tuned"}
    folder = pathlib.Path(__file__).resolve().parents[1] / "config" / "presets"
    for name in PARAMETER_PRESETS:  # the shipped files, as rcl reads them: later values win
        layer = yaml.safe_load((folder / f"{name}.yaml").read_text())["/**/tracker_node"]["ros__parameters"]
        assert tracker_config({**defaults, **layer}) == PRESETS[name], name
    paper = yaml.safe_load((folder / "paper.yaml").read_text())["/**/tracker_node"]["ros__parameters"]
    config = tracker_config({**defaults, **paper, "max_age": 30})  # a tuned value on top of the paper's preset
    assert config.max_age == 30 and config.late_fusion == "projection"
    assert describe_config(config).startswith("tuned, with") and "max_age" not in describe_config(config)
    with pytest.raises(ValueError):
        tracker_config({**defaults, "late_fusion": "sometimes"})


def test_motion_sync_pairs_each_safety_array_with_its_frames_motion_in_order():
    from cadenet_tracker.input_sync import MotionSync

    sync = MotionSync()
    assert sync.safety(1, "s1", now=0.0, wait=0.05, expect_motion=True) == []  # waits for its motion
    assert sync.motion(1, "m1") == [("s1", "m1")]
    assert sync.motion(2, "m2") == []  # the motion came first: kept
    assert sync.safety(2, "s2", now=0.1, wait=0.05, expect_motion=True) == [("s2", "m2")]
    assert sync.safety(3, "s3", now=0.2, wait=0.05, expect_motion=True) == []
    assert sync.safety(4, "s4", now=0.21, wait=0.05, expect_motion=True) == []
    assert sync.motion(4, "m4") == [("s3", None), ("s4", "m4")], "older arrays go first, without their motion"
    assert sync.safety(5, "s5", now=0.3, wait=0.05, expect_motion=True) == []
    assert sync.expired(0.33) == [] and sync.expired(0.36) == [("s5", None)]
    assert sync.safety(6, "s6", now=0.4, wait=0.05, expect_motion=False) == [("s6", None)], "nobody publishes it"
    assert len(sync) == 0
