"""
The experience stream's weather classifier, trained on labelled scenes.

A softmax probe on EfficientNet-Lite0's stage features (the default), or the whole network fine-tuned.

ROS-free (numpy, OpenCV, torch, timm, safetensors). This module is what runs: the network, the file format,
loading and inference. Training lives on the offline side (``cadenet_training.classifier_training``): ``seed_sed``
trains the classifier on the scenes it seeds (``--split``) and writes it beside the scene database; the experience
node loads it like any other weights file and publishes its estimate as ``WeatherState.SOURCE_CLASSIFIER``.

Two kinds (``TrainingConfig.kind``), chosen on DAWN's tuning (even) half by 2-fold cross-validation:

- ``probe`` (default): the frozen ImageNet network's spatial mean of every stage (7 stages, 16-320 channels) and
  its pooled penultimate layer (1,280), each block L2-normalised and scaled by the square root of its length (so
  that every block weighs alike, whatever its width), 2,064 values standardised with the training images' mean and
  std, then a multinomial logistic regression with an L2 penalty chosen from ``l2_grid`` by cross-validation
  (L-BFGS, exact: the problem is convex). Weather is texture and contrast at every scale (veil, cast, streaks,
  flakes): the early stages carry it, the last layer (objects) less. Cross-validated 0.823 on DAWN's 514 tuning
  images, about 1 s to fit once the features are out (one forward pass an image, about 30 s for 514).
- ``finetune``: the whole network fine-tuned (augmentation, early stopping by cross-validation; below).
  Cross-validated 0.805-0.817 with the k-NN mixture, 34-37 minutes of training on two busy cores.

Within one standard error of each other (0.017 at 514 images), and every other head tried on the tuning half (stds
and tiles of the stages, YOLO11n's backbone features, colour/physics statistics, a small MLP, a partial fine-tune)
scored 0.76-0.83: the probe is the default because it is as good and thirty times cheaper to train (70 s against
35 min). The images both kinds miss are mostly ones whose label is hard to see (road spray labelled mist, rain that
looks like haze, grey sand storms): more labelled scenes, or a stronger pretrained backbone such as CLIP where its
weights can be had, is what would raise it, not a cleverer head.

File format: ``<name>.safetensors`` holds only tensors (the network's state dict; for the probe, the frozen
backbone's and the head's weight, bias and feature mean and std) and, in its header metadata,
``cadenet_weather_classifier`` = the JSON of :class:`ClassifierMetadata` (format, kind, backbone, input size, class
order, temperature, training split, hash of the training image list, cross-validation results). A file without a
kind is a fine-tuned network (the files written before the probe). A ``<name>.json`` beside it repeats that
metadata for people and tools.
Loading never unpickles anything. Writes go to a temporary file renamed into place, so a crash
leaves the old file or none, never half a file.

Mixture with the k-NN vote: the classifier and the SED's k-NN vote err on different images (on DAWN the vote
is better on fog, the network on rain, sand and snow), so the stream publishes
p = (1 - w) * p_classifier + w * p_knn where both exist. ``seed_sed`` chooses w on the same
cross-validation folds (each fold's k-NN vote over the other folds' rows, each fold's classifier trained on
the other folds: ``cadenet_training.classifier_training.choose_knn_weight``) and stores it as ``knn_weight``;
0 = the classifier alone.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import json
import math
import os
import pathlib
from typing import Sequence

import numpy as np

from cadenet_common.conditions import SOURCE_CLASSIFIER
from cadenet_experience.embedding import network_input, normalisation, resize_square
from cadenet_experience.weather_estimate import WeatherEstimate

FORMAT = "cadenet-weather-classifier-v1"
METADATA_KEY = "cadenet_weather_classifier"
CLASSIFIER_BACKBONES = ("efficientnet_lite0",)
CLASSIFIER_KINDS = ("probe", "finetune")
TIMM_NAMES = {"efficientnet_lite0": "tf_efficientnet_lite0"}
WEIGHTS_SUFFIX = ".weather.safetensors"


class ClassifierUnavailableError(RuntimeError):
    """The classifier cannot be used (missing, corrupt or foreign file); the message says which and why."""


def classifier_path_for(sed_path: str | os.PathLike) -> pathlib.Path:
    """Return where the classifier of an SED lives: ``data/sed.sqlite3`` -> ``data/sed.weather.safetensors``."""
    path = pathlib.Path(os.path.expanduser(str(sed_path)))
    return path.with_name(path.stem + WEIGHTS_SUFFIX)  # the stem is the whole name when there is no suffix


def metadata_path_for(weights_path: str | os.PathLike) -> pathlib.Path:
    """``sed.weather.safetensors`` -> ``sed.weather.json``."""
    path = pathlib.Path(weights_path)
    return path.with_suffix(".json")


@dataclass
class ClassifierMetadata:
    """What a weights file says about itself (stored in the safetensors header and the JSON beside it)."""

    backbone: str
    input_size: int
    classes: tuple[str, ...]
    kind: str = "finetune"          # the files written before the probe have no kind: fine-tuned networks
    temperature: float = 1.0
    knn_weight: float = 0.0         # weight of the k-NN vote in the published mixture (chosen by cross-validation)
    format: str = FORMAT  # noqa: A003 (the file format's name)
    training_split: str = ""
    training_images: int = 0
    training_key: str = ""          # hash of the training image list and the training config
    training_config: dict = field(default_factory=dict)
    epochs: int = 0                 # the fine-tune's stopping point chosen by cross-validation
    l2: float = 0.0                 # the probe's penalty chosen by cross-validation
    cross_validation: dict = field(default_factory=dict)
    created_at: float = 0.0
    train_seconds: float = 0.0

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "ClassifierMetadata":
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            found = data.get("format") if isinstance(data, dict) else None
            raise ValueError(f"not a {FORMAT} metadata record (format {found!r})")
        known = {f.name for f in dataclasses.fields(cls)}
        data = {k: v for k, v in data.items() if k in known}
        data["classes"] = tuple(str(c) for c in data["classes"])
        return cls(**data)


# -- the network --------------------------------------------------------------------------------
def build_network(backbone: str, classes: int, imagenet: bool, kind: str = "finetune"):
    """Return the classifier network: ImageNet-initialised (for training) or empty (to load a file into)."""
    import timm

    if backbone not in CLASSIFIER_BACKBONES:
        raise ValueError(f"classifier backbone must be one of {CLASSIFIER_BACKBONES}, got {backbone!r}")
    if kind not in CLASSIFIER_KINDS:
        raise ValueError(f"classifier kind must be one of {CLASSIFIER_KINDS}, got {kind!r}")
    if imagenet:
        from cadenet_experience.embedding import _build_efficientnet_lite0, efficientnet_lite0_weights_path

        model = _build_efficientnet_lite0(efficientnet_lite0_weights_path())
        model.reset_classifier(classes if kind == "finetune" else 0)
    else:
        model = timm.create_model(TIMM_NAMES[backbone], pretrained=False, num_classes=classes if kind == "finetune"
                                  else 0)
    if kind == "finetune":
        return model
    return _stage_probe_class()(model, backbone, classes, stage_feature_width(backbone))


def stage_feature_width(backbone: str) -> int:
    """Length of the probe's feature vector: every stage's channels and the penultimate layer's."""
    from cadenet_experience.embedding import EMBEDDING_DIMENSIONS, STAGE_CHANNELS

    return sum(STAGE_CHANNELS[backbone].values()) + EMBEDDING_DIMENSIONS[backbone]


def _stage_probe_class(cache={}):  # noqa: B006 (the class, built once: torch is imported only when needed)
    if "class" in cache:
        return cache["class"]
    import torch

    class StageProbe(torch.nn.Module):
        """
        The frozen backbone's balanced stage features (module doc), standardised, then a linear softmax layer.

        ``forward`` maps a normalised (N, 3, S, S) batch to logits, as a fine-tuned network does, so one loader and
        one inference path serve both kinds; ``features`` is the standardisation's input, for training.
        """

        def __init__(self, backbone_model, backbone: str, classes: int, width: int):
            super().__init__()
            self.backbone = backbone_model
            self.backbone_name = backbone
            self.register_buffer("feature_mean", torch.zeros(width))
            self.register_buffer("feature_std", torch.ones(width))
            self.head = torch.nn.Linear(width, classes)

        def features(self, batch):
            from cadenet_experience.embedding import EMBEDDING_BLOCK, network_blocks, STAGE_CHANNELS

            blocks = network_blocks(self.backbone, self.backbone_name, batch)  # the scene embedder's own pass
            parts = [blocks[name] for name in STAGE_CHANNELS[self.backbone_name]] + [blocks[EMBEDDING_BLOCK]]
            # each block to unit length times sqrt(its width): a wide block does not outvote a narrow one
            return torch.from_numpy(np.concatenate(
                [p * (p.shape[1] ** 0.5 / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-12)) for p in parts],
                axis=1).astype(np.float32))

        def forward(self, batch):
            return self.head((self.features(batch) - self.feature_mean) / self.feature_std)

    cache["class"] = StageProbe
    return StageProbe


def network_batch(smalls: Sequence[np.ndarray], scale, offset):
    import torch

    return torch.from_numpy(np.stack([network_input(s, scale, offset) for s in smalls]))


def batched_inference(call, smalls: Sequence[np.ndarray], scale, offset, batch_size: int = 32,
                      progress: str | None = None) -> np.ndarray:
    """Concatenated ``call(batch)`` (a torch tensor per batch) over frames already at the input size, no gradients."""
    import torch
    from tqdm import tqdm

    out = []
    with torch.inference_mode():
        for start in tqdm(range(0, len(smalls), batch_size), desc=progress, unit="batch", disable=progress is None,
                          leave=False):
            out.append(call(network_batch(smalls[start:start + batch_size], scale, offset)).numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def network_logits(model, smalls: Sequence[np.ndarray], scale, offset, batch_size: int = 32) -> np.ndarray:
    """(N, C) float32 logits of frames already at the input size, in eval mode."""
    model.eval()
    return batched_inference(lambda batch: model(batch).float(), smalls, scale, offset, batch_size)


def softmax(logits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    z = np.asarray(logits, np.float64) / float(temperature)
    z -= z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def mix(classifier_probabilities, knn_probabilities, weight: float) -> np.ndarray:
    """(1 - weight) * classifier + weight * k-NN probabilities (same class order), rows summing to 1."""
    return (1.0 - weight) * np.asarray(classifier_probabilities, np.float64) \
        + weight * np.asarray(knn_probabilities, np.float64)


# -- files ----------------------------------------------------------------------------------------
def save_classifier(path: str | os.PathLike, model, metadata: ClassifierMetadata) -> pathlib.Path:
    """Write the weights (safetensors, metadata in its header) and the JSON beside them, each atomically."""
    from safetensors.torch import save_file

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    temporary = path.with_name(path.name + ".tmp")
    save_file(state, str(temporary), metadata={METADATA_KEY: metadata.to_json()})
    os.chmod(temporary, 0o644)  # safetensors creates it owner-only; a weights file is no secret
    os.replace(temporary, path)
    sidecar = metadata_path_for(path)
    temporary = sidecar.with_name(sidecar.name + ".tmp")
    temporary.write_text(metadata.to_json() + "\n")
    os.replace(temporary, sidecar)
    return path


def read_metadata(path: str | os.PathLike) -> ClassifierMetadata:
    """Return the metadata in a weights file's header, without loading its tensors; raise if it has none."""
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as handle:
            text = (handle.metadata() or {}).get(METADATA_KEY)
    except Exception as error:  # SafetensorError, OSError: corrupt, truncated, not safetensors
        raise ClassifierUnavailableError(f"weather classifier {path} cannot be read ({type(error).__name__}: "
                                         f"{str(error)[:200]})") from error
    if not text:
        raise ClassifierUnavailableError(f"weather classifier {path} has no {METADATA_KEY} metadata: not written by "
                                         f"seed_sed")
    try:
        return ClassifierMetadata.from_json(text)
    except (ValueError, KeyError, TypeError) as error:
        raise ClassifierUnavailableError(f"weather classifier {path}: bad metadata ({error})") from error


class WeatherClassifier:
    """A loaded classifier: frames in, calibrated :class:`WeatherEstimate` s out (source CLASSIFIER)."""

    def __init__(self, model, metadata: ClassifierMetadata, path: str = ""):
        self.model = model.eval()
        self.metadata = metadata
        self.path = str(path)
        self.conditions = tuple(metadata.classes)
        self.input_size = int(metadata.input_size)
        self.temperature = float(metadata.temperature)
        self.knn_weight = float(metadata.knn_weight)
        self._scale, self._offset = normalisation(metadata.backbone)
        self.description = (f"{metadata.backbone} {metadata.kind} {self.input_size} px, trained on "
                            f"{metadata.training_images} {metadata.training_split or 'given'} images"
                            + (f" ({self.path})" if self.path else ""))

    def resize(self, bgr: np.ndarray) -> np.ndarray:
        return resize_square(bgr, self.input_size)

    def logits(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N, C) raw logits; frames of any size (resized here unless already at the input size)."""
        return network_logits(self.model, [self.resize(image) for image in images], self._scale, self._offset)

    def probabilities(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N, C) calibrated probabilities, in ``conditions`` order."""
        return softmax(self.logits(images), self.temperature)

    def classify(self, bgr: np.ndarray) -> WeatherEstimate:
        """One frame (full size or the stream's small copy at the input size)."""
        return WeatherEstimate.from_scores(self.conditions, self.probabilities([bgr])[0], SOURCE_CLASSIFIER)


def load_classifier(path: str | os.PathLike) -> WeatherClassifier:
    """Load a weights file written by :func:`save_classifier`; ClassifierUnavailableError says why it cannot."""
    path = pathlib.Path(os.path.expanduser(str(path)))
    if not path.is_file():
        raise ClassifierUnavailableError(f"weather classifier {path} does not exist (seed_sed trains it beside the "
                                         f"scene database; or give its path in weather_classifier)")
    metadata = read_metadata(path)
    from cadenet_experience.embedding import EmbeddingWeightsError, load_state_dict_file

    try:
        state = load_state_dict_file(path)
        model = build_network(metadata.backbone, len(metadata.classes), imagenet=False, kind=metadata.kind)
        model.load_state_dict(state)
    except (EmbeddingWeightsError, ValueError, RuntimeError) as error:
        raise ClassifierUnavailableError(f"weather classifier {path} cannot be loaded: "
                                         f"{str(error).splitlines()[0][:300]}") from error
    if len(metadata.classes) < 2 or not math.isfinite(metadata.temperature) or metadata.temperature <= 0 \
            or not 0.0 <= metadata.knn_weight <= 1.0:
        raise ClassifierUnavailableError(f"weather classifier {path}: bad classes, temperature or k-NN weight in its "
                                         f"metadata")
    return WeatherClassifier(model, metadata, str(path))
