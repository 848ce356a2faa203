"""experience_node's declared defaults are the paper's constants (config/experience.yaml is made from them)."""
from cadenet_experience.clip_weather import DEFAULT_PROMPTS, parse_prompts


def test_defaults_are_the_papers_constants():
    from cadenet_experience.node_parameters import PARAMETERS

    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert defaults["k"] == 5                          # k = 5 nearest neighbours
    assert defaults["recommendation_gain"] == 2.0      # score = sim * exp(2 * delta_F1)
    assert defaults["clip_model"] == "ViT-B-32"        # CLIP ViT-B/32
    assert defaults["nice"] == 19                      # background, lowest priority
    assert defaults["weather_topic"] == "cadenet/weather"  # relative: /cadenet/weather at the root
    assert list(parse_prompts(defaults["clip_prompts"])) == list(parse_prompts(DEFAULT_PROMPTS))


def test_the_source_ids_are_the_messages():
    import pytest

    msg = pytest.importorskip("cadenet_msgs.msg", reason="cadenet_msgs not built")
    from cadenet_common import conditions

    ids = {name: value for name, value in vars(conditions).items()
           if name.startswith("SOURCE_") and name != "SOURCE_NAMES"}
    assert ids["SOURCE_CLASSIFIER"] == 4
    assert ids == {name: getattr(msg.WeatherState, name) for name in dir(msg.WeatherState)
                   if name.startswith("SOURCE_")}
    assert set(conditions.SOURCE_NAMES) == set(ids.values())
