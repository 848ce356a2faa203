"""
Training the experience stream's weather classifier (offline: ``seed_sed`` runs it, the stream never does).

What runs in the stream (the network, the file format, loading, inference) is
``cadenet_experience.weather_classifier``; this module trains the two kinds described there (``TrainingConfig.kind``:
``probe``, the default, or ``finetune``), chooses the k-NN weight of the published mixture by cross-validation, and
writes the weights file the stream loads (``cadenet_experience.weather_classifier.save_classifier``).

Fine-tuning, in detail:

Input (both kinds): the whole frame resized to ``input_size`` x ``input_size`` (area interpolation, no crop), as
the scene embedder does, so the stream's cached small copy serves both. Fine-tuning augments that view:
random crops of 35-100 % of the frame (aspect 3/4 to 4/3) from a copy at 8/7 of the input size,
horizontal flips, a mild brightness/contrast change (no hue change: colour is a weather cue, sand
is orange). AdamW, a one-epoch warm-up then a cosine decay over ``max_epochs``, label smoothing 0.1,
BatchNorm statistics frozen at ImageNet's (batches of 16 are too small to re-estimate them), the
stem and the first ``frozen_blocks`` blocks frozen (generic edges and colours; their backward pass
at full resolution is the costliest part of a step).

Cross-validation within the training images only (the probe's penalty, the fine-tune's stopping epoch): they are
dealt into
``folds`` folds by their position within their condition (sorted by name; with 2 folds: the
even-of-even and odd-of-even images, which mimics how DAWN's held-out half interleaves with its
tuning half). Every fold is trained on the others for ``max_epochs`` and scored on itself after each
epoch; the epoch with the best out-of-fold accuracy is the stopping point, and the temperature
that minimises the out-of-fold negative log-likelihood at that epoch calibrates the probabilities
(temperature scaling: p = softmax(logits / T)). The final network is trained on all training
images with the same schedule and stopped at that epoch. Cost: at most ``2 * max_epochs`` passes over
the training images (2 folds), about 0.06 s an image on the development machine's two cores when idle.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import hashlib
import json
import math
import time
from typing import Callable, Iterable, Sequence

import cv2
import numpy as np

from cadenet_experience.embedding import normalisation, resize_square
from cadenet_experience.weather_classifier import (batched_inference, build_network, CLASSIFIER_BACKBONES,
                                                   CLASSIFIER_KINDS, ClassifierMetadata, FORMAT,
                                                   mix, network_batch, network_logits, softmax)


@dataclass(frozen=True)
class TrainingConfig:
    """How the classifier is trained (see the module doc); part of the training key."""

    kind: str = "probe"
    backbone: str = "efficientnet_lite0"
    input_size: int = 224
    max_epochs: int = 6
    batch_size: int = 16
    learning_rate: float = 3e-4
    weight_decay: float = 1e-2
    label_smoothing: float = 0.1
    crop_scale: float = 0.35
    brightness: float = 0.1
    folds: int = 2
    frozen_blocks: int = 2
    seed: int = 0
    l2_grid: tuple = (1e-3, 3e-3, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)  # the probe's penalties, cross-validated

    def __post_init__(self):
        if self.kind not in CLASSIFIER_KINDS:
            raise ValueError(f"classifier kind must be one of {CLASSIFIER_KINDS}, got {self.kind!r}")
        if not self.l2_grid or min(self.l2_grid) <= 0:
            raise ValueError(f"l2_grid must hold positive penalties, got {self.l2_grid}")
        if self.backbone not in CLASSIFIER_BACKBONES:
            raise ValueError(f"classifier backbone must be one of {CLASSIFIER_BACKBONES}, got {self.backbone!r}")
        if self.max_epochs < 1 or self.batch_size < 1 or self.input_size < 32:
            raise ValueError(f"bad training config {self}")
        if self.folds < 2:
            raise ValueError(f"cross-validation needs at least 2 folds, got {self.folds}")
        if not 0.0 < self.crop_scale <= 1.0:
            raise ValueError(f"crop_scale must be in (0, 1], got {self.crop_scale}")

    @property
    def augment_size(self) -> int:
        """Side of the square copy that random crops are taken from (8/7 of the input: 256 for 224)."""
        return int(round(self.input_size * 8 / 7))


def training_key(names: Sequence[str], labels: Sequence[str], sizes: Sequence[int], config: TrainingConfig,
                 split: str) -> str:
    """Hash of what a training run depends on: the image list (name, label, file size), the config, the split."""
    digest = hashlib.sha256(f"{FORMAT}|{split}|{json.dumps(dataclasses.asdict(config), sort_keys=True)}".encode())
    for name, label, size in sorted(zip(names, labels, sizes)):
        digest.update(f"|{name}|{label}|{int(size)}".encode())
    return digest.hexdigest()[:20]


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """Return the T in [0.05, 20] that minimises the mean negative log-likelihood of softmax(logits / T)."""
    logits, labels = np.asarray(logits, np.float64), np.asarray(labels, np.int64)
    if len(labels) == 0:
        return 1.0

    def nll(log_t: float) -> float:
        p = softmax(logits, math.exp(log_t))[np.arange(len(labels)), labels]
        return float(-np.mean(np.log(np.maximum(p, 1e-12))))

    low, high = math.log(0.05), math.log(20.0)
    grid = np.linspace(low, high, 61)
    best = grid[int(np.argmin([nll(g) for g in grid]))]
    low, high = max(low, best - 0.15), min(high, best + 0.15)
    golden = (math.sqrt(5) - 1) / 2
    for _ in range(40):  # golden-section refinement around the best grid point
        a, b = high - golden * (high - low), low + golden * (high - low)
        if nll(a) < nll(b):
            high = b
        else:
            low = a
    return float(math.exp((low + high) / 2))


def augment(square: np.ndarray, rng: np.random.Generator, config: TrainingConfig) -> np.ndarray:
    """One random training view (input_size, uint8 BGR) of a frame's square copy; see the module doc."""
    height, width = square.shape[:2]
    crop_w, crop_h = width, height
    for _ in range(10):
        area = rng.uniform(config.crop_scale, 1.0) * height * width
        aspect = math.exp(rng.uniform(math.log(3 / 4), math.log(4 / 3)))
        w, h = int(round(math.sqrt(area * aspect))), int(round(math.sqrt(area / aspect)))
        if w <= width and h <= height:
            crop_w, crop_h = w, h
            break
    x, y = int(rng.integers(0, width - crop_w + 1)), int(rng.integers(0, height - crop_h + 1))
    view = cv2.resize(square[y:y + crop_h, x:x + crop_w], (config.input_size, config.input_size),
                      interpolation=cv2.INTER_AREA)
    if rng.random() < 0.5:
        view = view[:, ::-1]
    gain = rng.uniform(1 - config.brightness, 1 + config.brightness)
    bias = rng.uniform(-100 * config.brightness, 100 * config.brightness)
    return cv2.convertScaleAbs(np.ascontiguousarray(view), alpha=gain, beta=bias)


def frozen_modules(model, blocks: int) -> list:
    """Return the stem and the first ``blocks`` blocks of an EfficientNet (timm): the modules not trained."""
    return [model.conv_stem, model.bn1, *list(model.blocks)[:max(0, int(blocks))]]


def _train_mode(model, frozen: Sequence) -> None:
    """Training mode, except BatchNorm (ImageNet statistics kept) and the frozen modules."""
    import torch

    model.train()
    for module in model.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.eval()
    for module in frozen:
        module.eval()


def train_network(model, squares: np.ndarray, labels: np.ndarray, config: TrainingConfig, epochs: int,
                  after_epoch: Callable[[int, object], None] | None = None, progress: str | None = None,
                  seed: int = 0) -> list[float]:
    """
    Fine-tune ``model`` in place on (N, A, A, 3) squares for ``epochs`` of a ``config.max_epochs`` schedule.

    Returns the mean training loss of each epoch; ``after_epoch(epoch, model)`` runs after each (1-based).
    ``progress`` labels a tqdm bar over the steps (None = no bar).
    """
    import torch
    import torch.nn.functional as functional
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    scale, offset = normalisation(config.backbone)
    frozen = frozen_modules(model, config.frozen_blocks)
    for module in frozen:
        module.requires_grad_(False)
    trained = [p for p in model.parameters() if p.requires_grad]
    decay = [p for p in trained if p.ndim > 1]
    no_decay = [p for p in trained if p.ndim <= 1]
    optimiser = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                   {"params": no_decay, "weight_decay": 0.0}], lr=config.learning_rate)
    steps_per_epoch = max(1, math.ceil(len(squares) / config.batch_size))
    total = steps_per_epoch * config.max_epochs

    def rate(step: int) -> float:
        return min(1.0, (step + 1) / steps_per_epoch) * 0.5 * (1 + math.cos(math.pi * min(step, total) / total))

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimiser, rate)
    targets = torch.from_numpy(np.asarray(labels, np.int64))
    losses = []
    bar = tqdm(total=steps_per_epoch * epochs, desc=progress, unit="step", disable=progress is None, leave=False)
    for epoch in range(1, epochs + 1):
        _train_mode(model, frozen)
        order = rng.permutation(len(squares))
        running = 0.0
        for start in range(0, len(order), config.batch_size):
            batch = order[start:start + config.batch_size]
            views = network_batch([augment(squares[i], rng, config) for i in batch], scale, offset)
            loss = functional.cross_entropy(model(views), targets[batch], label_smoothing=config.label_smoothing)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            scheduler.step()
            running += float(loss.item()) * len(batch)
            bar.update(1)
        losses.append(running / len(order))
        bar.set_postfix(epoch=epoch, loss=f"{losses[-1]:.3f}")
        if after_epoch is not None:
            after_epoch(epoch, model)
    bar.close()
    model.eval()
    return losses


def fold_of(labels: Sequence[str], folds: int) -> np.ndarray:
    """Fold of each training image: its position within its condition (input order) modulo ``folds``."""
    position, seen = np.zeros(len(labels), np.int64), {}
    for i, label in enumerate(labels):
        position[i] = seen.get(label, 0)
        seen[label] = position[i] + 1
    return position % folds


@dataclass
class TrainingData:
    """The training images of one split: eval-size copies, augmentation squares, labels, names, file sizes."""

    names: list[str]
    labels: list[str]          # condition names
    smalls: np.ndarray         # (N, S, S, 3) uint8: the frame resized as the node resizes it
    squares: np.ndarray        # (N, A, A, 3) uint8: the copy random crops come from
    sizes: list[int]

    @classmethod
    def from_images(cls, images: Sequence[np.ndarray], labels: Sequence[str], names: Sequence[str],
                    sizes: Sequence[int], config: TrainingConfig) -> "TrainingData":
        return cls.from_samples(zip(images, labels, names, sizes), config)

    @classmethod
    def from_samples(cls, samples: Iterable[tuple], config: TrainingConfig) -> "TrainingData":
        """
        Return the training data of (image, label, name, file size) samples, each image resized as it comes.

        ``samples`` may be a generator reading the images: only the small copies are kept, never every full frame.
        """
        names, labels, sizes, smalls, squares = [], [], [], [], []
        augmented = config.kind == "finetune"  # the probe sees each frame once, as the node does: no crops
        for image, label, name, size in samples:
            smalls.append(resize_square(image, config.input_size))
            if augmented:
                squares.append(resize_square(image, config.augment_size))
            names.append(name)
            labels.append(label)
            sizes.append(int(size))
        if not names:  # nothing readable: empty arrays of the right shape, for the caller to refuse
            return cls([], [], np.zeros((0, config.input_size, config.input_size, 3), np.uint8),
                       np.zeros((0, config.augment_size, config.augment_size, 3), np.uint8), [])
        squares = np.stack(squares) if augmented else np.zeros((0, 0, 0, 3), np.uint8)
        return cls(names, labels, np.stack(smalls), squares, sizes)


def train_classifier(data: TrainingData, config: TrainingConfig, split: str = "",
                     classes: Sequence[str] | None = None, progress: bool = True,
                     log: Callable[[str], None] = print) -> tuple[object, ClassifierMetadata]:
    """
    Cross-validate, then train on all of ``data``; see the module doc.

    Cross-validation picks the probe's penalty (or the fine-tune's stopping epoch) and the temperature.

    Returns (network in eval mode, metadata). ``classes`` fixes the class order (default: sorted labels).
    """
    classes = tuple(classes) if classes else tuple(sorted(set(data.labels)))
    if len(classes) < 2:
        raise ValueError(f"a weather classifier needs at least two conditions, got {classes}")
    unknown = sorted(set(data.labels) - set(classes))
    if unknown:
        raise ValueError(f"training labels {unknown} are not among the classes {classes}")
    codes = np.array([classes.index(label) for label in data.labels], np.int64)
    folds = fold_of(data.labels, config.folds)
    for fold in range(config.folds):
        if not (folds == fold).any() or len(set(codes[folds != fold])) < 2:
            raise ValueError(f"cross-validation fold {fold} is empty or has one class: need more training images")
    if config.kind == "probe":
        return _train_probe(data, config, split, classes, codes, folds, progress, log)
    return _train_finetuned(data, config, split, classes, codes, folds, progress, log)


def _cross_validation_record(config, names, classes, codes, folds, logits, temperature, **extra) -> dict:
    """Return the metadata's record of the chosen out-of-fold logits (what ``seed_sed`` mixes with the k-NN vote)."""
    predicted = logits.argmax(axis=1)
    per_condition = {c: float(np.mean(predicted[codes == i] == i)) for i, c in enumerate(classes) if (codes == i).any()}
    return {"folds": config.folds, "accuracy": float(np.mean(predicted == codes)), "per_condition": per_condition,
            **extra, "nll_at_temperature": _nll(logits, codes, temperature), "nll_at_1": _nll(logits, codes, 1.0),
            "predictions": dict(zip(names, (classes[i] for i in predicted))),
            "fold_of": dict(zip(names, (int(f) for f in folds))),
            "probabilities": {name: [round(float(v), 5) for v in row] for name, row in
                              zip(names, softmax(logits, temperature))}}


def probe_features(model, smalls: Sequence[np.ndarray], scale, offset, batch_size: int = 32,
                   progress: str | None = None) -> np.ndarray:
    """(N, D) float64 probe features (before standardisation) of frames already at the input size."""
    model.eval()
    return batched_inference(model.features, smalls, scale, offset, batch_size, progress).astype(np.float64)


def fit_softmax_regression(features: np.ndarray, codes: np.ndarray, classes: int, l2: float,
                           iterations: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Multinomial logistic regression on standardised ``features``: mean cross-entropy + ``l2`` * |W|^2 (no bias penalty).

    Convex, so L-BFGS (strong Wolfe line search) finds the optimum. Returns (weight (C, D), bias (C,), mean (D,),
    std (D,)): logits = ((x - mean) / std) @ weight.T + bias.
    """
    import torch

    mean = features.mean(axis=0)
    std = features.std(axis=0) + 1e-6
    x = torch.from_numpy((features - mean) / std)
    y = torch.from_numpy(np.asarray(codes, np.int64))
    weight = torch.zeros(features.shape[1], classes, dtype=torch.float64, requires_grad=True)
    bias = torch.zeros(classes, dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([weight, bias], lr=1.0, max_iter=iterations, history_size=20,
                                  line_search_fn="strong_wolfe")

    def closure():
        optimiser.zero_grad()
        loss = torch.nn.functional.cross_entropy(x @ weight + bias, y) + l2 * (weight ** 2).sum()
        loss.backward()
        return loss

    optimiser.step(closure)
    return weight.detach().numpy().T.copy(), bias.detach().numpy().copy(), mean, std


def _regression_logits(features, weight, bias, mean, std) -> np.ndarray:
    return ((features - mean) / std) @ weight.T + bias


def _train_probe(data, config, split, classes, codes, folds, progress, log):
    import torch

    start = time.perf_counter()
    model = build_network(config.backbone, len(classes), imagenet=True, kind="probe")
    scale, offset = normalisation(config.backbone)
    features = probe_features(model, data.smalls, scale, offset,
                              progress="weather classifier: features" if progress else None)
    out_of_fold = np.zeros((len(config.l2_grid), len(codes), len(classes)))
    for g, l2 in enumerate(config.l2_grid):
        for fold in range(config.folds):
            train, held = folds != fold, folds == fold
            fitted = fit_softmax_regression(features[train], codes[train], len(classes), l2)
            out_of_fold[g, held] = _regression_logits(features[held], *fitted)
    accuracy = (out_of_fold.argmax(axis=2) == codes[None, :]).mean(axis=1)
    nll = np.array([_nll(logits, codes, 1.0) for logits in out_of_fold])
    best = min(range(len(config.l2_grid)), key=lambda g: (-accuracy[g], nll[g]))  # ties: the better calibrated
    l2 = float(config.l2_grid[best])
    temperature = fit_temperature(out_of_fold[best], codes)
    cv = _cross_validation_record(config, data.names, classes, codes, folds, out_of_fold[best], temperature,
                                  accuracy_by_l2={str(v): float(a) for v, a in zip(config.l2_grid, accuracy)})
    log(f"weather classifier (probe): {config.folds}-fold cross-validation on the {len(codes)} training images: "
        f"accuracy by L2 penalty {', '.join(f'{v:g}: {a:.3f}' for v, a in zip(config.l2_grid, accuracy))}; "
        f"penalty {l2:g} ({accuracy[best]:.3f}: " + ", ".join(f"{c} {a:.3f}" for c, a in cv["per_condition"].items())
        + f"), temperature {temperature:.3f}")
    weight, bias, mean, std = fit_softmax_regression(features, codes, len(classes), l2)
    with torch.no_grad():
        model.head.weight.copy_(torch.from_numpy(weight).float())
        model.head.bias.copy_(torch.from_numpy(bias).float())
        model.feature_mean.copy_(torch.from_numpy(mean).float())
        model.feature_std.copy_(torch.from_numpy(std).float())
    metadata = ClassifierMetadata(
        backbone=config.backbone, input_size=config.input_size, classes=classes, kind="probe",
        temperature=temperature, training_split=split, training_images=len(codes),
        training_key=training_key(data.names, data.labels, data.sizes, config, split),
        training_config=dataclasses.asdict(config), l2=l2, cross_validation=cv, created_at=time.time(),
        train_seconds=round(time.perf_counter() - start, 1))
    return model.eval(), metadata


def _train_finetuned(data, config, split, classes, codes, folds, progress, log):
    scale, offset = normalisation(config.backbone)
    start = time.perf_counter()
    out_of_fold = np.zeros((config.max_epochs, len(codes), len(classes)), np.float32)
    for fold in range(config.folds):
        train, held = np.flatnonzero(folds != fold), np.flatnonzero(folds == fold)

        def score(epoch, model, held=held):
            out_of_fold[epoch - 1, held] = network_logits(model, data.smalls[held], scale, offset)

        model = build_network(config.backbone, len(classes), imagenet=True)
        train_network(model, data.squares[train], codes[train], config, config.max_epochs, score,
                      f"weather classifier: cross-validation fold {fold + 1}/{config.folds}" if progress else None,
                      seed=config.seed + 1 + fold)
    accuracy = (out_of_fold.argmax(axis=2) == codes[None, :]).mean(axis=1)
    best = int(np.argmax(accuracy))  # the earliest of equal accuracies
    epochs = best + 1
    temperature = fit_temperature(out_of_fold[best], codes)
    cv = _cross_validation_record(config, data.names, classes, codes, folds, out_of_fold[best], temperature,
                                  accuracy_by_epoch=[float(a) for a in accuracy])
    log(f"weather classifier: {config.folds}-fold cross-validation on the {len(codes)} training images: accuracy "
        f"by epoch {', '.join(f'{a:.3f}' for a in accuracy)}; stopping at epoch {epochs} ({accuracy[best]:.3f}: "
        + ", ".join(f"{c} {a:.3f}" for c, a in cv["per_condition"].items()) + f"), temperature {temperature:.3f}")
    model = build_network(config.backbone, len(classes), imagenet=True)
    train_network(model, data.squares, codes, config, epochs,
                  progress=f"weather classifier: training on all {len(codes)} images" if progress else None,
                  seed=config.seed)
    metadata = ClassifierMetadata(
        backbone=config.backbone, input_size=config.input_size, classes=classes, kind="finetune",
        temperature=temperature, training_split=split, training_images=len(codes),
        training_key=training_key(data.names, data.labels, data.sizes, config, split),
        training_config=dataclasses.asdict(config), epochs=epochs, cross_validation=cv,
        created_at=time.time(), train_seconds=round(time.perf_counter() - start, 1))
    return model, metadata


KNN_WEIGHT_GRID = tuple(round(0.05 * i, 2) for i in range(21))


def choose_knn_weight(classifier_probabilities, knn_probabilities, codes) -> tuple[float, dict]:
    """
    Return the k-NN weight of :data:`KNN_WEIGHT_GRID` with the best out-of-fold accuracy, and the grid.

    Ties go to the lower negative log-likelihood, then to the smaller weight (the classifier alone).
    """
    codes = np.asarray(codes, np.int64)
    grid = {}
    for weight in KNN_WEIGHT_GRID:
        p = mix(classifier_probabilities, knn_probabilities, weight)
        nll = float(-np.mean(np.log(np.maximum(p[np.arange(len(codes)), codes], 1e-12))))
        grid[weight] = (float(np.mean(p.argmax(axis=1) == codes)), nll)
    best = min(grid, key=lambda w: (-grid[w][0], grid[w][1], w))
    return best, {str(w): {"accuracy": a, "nll": n} for w, (a, n) in grid.items()}


def _nll(logits, codes, temperature) -> float:
    p = softmax(logits, temperature)[np.arange(len(codes)), codes]
    return float(-np.mean(np.log(np.maximum(p, 1e-12))))
