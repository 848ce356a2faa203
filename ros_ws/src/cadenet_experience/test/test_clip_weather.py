"""CLIP zero-shot weather: prompts define the conditions (plumbing only: random weights)."""
import time

import numpy as np
import pytest

from cadenet_common.conditions import SOURCE_CLIP
from cadenet_experience import clip_weather
from cadenet_experience.clip_weather import (ClipUnavailableError, ClipWeatherClassifier, DEFAULT_PROMPTS,
                                             format_prompts, load_clip, parse_prompts)


def test_prompts_parse_into_conditions_in_order():
    parsed = parse_prompts(["Fog: a foggy road", "rain: a rainy road", "fog :  mist over a street"])
    assert list(parsed) == ["fog", "rain"]
    assert parsed["fog"] == ["a foggy road", "mist over a street"]
    assert parse_prompts(format_prompts(parsed)) == parsed
    default = parse_prompts(DEFAULT_PROMPTS)
    assert list(default) == ["fog", "rain", "sand", "snow", "clear"]
    for bad in (["no separator here"], [": empty condition"], ["fog:   "], []):
        with pytest.raises(ValueError):
            parse_prompts(bad)


@pytest.fixture(scope="module")
def random_clip():
    open_clip = pytest.importorskip("open_clip")
    model, _, preprocess = open_clip.create_model_and_transforms("ViT-B-32", pretrained=None)
    return model, preprocess, open_clip.get_tokenizer("ViT-B-32")


def test_a_new_prompt_adds_a_weather_category(random_clip):
    model, preprocess, tokenizer = random_clip
    classifier = ClipWeatherClassifier(model, preprocess, tokenizer, DEFAULT_PROMPTS)
    frame = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    before = classifier.classify(frame)
    assert before.conditions == ("fog", "rain", "sand", "snow", "clear")
    assert before.source == SOURCE_CLIP and before.probabilities.shape == (5,)
    assert before.probabilities.sum() == pytest.approx(1.0)
    assert classifier.text_features.shape == (5, 512)
    old_features = classifier.text_features.copy()

    classifier.set_prompts(list(DEFAULT_PROMPTS) + ["smoke: a road in thick wildfire smoke"])
    after = classifier.classify(frame)
    assert after.conditions == ("fog", "rain", "sand", "snow", "clear", "smoke")
    assert after.probabilities.shape == (6,) and after.probabilities.sum() == pytest.approx(1.0)
    assert classifier.text_features.shape == (6, 512)
    # the old conditions' text features are unchanged: only the new prompt was added
    np.testing.assert_allclose(classifier.text_features[:5], old_features, atol=1e-5)


def test_several_prompts_of_a_condition_are_one_class(random_clip):
    model, preprocess, tokenizer = random_clip
    classifier = ClipWeatherClassifier(model, preprocess, tokenizer, {"fog": ["a foggy road", "dense fog"],
                                                                      "snow": ["a snowy road"]})
    assert classifier.conditions == ("fog", "snow")
    norms = np.linalg.norm(classifier.text_features, axis=1)
    assert norms == pytest.approx([1.0, 1.0], abs=1e-5)
    probabilities = classifier.probabilities([np.zeros((64, 64, 3), np.uint8)] * 3)
    assert probabilities.shape == (3, 2)


def test_missing_weights_fail_fast_with_the_reason(monkeypatch, tmp_path):
    pytest.importorskip("open_clip")
    with pytest.raises(ClipUnavailableError, match="does not exist"):
        load_clip(weights=str(tmp_path / "missing.pt"))
    with pytest.raises(ClipUnavailableError, match="no pretrained tag"):
        load_clip(pretrained="no_such_tag")
    with pytest.raises(ClipUnavailableError, match="no CLIP weights configured"):
        load_clip(pretrained="", weights="")
    # offline: the probe fails, huggingface_hub is told to use its cache only, no 46 s of retries
    monkeypatch.setattr(clip_weather, "host_reachable", lambda url, timeout=2.0: (False, "probe: offline"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "empty_hf_home"))  # an empty cache, wherever this runs
    monkeypatch.setattr("huggingface_hub.constants.HF_HUB_CACHE", str(tmp_path / "empty_hf_home" / "hub"),
                        raising=False)
    start = time.monotonic()
    with pytest.raises(ClipUnavailableError, match="unreachable"):
        load_clip(pretrained="openai")
    assert time.monotonic() - start < 30
