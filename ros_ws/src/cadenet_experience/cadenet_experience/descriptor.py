"""
Scene descriptors for the SED: which feature blocks, how weighted, and the physical block.

ROS-free: numpy and OpenCV (the network part is in :mod:`cadenet_experience.embedding`).

Weather is global appearance (contrast, colour cast, haze veil, texture), not object semantics,
and the penultimate layer of an ImageNet network is the most semantic one. A descriptor here is
a weighted concatenation of L2-normalised blocks, L2-normalised again, so the SED, the cosine
k-NN and the recommendation work on it unchanged:

    descriptor = normalise([w_1 * normalise(block_1), ..., w_n * normalise(block_n)])

Blocks (all computed on the network's input copy, ``input_size`` x ``input_size``, so the small
cached frame gives the same descriptor as the full frame):

- ``embedding``: the backbone's penultimate layer, global-average-pooled (paper, M6b);
- ``stage<i>``: the spatial mean of an intermediate stage's feature maps (EfficientNet-Lite0
  blocks 4, 5, 6: 112, 192, 320 channels; ResNet50 layer2, layer3, layer4: 512, 1024, 2048);
- ``physics``: the 37 physical features of :func:`physical_features` (LAB/HSV statistics, the
  WEM's five features, dark-channel percentiles, atmospheric light, Laplacian/Sobel/high-pass
  energies, sky-half vs road-half statistics), log-compressed where heavy-tailed and z-scored
  with fixed reference statistics (:data:`PHYSICS_REFERENCE`, measured on the 1,027 DAWN images,
  no labels used).

Descriptors (the node's ``descriptor`` parameter):

=============  ====================================================  ==========  ==========
name           blocks (weight)                                       dimension   SED id
=============  ====================================================  ==========  ==========
``weather``    stage4, stage5, stage6 (1 each), physics (0.5)        661         ``<backbone>/weather-v1``
``multiblock`` stage4, stage5, stage6 (1 each)                       624         ``<backbone>/multiblock-v1``
``embedding``  embedding (1) -- the paper's M6b, the old default     1280        ``<backbone>``
``physics``    physics (1) -- no network, no weights, ~6 ms          37          ``physics-v1``
=============  ====================================================  ==========  ==========

(dimensions for efficientnet_lite0; resnet50's multiblock is layer2, layer3, layer4 = 3584).
``weather`` (the default) and its weights, weather_k and T were chosen on the even-index DAWN
images only (``python -m cadenet_evaluation.evaluate_descriptors`` prints the table and the
choice). The SED stores the descriptor id in its ``backbone`` column, so rows of another
descriptor (or another version of this one) are never compared with the active one.
``embedding`` keeps the plain backbone name as its id: SEDs written before descriptors existed
stay valid for it.

Change a block, a weight, a feature or the reference statistics and you must bump
:data:`DESCRIPTOR_VERSION`: stored vectors of the old recipe are then ignored, not mixed in.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import cv2
import numpy as np

from cadenet_common.image_statistics import atmospheric_light, dark_channel, wem_features

DESCRIPTOR_VERSION = 1

# -- physical features ------------------------------------------------------------------------
DARK_CHANNEL_PATCH = 11          # px on the 224 px copy (5 % of its width)
ATMOSPHERIC_TOP_FRACTION = 0.001  # A = mean colour of the top 0.1 % dark-channel pixels (as CAPE's DCP)
HIGH_PASS_SIGMA = 1.5            # px; high-frequency energy = RMS of grey minus its Gaussian blur
LOG_OFFSET = 1e-3

PHYSICAL_FEATURE_NAMES = (
    # the WEM's five (cadenet_quality.wem) and its b* offset
    "mu_L", "sigma_L", "mu_S", "rho_e", "r_v", "b_star",
    # colour cast and spread (sand: strong yellow/orange; snow: bright, unsaturated)
    "a_star", "a_std", "b_std", "s_std", "v_mean", "v_std",
    # brightness histogram quantiles of LAB L
    "L_q05", "L_q25", "L_q50", "L_q75", "L_q95",
    # haze: dark-channel percentiles and the atmospheric light's level and colour
    "dark_q10", "dark_q50", "dark_q90", "A_mean", "A_blue_minus_red", "A_green_minus_red",
    # texture: local contrast, gradient energy, orientation, high frequencies (rain streaks, snow flakes)
    "laplacian_rms", "sobel_rms", "gx_gy_ratio", "high_frequency_rms",
    # sky half vs road half
    "top_L_mean", "top_L_std", "top_b_star", "top_dark_mean", "top_S_mean",
    "bottom_L_mean", "bottom_L_std", "bottom_b_star", "bottom_dark_mean", "bottom_S_mean",
)
# Ratios and energies spread over orders of magnitude: compared as log(x + 1e-3).
LOG_FEATURES = ("rho_e", "r_v", "laplacian_rms", "sobel_rms", "gx_gy_ratio", "high_frequency_rms")

# Mean and standard deviation of each (log-compressed) feature over the 1,027 DAWN images at
# 224 x 224 (no labels used); `python -m cadenet_evaluation.evaluate_descriptors
# --print-physics-reference` recomputes them. Part of the descriptor: changing them needs a
# DESCRIPTOR_VERSION bump.
PHYSICS_REFERENCE: dict[str, tuple[float, float]] = {
    "mu_L": (152.445, 31.389), "sigma_L": (40.3159, 14.4385), "mu_S": (49.641, 57.4161),
    "rho_e": (-3.67244, 1.32182), "r_v": (0.0924665, 0.870513), "b_star": (5.94057, 16.1002),
    "a_star": (2.07239, 7.67126), "a_std": (2.82418, 2.20656), "b_std": (4.55609, 3.56088),
    "s_std": (20.0096, 13.4757), "v_mean": (158.192, 32.803), "v_std": (41.4831, 14.4214),
    "L_q05": (80.9652, 38.7244), "L_q25": (123.836, 37.734), "L_q50": (158.896, 36.5259),
    "L_q75": (185.012, 34.1696), "L_q95": (204.354, 30.8936), "dark_q10": (51.9221, 37.1505),
    "dark_q50": (108.173, 47.555), "dark_q90": (162.587, 50.7272), "A_mean": (206.966, 35.0989),
    "A_blue_minus_red": (-12.8072, 45.5716), "A_green_minus_red": (-4.60236, 21.1215),
    "laplacian_rms": (2.58388, 0.770064), "sobel_rms": (3.91234, 0.662217), "gx_gy_ratio": (-0.0361141, 0.252376),
    "high_frequency_rms": (1.6332, 0.718801), "top_L_mean": (166.168, 37.7407), "top_L_std": (29.8743, 17.9057),
    "top_b_star": (5.59101, 17.6558), "top_dark_mean": (122.999, 50.2328), "top_S_mean": (46.5551, 56.927),
    "bottom_L_mean": (138.721, 34.8395), "bottom_L_std": (34.5552, 14.7062), "bottom_b_star": (6.29013, 14.9909),
    "bottom_dark_mean": (92.4189, 40.7551), "bottom_S_mean": (52.7269, 59.7163),
}


def physical_features(small: np.ndarray) -> np.ndarray:
    """
    Return the raw physical features of one 8-bit BGR frame (float64, :data:`PHYSICAL_FEATURE_NAMES` order).

    Meant for the network's small input copy (~3-4 ms at 224 x 224 on one core).
    """
    if not isinstance(small, np.ndarray) or small.ndim != 3 or small.shape[2] != 3 or small.dtype != np.uint8:
        raise ValueError(f"need an 8-bit HxWx3 BGR image, got {getattr(small, 'dtype', type(small))} "
                         f"{getattr(small, 'shape', '')}")
    features = wem_features(small, analysis_width=0)  # the caller already downscaled: the frame as given
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB).astype(np.float32)
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV).astype(np.float32)
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    lightness, a_star, b_star = lab[..., 0], lab[..., 1] - 128.0, lab[..., 2] - 128.0
    saturation, value = hsv[..., 1], hsv[..., 2]
    features.update(a_star=a_star.mean(), a_std=a_star.std(), b_std=b_star.std(), s_std=saturation.std(),
                    v_mean=value.mean(), v_std=value.std())
    for name, q in zip(("L_q05", "L_q25", "L_q50", "L_q75", "L_q95"),
                       np.percentile(lightness, (5, 25, 50, 75, 95))):
        features[name] = q
    dark = dark_channel(small, DARK_CHANNEL_PATCH)
    for name, q in zip(("dark_q10", "dark_q50", "dark_q90"), np.percentile(dark, (10, 50, 90))):
        features[name] = q
    blue, green, red = atmospheric_light(small, dark, ATMOSPHERIC_TOP_FRACTION)
    features.update(A_mean=(blue + green + red) / 3.0, A_blue_minus_red=blue - red, A_green_minus_red=green - red)
    laplacian = cv2.Laplacian(grey, cv2.CV_32F)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1)
    grey32 = grey.astype(np.float32)
    high_pass = grey32 - cv2.GaussianBlur(grey32, (0, 0), HIGH_PASS_SIGMA)
    features.update(laplacian_rms=np.sqrt(np.mean(laplacian * laplacian)),
                    sobel_rms=np.sqrt(np.mean(gx * gx + gy * gy)),
                    gx_gy_ratio=np.abs(gx).mean() / (np.abs(gy).mean() + 1e-6),
                    high_frequency_rms=np.sqrt(np.mean(high_pass * high_pass)))
    half = small.shape[0] // 2
    for part, rows in (("top", slice(0, max(half, 1))), ("bottom", slice(half, None))):
        features[f"{part}_L_mean"] = lightness[rows].mean()
        features[f"{part}_L_std"] = lightness[rows].std()
        features[f"{part}_b_star"] = b_star[rows].mean()
        features[f"{part}_dark_mean"] = dark[rows].mean()
        features[f"{part}_S_mean"] = saturation[rows].mean()
    return np.array([float(features[name]) for name in PHYSICAL_FEATURE_NAMES], np.float64)


def compress_physical(raw: np.ndarray) -> np.ndarray:
    """log(x + 1e-3) of the :data:`LOG_FEATURES` columns of (..., 37) raw features; the rest as is."""
    compressed = np.array(raw, np.float64, copy=True)
    columns = [PHYSICAL_FEATURE_NAMES.index(name) for name in LOG_FEATURES]
    compressed[..., columns] = np.log(np.maximum(compressed[..., columns], 0.0) + LOG_OFFSET)
    return compressed


def reference_statistics(raw: np.ndarray) -> dict[str, tuple[float, float]]:
    """
    Mean and standard deviation of each compressed feature over the rows of ``raw`` (N, 37).

    How :data:`PHYSICS_REFERENCE` was made.
    """
    compressed = compress_physical(np.asarray(raw, np.float64))
    return {name: (float(compressed[:, i].mean()), float(compressed[:, i].std()))
            for i, name in enumerate(PHYSICAL_FEATURE_NAMES)}


def standardise_physical(raw: np.ndarray, reference: Mapping[str, tuple[float, float]] | None = None) -> np.ndarray:
    """
    Return the z-scores (float32) of raw features (..., 37), after the log compression.

    Against ``reference`` (default :data:`PHYSICS_REFERENCE`).
    """
    reference = PHYSICS_REFERENCE if reference is None else reference
    mean = np.array([reference[name][0] for name in PHYSICAL_FEATURE_NAMES])
    std = np.array([max(reference[name][1], 1e-9) for name in PHYSICAL_FEATURE_NAMES])
    return ((compress_physical(raw) - mean) / std).astype(np.float32)


# -- descriptor recipes -----------------------------------------------------------------------
PHYSICS_BLOCK = "physics"
EMBEDDING_BLOCK = "embedding"
# Intermediate stages per backbone: name -> the stage whose output is averaged (see embedding.py).
STAGES = {
    "efficientnet_lite0": ("stage4", "stage5", "stage6"),   # timm blocks[4..6]: 112, 192, 320 channels
    "resnet50": ("stage2", "stage3", "stage4"),             # layer2, layer3, layer4: 512, 1024, 2048
}
PHYSICS_WEIGHT = 0.5     # evaluate_descriptors: best of {0, 0.5, 0.75, 1, 1.5} on the even-index DAWN images


@dataclass(frozen=True)
class DescriptorSpec:
    """One descriptor recipe: (block, weight) pairs; ``"stages"`` expands to the backbone's STAGES."""

    name: str
    blocks: tuple[tuple[str, float], ...]
    description: str
    needs_network: bool = True

    def weights_for(self, backbone: str) -> dict[str, float]:
        """Block name -> weight, with ``"stages"`` expanded for ``backbone`` (insertion order = layout)."""
        weights: dict[str, float] = {}
        for block, weight in self.blocks:
            if block == "stages":
                if backbone not in STAGES:
                    raise ValueError(f"descriptor {self.name!r}: no stages known for backbone {backbone!r}")
                weights.update({stage: weight for stage in STAGES[backbone]})
            else:
                weights[block] = weight
        return weights

    def identifier(self, backbone: str) -> str:
        """Return the SED key: the descriptor id stored in each row (see the module doc)."""
        if self.name == "embedding":
            return backbone
        if not self.needs_network:
            return f"{self.name}-v{DESCRIPTOR_VERSION}"
        return f"{backbone}/{self.name}-v{DESCRIPTOR_VERSION}"


DESCRIPTORS: dict[str, DescriptorSpec] = {
    "weather": DescriptorSpec("weather", (("stages", 1.0), (PHYSICS_BLOCK, PHYSICS_WEIGHT)),
                              "intermediate-stage means + physical features (default: best on DAWN)"),
    "multiblock": DescriptorSpec("multiblock", (("stages", 1.0),), "intermediate-stage means of the backbone"),
    "embedding": DescriptorSpec("embedding", ((EMBEDDING_BLOCK, 1.0),),
                                "the backbone's penultimate layer (paper M6b; the old default)"),
    "physics": DescriptorSpec("physics", ((PHYSICS_BLOCK, 1.0),),
                              "physical features only: no network, no weights", needs_network=False),
}
DEFAULT_DESCRIPTOR = "weather"


def descriptor_spec(name: str) -> DescriptorSpec:
    if name not in DESCRIPTORS:
        raise ValueError(f"unknown descriptor {name!r}; one of {tuple(DESCRIPTORS)}")
    return DESCRIPTORS[name]


def normalise_rows(vectors: np.ndarray) -> np.ndarray:
    """Each row divided by its L2 norm (rows of zeros stay zero), float32."""
    vectors = np.asarray(vectors, np.float32)
    return vectors / np.maximum(np.linalg.norm(vectors, axis=-1, keepdims=True), 1e-12)


def assemble(blocks: Mapping[str, np.ndarray], weights: Mapping[str, float]) -> np.ndarray:
    """normalise([w * normalise(block) for each block]) for (N, d_i) blocks: (N, sum d_i) float32."""
    parts = [weight * normalise_rows(blocks[name]) for name, weight in weights.items() if weight > 0]
    if not parts:
        raise ValueError("a descriptor needs at least one block with a positive weight")
    return normalise_rows(np.concatenate(parts, axis=-1))


def layout(dimensions: Mapping[str, int], weights: Mapping[str, float]) -> dict[str, slice]:
    """Where each block lies in an assembled descriptor: name -> slice."""
    slices, start = {}, 0
    for name, weight in weights.items():
        if weight > 0:
            slices[name] = slice(start, start + int(dimensions[name]))
            start += int(dimensions[name])
    return slices
