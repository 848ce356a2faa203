"""
Zero-shot weather with CLIP (paper, module 6a): frame and prompts in one space, cosine ranked.

The conditions are whatever the prompts name: each prompt is a ``"condition: text"`` string
(a ROS parameter cannot hold a dict), several prompts per condition are averaged (prompt
ensembling: the mean of their unit text embeddings, renormalised). A new weather category is a
new prompt and nothing else.

    p(condition) = softmax_c( logit_scale * cos(image, text_c) )

Weights (ViT-B-32 by default): ``weights`` (a local checkpoint path) first, else the open_clip
pretrained tag ``pretrained`` ("openai", "laion2b_s34b_b79k", ...) from the Hugging Face cache or
its download. No CLIP weights exist on the project's offline machines; :func:`load_clip` then
raises :class:`ClipUnavailableError` within about two seconds (one TCP probe, then
cache-only), with the reason, instead of huggingface_hub's ~46 s of retries. For OpenAI
checkpoint files use the model name "ViT-B-32-quickgelu" (their activation).
"""
from __future__ import annotations

from collections import OrderedDict
import os
import pathlib
from typing import Mapping, Sequence

import cv2
import numpy as np

from cadenet_common.conditions import SOURCE_CLIP
from cadenet_experience.offline import host_reachable, hugging_face_endpoint, hugging_face_offline
from cadenet_experience.weather_estimate import WeatherEstimate

DEFAULT_MODEL = "ViT-B-32"
DEFAULT_PRETRAINED = "openai"
DEFAULT_PROMPTS = (
    "fog: a photo of a road in dense fog",
    "fog: a hazy, misty street with low visibility",
    "rain: a photo of a road in heavy rain",
    "rain: a wet street seen through a rainy windshield",
    "sand: a photo of a road in a sandstorm",
    "sand: a dusty road under an orange sky full of sand",
    "snow: a photo of a road in a snowstorm",
    "snow: a snowy street covered in snow",
    "clear: a photo of a road on a clear sunny day",
)


class ClipUnavailableError(RuntimeError):
    """CLIP cannot be used; the message says why (no weights, offline, open_clip missing)."""


def parse_prompts(prompts: Sequence[str]) -> "OrderedDict[str, list[str]]":
    """
    ``["fog: a foggy road", ...]`` -> {"fog": ["a foggy road", ...]}, in first-seen order.

    Condition names are lower-cased and stripped; a string without a ``:`` or with an empty
    side raises ValueError naming it.
    """
    parsed: OrderedDict[str, list[str]] = OrderedDict()
    for item in prompts:
        condition, separator, text = str(item).partition(":")
        condition, text = condition.strip().lower(), text.strip()
        if not separator or not condition or not text:
            raise ValueError(f"CLIP prompt {item!r} is not 'condition: prompt text'")
        parsed.setdefault(condition, []).append(text)
    if not parsed:
        raise ValueError("no CLIP prompts given")
    return parsed


def format_prompts(prompts: Mapping[str, Sequence[str]]) -> list[str]:
    """Return the inverse of :func:`parse_prompts`."""
    return [f"{condition}: {text}" for condition, texts in prompts.items() for text in texts]


class ClipWeatherClassifier:
    """CLIP zero-shot weather over prompt-defined conditions (see the module doc)."""

    def __init__(self, model, preprocess, tokenizer, prompts: Sequence[str] | Mapping[str, Sequence[str]],
                 device: str = "cpu", description: str = ""):
        import torch

        self._torch = torch
        self.model = model.eval()
        self.preprocess = preprocess
        self.tokenizer = tokenizer
        self.device = device
        self.description = description
        self.set_prompts(prompts)

    def set_prompts(self, prompts: Sequence[str] | Mapping[str, Sequence[str]]) -> None:
        """Replace the prompts (and so the conditions); encodes the texts once."""
        parsed = parse_prompts(format_prompts(prompts) if isinstance(prompts, Mapping) else prompts)
        texts = [text for texts in parsed.values() for text in texts]
        owner = np.repeat(np.arange(len(parsed)), [len(t) for t in parsed.values()])
        with self._torch.inference_mode():
            tokens = self.tokenizer(texts).to(self.device)
            features = self.model.encode_text(tokens).float().cpu().numpy()
        features /= np.maximum(np.linalg.norm(features, axis=1, keepdims=True), 1e-12)
        class_features = np.stack([features[owner == i].mean(axis=0) for i in range(len(parsed))])
        class_features /= np.maximum(np.linalg.norm(class_features, axis=1, keepdims=True), 1e-12)
        self.prompts = parsed
        self.conditions = tuple(parsed)
        self.text_features = class_features.astype(np.float32)
        scale = getattr(self.model, "logit_scale", None)
        self.logit_scale = float(scale.exp().item()) if scale is not None else 100.0

    def image_features(self, images_bgr: Sequence[np.ndarray]) -> np.ndarray:
        """(N, D) unit image embeddings."""
        from PIL import Image

        batch = self._torch.stack([
            self.preprocess(Image.fromarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))) for image in images_bgr])
        with self._torch.inference_mode():
            features = self.model.encode_image(batch.to(self.device)).float().cpu().numpy()
        return features / np.maximum(np.linalg.norm(features, axis=1, keepdims=True), 1e-12)

    def probabilities(self, images_bgr: Sequence[np.ndarray]) -> np.ndarray:
        """(N, C) softmax over the conditions, in ``self.conditions`` order."""
        logits = self.logit_scale * (self.image_features(images_bgr) @ self.text_features.T)
        logits -= logits.max(axis=1, keepdims=True)
        exp = np.exp(logits)
        return exp / exp.sum(axis=1, keepdims=True)

    def classify(self, bgr: np.ndarray) -> WeatherEstimate:
        return WeatherEstimate.from_scores(self.conditions, self.probabilities([bgr])[0], SOURCE_CLIP)


def load_clip(prompts: Sequence[str] | Mapping[str, Sequence[str]] = DEFAULT_PROMPTS,
              model_name: str = DEFAULT_MODEL, pretrained: str = DEFAULT_PRETRAINED, weights: str = "",
              device: str = "cpu", probe_timeout: float = 2.0) -> ClipWeatherClassifier:
    """Return a ready classifier, or raise :class:`ClipUnavailableError` saying why (see the module doc)."""
    try:
        import open_clip
    except ImportError as error:
        raise ClipUnavailableError(f"open_clip is not installed ({error}); pip install open-clip-torch") from error
    if weights:
        path = pathlib.Path(os.path.expanduser(weights))
        if not path.is_file():
            raise ClipUnavailableError(f"CLIP weights file {path} does not exist")
        source, offline, reason = str(path), True, f"file {path}"
    elif pretrained:
        known = open_clip.list_pretrained_tags_by_model(model_name)
        if pretrained not in known:
            raise ClipUnavailableError(f"open_clip has no pretrained tag {pretrained!r} for {model_name}; "
                                       f"known: {', '.join(known) or 'none'}")
        reachable, reason = host_reachable(hugging_face_endpoint(), probe_timeout)
        source, offline = pretrained, not reachable
    else:
        raise ClipUnavailableError("no CLIP weights configured (clip_weights and clip_pretrained are empty)")
    try:
        with hugging_face_offline(offline):
            model, _, preprocess = open_clip.create_model_and_transforms(model_name, pretrained=source, device=device)
        tokenizer = open_clip.get_tokenizer(model_name)
    except Exception as error:  # open_clip raises RuntimeError/FileNotFoundError/HF errors
        if offline and not weights:
            raise ClipUnavailableError(
                f"CLIP {model_name} weights {source!r} are not in the local Hugging Face cache and the download "
                f"host is unreachable ({reason}); put a checkpoint on this machine and give its path in "
                f"clip_weights") from error
        raise ClipUnavailableError(f"CLIP {model_name} weights {source!r} could not be loaded: "
                                   f"{type(error).__name__}: {str(error).splitlines()[0][:300]}") from error
    return ClipWeatherClassifier(model, preprocess, tokenizer, prompts, device,
                                 description=f"{model_name} ({source})")
