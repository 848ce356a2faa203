"""CAPE filters on small synthetic images built here (known haze, known streaks, known contrast)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from cadenet_quality import cape
from cadenet_quality.filters.dehaze import atmospheric_light, dark_channel, guided_filter_coefficients, transmission_map
from cadenet_quality.filters.derain import streak_mask


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))


def colourful_scene(height: int, width: int, seed: int = 0) -> np.ndarray:
    """
    Haze-free radiance obeying the dark channel prior.

    6x6 px blocks of saturated colours (one channel near 0 in each) over a smooth texture, so every 15x15 window has a
    dark pixel.
    """
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(90, 230, (height // 6 + 1, width // 6 + 1, 3))
    dark = rng.integers(0, 3, blocks.shape[:2])
    blocks[np.arange(blocks.shape[0])[:, None], np.arange(blocks.shape[1])[None, :], dark] = rng.uniform(
        0, 25, blocks.shape[:2])
    scene = np.repeat(np.repeat(blocks, 6, axis=0), 6, axis=1)[:height, :width]
    return np.clip(scene, 0, 255).astype(np.uint8)


def hazy(scene: np.ndarray, transmission: np.ndarray, light) -> np.ndarray:
    """I = J t + A (1 - t)."""
    t = transmission[:, :, None]
    image = scene.astype(np.float64) * t + np.asarray(light, np.float64) * (1 - t)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def fog_case(height=120, width=240):
    scene = colourful_scene(height, width)
    # depth grows towards the top; the top rows are "sky" (t ~ 0.05, almost pure airlight)
    rows = np.linspace(0.05, 0.8, height)[:, None]
    transmission = np.repeat(rows, width, axis=1)
    light = (215.0, 222.0, 230.0)
    return scene, transmission, light, hazy(scene, transmission, light)


def textured(height=160, width=200, seed=1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.uniform(0, 255, (height, width)).astype(np.float32), (0, 0), 4)
    noise = (noise - noise.min()) / (noise.max() - noise.min())
    base = np.stack([70 + 60 * noise, 80 + 50 * noise[::-1], 90 + 40 * noise[:, ::-1]], axis=2)
    return np.clip(base, 0, 255).astype(np.uint8)


def add_streaks(image: np.ndarray, count: int, seed: int = 2, length: int = 24, boost: int = 90):
    """Thin (1 px) bright vertical streaks; returns the streaky image and the streak mask."""
    rng = np.random.default_rng(seed)
    height, width = image.shape[:2]
    mask = np.zeros((height, width), bool)
    for x, y in zip(rng.integers(2, width - 2, count), rng.integers(0, height - length, count)):
        mask[y:y + length, x] = True
    out = image.astype(np.int16)
    out[mask] += boost
    return np.clip(out, 0, 255).astype(np.uint8), mask


# ---------- fog: dark channel prior ----------

@pytest.mark.parametrize("guided", [1, 0])
def test_dcp_recovers_synthetic_haze_closer_than_input(guided):
    scene, _, _, image = fog_case()
    before = psnr(image, scene)
    plain = cape.dark_channel_dehaze(image, 1.0, guided_filter=guided, post_clahe_clip=0)
    default = cape.dark_channel_dehaze(image, 1.0, guided_filter=guided)
    assert plain.image.dtype == np.uint8 and plain.image.shape == image.shape
    assert plain.info["gate_taken"] == 0.0
    assert psnr(plain.image, scene) > before + 3.0, (psnr(plain.image, scene), before)
    assert psnr(default.image, scene) > before + 1.0, (psnr(default.image, scene), before)


def test_dcp_estimates_the_airlight_from_the_haziest_pixels():
    _, _, light, image = fog_case()
    estimate = atmospheric_light(image, dark_channel(image, 15), 0.001)
    assert np.all(np.abs(estimate - np.asarray(light)) < 20), estimate
    result = cape.dark_channel_dehaze(image, 0.5)
    assert abs(result.info["atmospheric_light_mean"] - np.mean(light)) < 20


def test_dcp_downscaled_estimate_still_recovers():
    scene, _, _, image = fog_case(240, 480)
    result = cape.dark_channel_dehaze(image, 1.0, post_clahe_clip=0, work_width=160)
    assert psnr(result.image, scene) > psnr(image, scene) + 3.0


def test_guided_filter_puts_the_transmission_edge_on_the_depth_edge():
    scene = colourful_scene(120, 240, seed=3)
    transmission = np.full((120, 240), 0.85)
    transmission[:, 120:] = 0.25  # near object left, far haze right: a depth step at x = 120
    transmission[:8] = 0.03       # sky for the airlight
    image = hazy(scene, transmission, (220, 220, 220))

    def steepest_step(guided):
        t = transmission_map(image, 1.0, alpha=1.0, guided_filter=guided, guided_radius=12)
        assert t.dtype == np.float32 and t.shape == image.shape[:2]
        assert 0.1 <= t.min() and t.max() <= 1.0
        return int(np.argmax(np.abs(np.diff(t[20:].mean(axis=0))))) + 1  # first column after the step

    # the 15x15 min filter drags the near T ~7 px into the far region (DCP's halo) ...
    assert steepest_step(0) >= 124
    # ... the guided filter snaps T's step back onto the image edge
    assert abs(steepest_step(1) - 120) <= 1


def test_guided_filter_is_edge_preserving():
    guide = np.zeros((40, 40), np.float32)
    guide[:, 20:] = 1.0
    a, b = guided_filter_coefficients(guide, guide.copy(), 4, 1e-6)
    filtered = a * guide + b
    assert np.abs(filtered - guide).max() < 0.01
    box = cv2.boxFilter(guide, -1, (9, 9))
    assert np.abs(box - guide).max() > 0.3  # a box filter would have blurred the step


def test_brightness_gate_takes_the_clahe_path_on_a_dark_frame():
    _, _, _, image = fog_case()
    night = (image.astype(np.float32) * 0.25).astype(np.uint8)  # mean L far below 80
    gated = cape.dark_channel_dehaze(night, 0.5)
    assert gated.info["gate_taken"] == 1.0
    assert gated.info["l_mean"] < gated.parameters["night_l_mean"]
    assert "atmospheric_light_mean" not in gated.info
    expected = cape.clahe_lab(night, 0.5, clahe_clip=gated.parameters["post_clahe_clip"]).image
    assert np.array_equal(gated.image, expected)
    ungated = cape.dark_channel_dehaze(night, 0.5, brightness_gate=0)
    assert ungated.info["gate_taken"] == 0.0
    assert not np.array_equal(ungated.image, gated.image)
    # the gate is about darkness: the bright hazy frame goes through DCP
    assert cape.dark_channel_dehaze(image, 0.5).info["gate_taken"] == 0.0


def test_dcp_does_not_darken_a_clear_dark_free_frame_into_black():
    scene, _, _, _ = fog_case()
    out = cape.dark_channel_dehaze(scene, 0.5).image  # haze-free input
    assert abs(float(out.mean()) - float(scene.mean())) < 40


# ---------- rain: morphological derain ----------

def test_streak_mask_finds_vertical_streaks_only():
    clean = textured()
    streaky, truth = add_streaks(clean, 40)
    dots = clean.copy()
    dots[::9, ::9] = 255  # isolated bright points: not streak-shaped
    grey = cv2.cvtColor(streaky, cv2.COLOR_BGR2GRAY)
    mask = streak_mask(grey, 20, 5, 7) > 0
    assert mask[truth].mean() > 0.9
    assert mask[~truth].mean() < 0.01
    assert not streak_mask(cv2.cvtColor(dots, cv2.COLOR_BGR2GRAY), 20, 5, 7).any()


def test_derain_removes_streak_energy():
    clean = textured()
    streaky, truth = add_streaks(clean, 40)
    no_tone = {"gamma_min": 1.0, "gamma_max": 1.0, "clahe_clip": 0, "bilateral_d": 0}
    result = cape.morphological_derain(streaky, 0.5, **no_tone)
    assert result.parameters["rain_low"] < result.info["rain_fraction"] < result.parameters["rain_high"]
    assert result.info["streak_branch"] == 1.0
    before = np.abs(streaky.astype(np.int32) - clean)[truth].mean()
    after = np.abs(result.image.astype(np.int32) - clean)[truth].mean()
    assert after < 0.3 * before, (after, before)
    # away from the streaks the image is left alone
    far = ~cv2.dilate(truth.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    assert np.abs(result.image.astype(np.int32) - clean)[far].mean() < 1.0


@pytest.mark.parametrize("inpaint_scale", [0.5, 1.0])
def test_full_derain_pipeline_reduces_the_streak_residual(inpaint_scale):
    clean = textured()
    streaky, truth = add_streaks(clean, 40)
    reference = cape.morphological_derain(clean, 0.5, inpaint_scale=inpaint_scale).image
    result = cape.morphological_derain(streaky, 0.5, inpaint_scale=inpaint_scale).image
    plain = cape.morphological_derain(streaky, 0.5, rain_low=1.0).image  # stages 3-5 only
    residual = np.abs(result.astype(np.int32) - reference)[truth].mean()
    untouched = np.abs(plain.astype(np.int32) - reference)[truth].mean()
    assert residual < 0.4 * untouched, (residual, untouched)


def test_heavy_rain_takes_the_median_blend_with_severity_weight():
    clean = textured()
    heavy = clean.astype(np.int16)
    heavy[:, ::3] += 90  # every third column a streak: rho ~ 0.33
    heavy = np.clip(heavy, 0, 255).astype(np.uint8)
    low, high = (cape.morphological_derain(heavy, s) for s in (0.0, 1.0))
    assert low.info["rain_fraction"] >= 0.30 and low.info["streak_branch"] == 2.0
    assert low.parameters["blend_weight"] == pytest.approx(0.5)
    assert high.parameters["blend_weight"] == pytest.approx(0.8)
    # more blending, less of the stripe pattern left

    def stripe(img):
        return float(np.abs(np.diff(img[:, :, 1].astype(np.float64), axis=1)).mean())

    assert stripe(high.image) < stripe(low.image) < stripe(heavy)


def test_derain_severity_lowers_the_streak_threshold():
    image = textured()
    assert cape.morphological_derain(image, 0.0).parameters["streak_threshold"] == pytest.approx(20.0)
    assert cape.morphological_derain(image, 1.0).parameters["streak_threshold"] == pytest.approx(10.0)
    faint, truth = add_streaks(textured(), 40, boost=15)  # 15 grey levels: only heavy rain sees them
    assert cape.morphological_derain(faint, 0.0).info["rain_fraction"] < \
        cape.morphological_derain(faint, 1.0).info["rain_fraction"]


def test_conditional_gamma_follows_the_paper_rule():
    dark = (textured() * 0.5).astype(np.uint8)
    result = cape.morphological_derain(dark, 0.5)
    mu = result.info["l_mean"]
    assert mu < 130 and result.info["gamma_applied"] == 1.0
    assert result.info["gamma"] == pytest.approx(min(1.40, max(1.05, 130 / max(mu, 30))))
    assert result.image.mean() > dark.mean()  # brightened
    bright = np.full((64, 64, 3), 200, np.uint8)
    assert cape.morphological_derain(bright, 0.5).info["gamma_applied"] == 0.0


# ---------- sand / snow: CLAHE on L ----------

def low_contrast(height=128, width=128):
    rng = np.random.default_rng(4)
    pattern = cv2.GaussianBlur(rng.uniform(-1, 1, (height, width)).astype(np.float32), (0, 0), 3)
    pattern /= np.abs(pattern).max()
    tint = np.array([90.0, 130.0, 170.0])  # orange-ish (BGR), like sand
    return np.clip(tint + 12 * pattern[:, :, None], 0, 255).astype(np.uint8)


def mean_hue_shift(a: np.ndarray, b: np.ndarray) -> float:
    def hue(img):
        return cv2.cvtColor(img, cv2.COLOR_BGR2HSV_FULL)[:, :, 0].astype(np.float64) * (2 * np.pi / 256)

    difference = np.angle(np.exp(1j * (hue(a) - hue(b))))
    return float(np.degrees(np.abs(difference)).mean())


@pytest.mark.parametrize("params", [{}, {"lab_exact": 1}, {"clahe_work_scale": 1.0}])
def test_clahe_raises_local_contrast_and_keeps_hue(params):
    image = low_contrast()
    result = cape.clahe_lab(image, 0.5, **params)

    def lightness(img):
        return cv2.cvtColor(img, cv2.COLOR_BGR2LAB)[:, :, 0].astype(np.float64)

    assert lightness(result.image).std() > 1.5 * lightness(image).std()
    assert mean_hue_shift(result.image, image) < 8.0
    assert result.parameters["clip_limit"] == pytest.approx(2.0)


def test_clahe_severity_gain_scales_the_clip():
    image = low_contrast()
    assert cape.clahe_lab(image, 1.0).parameters["clip_limit"] == pytest.approx(2.0)  # paper: fixed
    scaled = cape.clahe_lab(image, 1.0, clahe_clip_gain=2.0)
    assert scaled.parameters["clip_limit"] == pytest.approx(4.0)

    def l_std(img):
        return cv2.cvtColor(img, cv2.COLOR_BGR2LAB)[:, :, 0].std()

    assert l_std(scaled.image) > l_std(cape.clahe_lab(image, 1.0).image)


# ---------- registry and routing ----------

@pytest.fixture
def scratch_filter():
    calls = []

    def invert(bgr, severity=0.5, **params):
        calls.append((severity, params))
        return cape.Enhancement(255 - bgr, "test_invert", dict(params), {}, {})

    cape.register_filter("test_invert", invert, {"strength": 1.0}, "inverts, for the test")
    yield calls
    cape.FILTERS.pop("test_invert", None)


def test_registered_filter_is_used_by_name(scratch_filter):
    image = low_contrast(16, 16)
    result = cape.enhance(image, "fog", 0.3, filter_name="test_invert", params={"strength": 2.0})
    assert result.filter_name == "test_invert"
    assert np.array_equal(result.image, 255 - image)
    assert scratch_filter == [(0.3, {"strength": 2.0})]
    cape.enhance(image, "fog", 0.3, filter_name="test_invert")
    assert scratch_filter[-1][1] == {"strength": 1.0}  # the registered defaults
    routed = cape.enhance(image, "snow", 0.3, routing={"snow": "test_invert"})
    assert routed.filter_name == "test_invert"


def test_default_routing_and_unknown_names():
    image = low_contrast(32, 32)
    assert cape.DEFAULT_ROUTING == {"rain": "morphological_derain", "fog": "dark_channel_dehaze",
                                    "sand": "clahe_lab", "snow": "clahe_lab", "clear": "identity"}
    for condition, name in cape.DEFAULT_ROUTING.items():
        assert cape.enhance(image, condition, 0.5).filter_name == name
    assert cape.enhance(image, " Fog ", 0.5).filter_name == "dark_channel_dehaze"
    unknown = cape.enhance(image, "volcanic_ash", 0.5)
    assert unknown.filter_name == "identity" and np.array_equal(unknown.image, image)
    with pytest.raises(ValueError, match="dark_channel_dehaze"):
        cape.enhance(image, "fog", 0.5, filter_name="no_such_filter")
    with pytest.raises(ValueError, match="registered"):
        cape.enhance(image, "fog", 0.5, routing={"fog": "no_such_filter"})


@pytest.mark.parametrize("severity, alpha", [(0.0, 0.5), (0.25, 0.6), (0.5, 0.7), (1.0, 0.9), (3.0, 0.9)])
def test_parameters_reflect_severity(severity, alpha):
    result = cape.enhance(fog_case()[3], "fog", severity)
    assert result.parameters["alpha"] == pytest.approx(alpha)
    assert result.parameters["patch_size"] == 15 and result.parameters["t_min"] == pytest.approx(0.1)
    assert all(isinstance(v, float) for v in result.parameters.values())


def test_recorded_parameters_replay_the_same_image():
    image = fog_case()[3]
    first = cape.enhance(image, "fog", 0.8)
    replay = cape.enhance(image, "fog", 0.1, params=first.parameters)  # alpha fixed by the record
    assert replay.parameters["alpha"] == pytest.approx(first.parameters["alpha"])
    assert np.array_equal(replay.image, first.image)


def test_bad_parameters_and_severity_raise_value_error():
    image = low_contrast(32, 32)
    with pytest.raises(ValueError, match="unknown parameter"):
        cape.enhance(image, "fog", 0.5, params={"alhpa_base": 0.6})
    with pytest.raises(ValueError, match="t_min"):
        cape.enhance(image, "fog", 0.5, params={"t_min": 0.0})
    with pytest.raises(ValueError, match="not a number"):
        cape.enhance(image, "rain", 0.5, params={"clahe_clip": "high"})
    with pytest.raises(ValueError, match="severity"):
        cape.enhance(image, "sand", float("nan"))
    with pytest.raises(ValueError, match="dtype"):
        cape.enhance(image.astype(np.float32), "sand", 0.5)
    with pytest.raises(ValueError, match="shape"):
        cape.enhance(image[:, :, 0], "sand", 0.5)


# ---------- output contract and edge cases ----------

EDGE_IMAGES = {
    "black": np.zeros((32, 32, 3), np.uint8),
    "white": np.full((32, 32, 3), 255, np.uint8),
    "one_pixel": np.array([[[10, 200, 90]]], np.uint8),
    "tiny_8x8": np.random.default_rng(5).integers(0, 256, (8, 8, 3)).astype(np.uint8),
    "strip_3x300": np.random.default_rng(6).integers(0, 256, (3, 300, 3)).astype(np.uint8),
    "non_contiguous": np.random.default_rng(7).integers(0, 256, (40, 60, 3)).astype(np.uint8)[:, ::2],
}


@pytest.mark.parametrize("name", ["morphological_derain", "dark_channel_dehaze", "clahe_lab", "identity"])
@pytest.mark.parametrize("case", sorted(EDGE_IMAGES))
def test_edge_cases_keep_the_contract(name, case):
    image = EDGE_IMAGES[case]
    original = image.copy()
    for severity in (0.0, 1.0):
        result = cape.enhance(image, "x", severity, filter_name=name)
        assert isinstance(result, cape.Enhancement) and result.filter_name == name
        assert result.image.dtype == np.uint8 and result.image.shape == image.shape
        assert result.image is not image
        assert all(np.isfinite(v) for v in result.info.values())
        assert all(np.isfinite(v) for v in result.parameters.values())
        assert all(v >= 0 for v in result.stage_times.values())
    assert np.array_equal(image, original)  # the input is never written


def test_black_and_white_frames_stay_black_and_white():
    # a frame-sized flat image (CLAHE's clip floor lifts tiny flat tiles, so not 32x32)
    black, white = np.zeros((180, 320, 3), np.uint8), np.full((180, 320, 3), 255, np.uint8)
    for name in ("dark_channel_dehaze", "clahe_lab", "morphological_derain"):
        assert cape.enhance(black, "x", 1.0, filter_name=name).image.max() <= 8, name
        assert cape.enhance(white, "x", 1.0, filter_name=name).image.min() >= 247, name
