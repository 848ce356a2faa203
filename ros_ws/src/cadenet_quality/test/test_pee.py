"""PEE: entropy of known patches, both reliability modes, padding, lookup at box centres."""
import numpy as np
import pytest

from cadenet_quality.pee import patch_entropy, reliability_at, reliability_map


def half_flat_half_noise(height=64, width=128, seed=0):
    rng = np.random.default_rng(seed)
    grey = np.full((height, width), 100, np.uint8)
    grey[:, width // 2:] = rng.integers(0, 256, (height, width - width // 2), dtype=np.uint8)
    return grey


def test_known_entropies():
    flat = np.full((16, 16), 77, np.uint8)
    assert patch_entropy(flat)[0, 0] == 0.0
    two_levels = np.zeros((16, 16), np.uint8)
    two_levels[:, 8:] = 255  # two equally filled bins: exactly 1 bit
    assert patch_entropy(two_levels)[0, 0] == pytest.approx(1.0)
    all_levels = (np.arange(256, dtype=np.uint8)).reshape(16, 16)  # 16 pixels in each of 16 bins: 4 bits
    assert patch_entropy(all_levels)[0, 0] == pytest.approx(4.0)


def test_matches_a_reference_loop():
    grey = np.random.default_rng(3).integers(0, 256, (48, 64), dtype=np.uint8) // 37 * 37
    fast = patch_entropy(grey)
    for r in range(3):
        for c in range(4):
            counts = np.bincount(grey[16 * r:16 * r + 16, 16 * c:16 * c + 16].ravel() // 16, minlength=16)
            p = counts[counts > 0] / 256.0
            assert fast[r, c] == pytest.approx(-(p * np.log2(p)).sum())


def test_default_reliability_high_on_texture_low_on_flat():
    rmap = reliability_map(half_flat_half_noise())
    assert rmap.grid.shape == (4, 8)
    assert np.all(rmap.grid[:, :4] == 0.0)   # flat
    assert np.all(rmap.grid[:, 4:] > 0.9)    # noise: nearly 4 bits
    # EG-NMS semantics: a box on the textured half is reliable
    r = reliability_at(rmap, np.array([[10, 10, 30, 30], [90, 10, 110, 30]], np.float32))
    assert r[0] < 0.1 < 0.9 < r[1]


def test_paper_formula_is_the_complement():
    grey = half_flat_half_noise()
    default = reliability_map(grey).grid
    literal = reliability_map(grey, mode="paper_formula").grid
    assert np.allclose(default + literal, 1.0, atol=1e-6)
    assert np.all(literal[:, :4] == 1.0)  # the literal formula calls a flat patch fully reliable


def test_sizes_not_multiple_of_patch_are_padded():
    grey = half_flat_half_noise(height=50, width=70)
    rmap = reliability_map(grey)
    assert rmap.grid.shape == (4, 5)
    full = rmap.full_resolution()
    assert full.shape == (50, 70) and full.dtype == np.float32
    assert full[5, 5] == pytest.approx(0.0, abs=1e-6) and full[45, 65] > 0.8
    assert np.all((full >= 0.0) & (full <= 1.0))


def test_full_resolution_is_bilinear_between_patch_centres():
    grey = half_flat_half_noise()
    rmap = reliability_map(grey)
    full = rmap.full_resolution()
    assert full.shape == grey.shape
    assert full[8, 8] == pytest.approx(rmap.grid[0, 0], abs=1e-6)   # a patch centre keeps its value
    row = full[8, 40:72]  # flat patch centre (55.5) to noise patch centre (71.5)
    assert np.all(np.diff(row) >= -1e-6)                            # monotone across the flat/noise border


def test_reliability_at_grid_and_full_map_agree_at_patch_centres():
    rmap = reliability_map(half_flat_half_noise(seed=5))
    boxes = np.array([[0, 0, 16, 16], [96, 32, 112, 48], [-50, -50, -10, -10], [500, 500, 600, 600]], np.float32)
    by_patch = reliability_at(rmap, boxes)
    by_grid = reliability_at(rmap.grid, boxes, patch_size=16)
    by_pixel = reliability_at(rmap.full_resolution(), boxes)
    assert np.array_equal(by_patch, by_grid)
    assert by_patch[2] == rmap.grid[0, 0] and by_patch[3] == rmap.grid[-1, -1]  # outside: nearest patch
    assert np.allclose(by_patch[:2], by_pixel[:2], atol=5e-3)  # half a pixel off the patch centre
    assert reliability_at(rmap, np.zeros((0, 4))).shape == (0,)


def test_bgr_input_and_bad_input():
    bgr = np.repeat(half_flat_half_noise()[..., None], 3, axis=2)
    assert np.allclose(reliability_map(bgr).grid, reliability_map(bgr[..., 0]).grid)
    with pytest.raises(ValueError):
        reliability_map(np.zeros((16, 16), np.float32))
    with pytest.raises(ValueError):
        reliability_map(bgr, mode="inverse")


def test_other_patch_and_bin_counts():
    grey = half_flat_half_noise()
    rmap = reliability_map(grey, patch_size=8, bins=8)
    assert rmap.grid.shape == (8, 16)
    assert np.all(rmap.grid[:, :8] == 0.0) and np.all(rmap.grid[:, 8:] > 0.8)
