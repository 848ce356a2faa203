"""The tuned CAPE routing (cape.TUNED_ROUTING) and its two filter presets."""
import cv2
import numpy as np
import pytest

from cadenet_quality import cape


def scene(height=96, width=128, contrast=0.35, level=170, seed=3):
    rng = np.random.default_rng(seed)
    texture = cv2.resize(rng.integers(0, 256, (12, 16, 3), np.uint8), (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(contrast * texture.astype(np.float32) + (1 - contrast) * level, 0, 255).astype(np.uint8)


def test_the_paper_routing_is_kept_and_both_are_named():
    assert cape.ROUTINGS["default"] is cape.DEFAULT_ROUTING
    assert cape.DEFAULT_ROUTING["fog"] == "dark_channel_dehaze" and cape.DEFAULT_ROUTING["snow"] == "clahe_lab"
    assert set(cape.TUNED_ROUTING) == set(cape.DEFAULT_ROUTING)
    assert all(name in cape.FILTERS for name in cape.TUNED_ROUTING.values())
    assert cape.TUNED_ROUTING == {"rain": "morphological_derain", "fog": "clahe_lab_strong",
                                  "sand": "dark_channel_dehaze_strong", "snow": "identity", "clear": "identity"}


def test_the_presets_are_their_functions_with_other_defaults():
    image = scene()
    strong = cape.enhance(image, "fog", 0.4, routing=cape.TUNED_ROUTING)
    by_params = cape.enhance(image, "fog", 0.4, filter_name="clahe_lab", params={"clahe_clip": 3.0})
    assert strong.filter_name == "clahe_lab" and strong.parameters["clip_limit"] == pytest.approx(3.0)
    np.testing.assert_array_equal(strong.image, by_params.image)
    # a stronger clip raises local contrast more than the paper's 2.0
    paper = cape.enhance(image, "fog", 0.4, filter_name="clahe_lab")
    assert cv2.Laplacian(strong.image, cv2.CV_32F).std() > cv2.Laplacian(paper.image, cv2.CV_32F).std()

    dehazed = cape.enhance(image, "sand", 0.25, routing=cape.TUNED_ROUTING)
    assert dehazed.filter_name == "dark_channel_dehaze"
    assert dehazed.parameters["alpha"] == pytest.approx(0.8)  # 0.7 + 0.4 * 0.25
    assert cape.enhance(image, "sand", 1.0, routing=cape.TUNED_ROUTING).parameters["alpha"] == pytest.approx(1.0)
    # the pipeline's switches reach the preset (it has them as parameters)
    assert {"guided_filter", "brightness_gate"} <= set(cape.FILTERS["dark_channel_dehaze_strong"].default_params)
    # and its parameter ranges are checked like the base filter's
    with pytest.raises(ValueError, match="alpha_base"):
        cape.enhance(image, "sand", 0.5, filter_name="dark_channel_dehaze_strong", params={"alpha_base": 2.0})


def test_tuned_snow_leaves_the_frame_alone():
    image = scene(level=220)
    result = cape.enhance(image, "snow", 0.9, routing=cape.TUNED_ROUTING)
    assert result.filter_name == "identity"
    np.testing.assert_array_equal(result.image, image)
    assert result.image is not image
