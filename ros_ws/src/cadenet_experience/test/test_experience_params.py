"""experience_node's declared PARAMETERS match config/experience.yaml; its defaults are the paper's."""
import pathlib

import yaml

from cadenet_experience.clip_weather import DEFAULT_PROMPTS, parse_prompts

CONFIG = pathlib.Path(__file__).resolve().parents[1] / "config" / "experience.yaml"


def test_yaml_documents_every_declared_parameter_with_its_default():
    from cadenet_experience.experience_node import PARAMETERS

    documented = yaml.safe_load(CONFIG.read_text())["experience_node"]["ros__parameters"]
    declared = {spec.name: spec.default for spec in PARAMETERS}
    assert documented == declared  # same keys, same defaults
    assert {k: type(v) for k, v in documented.items()} == {k: type(v) for k, v in declared.items()}
    assert all(spec.description for spec in PARAMETERS)


def test_defaults_are_the_papers_constants():
    from cadenet_experience.experience_node import PARAMETERS

    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert defaults["k"] == 5                          # k = 5 nearest neighbours
    assert defaults["recommendation_gain"] == 2.0      # score = sim * exp(2 * delta_F1)
    assert defaults["clip_model"] == "ViT-B-32"        # CLIP ViT-B/32
    assert defaults["nice"] == 19                      # background, lowest priority
    assert defaults["weather_topic"] == "/cadenet/weather"
    assert list(parse_prompts(defaults["clip_prompts"])) == list(parse_prompts(DEFAULT_PROMPTS))
