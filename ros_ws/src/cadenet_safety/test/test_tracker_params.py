"""tracker_node's declared parameters are exactly the ones config/tracker.yaml documents, with the
same defaults, and the preset logic of the node picks the right tracker configuration."""
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[1] / "config" / "tracker.yaml"


def _yaml_parameters() -> dict:
    document = yaml.safe_load(CONFIG.read_text())
    assert list(document) == ["tracker_node"]
    return document["tracker_node"]["ros__parameters"]


def test_parameters_match_the_yaml():
    from cadenet_safety.tracker_node import PARAMETERS  # imports rclpy: only inside the test

    declared = {spec.name: spec.default for spec in PARAMETERS}
    documented = _yaml_parameters()
    assert sorted(declared) == sorted(documented)
    for name, default in declared.items():
        assert documented[name] == default, f"{name}: yaml {documented[name]!r} != default {default!r}"
        assert type(documented[name]) is type(default), f"{name}: yaml type would not match the declared type"


def test_every_tracker_field_is_a_parameter():
    from dataclasses import fields

    from cadenet_safety.tracker import TrackerConfig
    from cadenet_safety.tracker_node import TRACKER_PARAMETERS

    assert [spec.name for spec in TRACKER_PARAMETERS] == [f.name for f in fields(TrackerConfig)]
    assert all(spec.description for spec in TRACKER_PARAMETERS)


def test_preset_with_overrides():
    from cadenet_safety.tracker import PRESETS
    from cadenet_safety.tracker_node import PARAMETERS, tracker_config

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
