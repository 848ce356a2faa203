"""
tracker_node declares every TrackerConfig field, and its preset logic picks the right configuration.

tools/render_parameters.py writes config/tracker.yaml from those declarations; tests/test_docs.py
checks it is current.
"""
from types import SimpleNamespace

import pytest


def test_every_tracker_field_is_a_parameter():
    from dataclasses import fields

    from cadenet_tracker.tracker import TrackerConfig
    from cadenet_tracker.tracker_node import TRACKER_PARAMETERS

    assert [spec.name for spec in TRACKER_PARAMETERS] == [f.name for f in fields(TrackerConfig)]
    assert all(spec.description and spec.dynamic for spec in TRACKER_PARAMETERS)


def test_preset_with_overrides():
    from cadenet_tracker.tracker import PRESETS
    from cadenet_tracker.tracker_node import PARAMETERS, tracker_config

    values = {spec.name: spec.default for spec in PARAMETERS}
    assert tracker_config(SimpleNamespace(**values)) == PRESETS["tuned"]
    values["preset"] = "paper"
    assert tracker_config(SimpleNamespace(**values)) == PRESETS["paper"]
    values["iou_threshold"] = 0.5  # set explicitly: overrides the preset
    config = tracker_config(SimpleNamespace(**values))
    assert config.iou_threshold == 0.5 and config.max_age == PRESETS["paper"].max_age
    values["late_fusion"] = "sometimes"
    with pytest.raises(ValueError):
        tracker_config(SimpleNamespace(**values))
