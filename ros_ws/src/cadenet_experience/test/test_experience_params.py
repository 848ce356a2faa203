"""experience_node's declared defaults are the paper's constants (config/experience.yaml is made from them)."""
from cadenet_experience.clip_weather import DEFAULT_PROMPTS, parse_prompts


def test_defaults_are_the_papers_constants():
    from cadenet_experience.experience_node import PARAMETERS

    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert defaults["k"] == 5                          # k = 5 nearest neighbours
    assert defaults["recommendation_gain"] == 2.0      # score = sim * exp(2 * delta_F1)
    assert defaults["clip_model"] == "ViT-B-32"        # CLIP ViT-B/32
    assert defaults["nice"] == 19                      # background, lowest priority
    assert defaults["weather_topic"] == "cadenet/weather"  # relative: /cadenet/weather at the root
    assert list(parse_prompts(defaults["clip_prompts"])) == list(parse_prompts(DEFAULT_PROMPTS))
