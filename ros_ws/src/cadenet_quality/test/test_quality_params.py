"""
quality_node.

Its declared PARAMETERS are the pipeline's configuration plus the node's own, with the paper's constants as defaults
(config/quality.yaml is generated from them).
"""
import pytest

from cadenet_quality.pipeline import PRESETS, QualityConfig
from cadenet_quality.quality_node import PARAMETERS, pipeline_config


def test_every_pipeline_field_is_a_parameter_and_the_topics_are_relative():
    from cadenet_common.parameters import config_parameters

    names = [spec.name for spec in PARAMETERS]
    assert len(names) == len(set(names))
    assert {spec.name for spec in config_parameters(QualityConfig)} <= set(names)
    assert all(spec.description for spec in PARAMETERS)
    topics = [spec.default for spec in PARAMETERS if spec.name.endswith("_topic")]
    assert topics and not any(t.startswith("/") for t in topics)


def test_paper_constants_are_the_defaults():
    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert defaults["top2_threshold"] == 0.15 and defaults["nms_iou"] == 0.45
    # the paper's detector threshold is where every fusion scores the quality views: the baselines' view_min_score
    assert {preset["view_min_score"] for preset in PRESETS.values()} == {0.25} and defaults["confidence"] <= 0.25
    assert defaults["patch"] == 16 and defaults["bins"] == 16
    assert (defaults["fog_sigma_l"], defaults["fog_rho_e"]) == (35.0, 0.1)
    assert (defaults["rain_r_v"], defaults["rain_mu_s"]) == (3.0, 60.0)
    assert (defaults["haze_mu_s"], defaults["haze_sigma_l"]) == (40.0, 45.0)
    assert defaults["reliability_mode"] == "normalised_entropy" and defaults["threads"] == 1


def test_default_parameters_give_the_default_pipeline():
    params = {spec.name: spec.default for spec in PARAMETERS}
    params["single_view_model"] = ""  # where `make models` made it, the single view replaces the tiles (below)
    assert pipeline_config(params) == QualityConfig()
    params["reliability_mode"] = "paper_formula"
    params["fog_sigma_l"] = 30.0
    config = pipeline_config(params)
    assert config.reliability_mode == "paper_formula" and config.wem.fog_sigma_l == 30.0


def test_inconsistent_values_are_rejected():
    params = {spec.name: spec.default for spec in PARAMETERS}
    params["reliability_mode"] = "inverse"
    with pytest.raises(ValueError):
        pipeline_config(params)
    params = {spec.name: spec.default for spec in PARAMETERS}
    params["canny_low"] = 300.0
    with pytest.raises(ValueError, match="canny_low 300.0 must not exceed canny_high 200.0"):
        pipeline_config(params)


def test_latched_weather_from_message():
    from cadenet_msgs.msg import WeatherState

    from cadenet_quality.quality_node import latched_from_msg

    msg = WeatherState(condition="fog", severity=0.4, source=WeatherState.SOURCE_KNN,
                       recommended_filter="dark_channel_dehaze", filter_parameter_names=["alpha", "guided_filter"],
                       filter_parameter_values=[0.7, 0.0])
    latched = latched_from_msg(msg, received_at=12.5)
    assert latched.condition == "fog" and latched.source == WeatherState.SOURCE_KNN
    assert latched.filter_parameters == {"alpha": 0.7, "guided_filter": 0.0}
    assert latched.is_fresh(13.0, 2.0) and not latched.is_fresh(15.0, 2.0)


def test_the_single_view_replaces_the_tiles_only_where_its_model_exists(tmp_path, monkeypatch):
    from cadenet_quality.node_parameters import effective_values, node_values, pipeline_config

    monkeypatch.setenv("CADENET_MODEL_DIR", str(tmp_path))
    values = node_values(None, {"single_view_model": "made_960x544", "quality_model": "not_here_m"})
    assert effective_values(values) == values and pipeline_config(values).tile_rows == 2  # not made yet: tiles
    (tmp_path / "made_960x544_openvino_model").mkdir()
    effective = effective_values(values)
    assert effective["quality_model"] == "made_960x544" and effective["tile_rows"] == 0
    assert pipeline_config(values).tile_rows == 0
    (tmp_path / "not_here_m.pt").write_bytes(b"")  # the configured quality model is there: it wins, with tiles
    assert effective_values(values)["quality_model"] == "not_here_m" and pipeline_config(values).tile_rows == 2
    assert effective_values({**values, "single_view_model": ""})["tile_rows"] == 2
    assert effective_values({**values, "quality_model": "/nowhere/asked_for.onnx"})["tile_rows"] == 2  # a path
