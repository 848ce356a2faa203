"""
Scene descriptors of the DAWN images.

computed once and cached (evaluate_weather, seed_sed, benchmark_knn, evaluate_descriptors share them).

Cache: ``<cache_dir>/dawn_<descriptor id>_<input_size>_<key>.npz`` (the id with "/" as "_")
where ``key`` hashes the descriptor id, the backbone's weights file (name and size) and every
image's relative path, size and mtime, so a changed dataset, backbone or descriptor never reads
stale vectors. Default cache dir: ``results/cache`` (git-ignored), or ``$CADENET_CACHE``.
:func:`dawn_blocks` caches every raw block (``detail`` of
:func:`cadenet_experience.embedding.network_blocks`) the same way, for evaluate_descriptors.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import os
import pathlib
import sys

import numpy as np

from cadenet_datasets.dawn import default_dawn_root, iter_samples, load_image, Sample


def add_dawn_arguments(parser) -> None:
    """Add the command-line options every DAWN tool of this package shares."""
    from cadenet_experience.descriptor import DEFAULT_DESCRIPTOR, DESCRIPTORS
    from cadenet_experience.embedding import BACKBONES, DEFAULT_BACKBONE, DEFAULT_INPUT_SIZE

    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (0 = all)")
    parser.add_argument("--backbone", choices=BACKBONES, default=DEFAULT_BACKBONE)
    parser.add_argument("--descriptor", choices=tuple(DESCRIPTORS), default=DEFAULT_DESCRIPTOR,
                        help="scene descriptor (cadenet_experience.descriptor)")
    parser.add_argument("--embedding-weights", default="", help="backbone weights file (default: resolved)")
    parser.add_argument("--input-size", type=int, default=DEFAULT_INPUT_SIZE)
    parser.add_argument("--threads", type=int, default=2, help="torch threads for the embeddings")
    parser.add_argument("--cache-dir", type=pathlib.Path, default=None, help="embedding cache (results/cache)")


def dawn_root(path: pathlib.Path | None, tool: str) -> pathlib.Path | None:
    """``path`` or the default DAWN root; None (after saying so on stderr) if it is not there."""
    root = path or default_dawn_root()
    if not root.is_dir():
        print(f"{tool}: DAWN not found at {root}; pass --dawn PATH or set $CADENET_SHARED", file=sys.stderr)
        return None
    return root


def root_and_embedder(args, tool: str):
    """
    (DAWN root, SceneEmbedder) for the options of :func:`add_dawn_arguments`.

    (None, None), said on stderr, without DAWN. The embedder runs on ``--threads`` torch threads.
    """
    root = dawn_root(args.dawn, tool)
    if root is None:
        return None, None
    import torch

    from cadenet_experience.descriptor import DEFAULT_DESCRIPTOR
    from cadenet_experience.embedding import SceneEmbedder

    torch.set_num_threads(max(1, args.threads))
    return root, SceneEmbedder(args.backbone, args.embedding_weights, args.input_size,
                               descriptor=getattr(args, "descriptor", None) or DEFAULT_DESCRIPTOR)


def default_cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("CADENET_CACHE", "results/cache"))


@dataclass
class DawnEmbeddings:
    names: np.ndarray          # relative paths, e.g. "Fog/foggy-001.jpg"
    conditions: np.ndarray     # "fog", "rain", "sand", "snow"
    embeddings: np.ndarray     # (N, D) float32, unit norm: the embedder's descriptor
    unreadable: list           # relative paths that could not be decoded (left out)
    cached: bool = False
    # (N, E) unit-norm penultimate embeddings (None without a network): near-duplicates are
    # judged on these, whatever the descriptor
    scene_embeddings: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.names)


def select_samples(root: pathlib.Path, limit: int = 0) -> list[Sample]:
    """DAWN samples in a stable order; with ``limit`` > 0 the first ``limit`` of each condition."""
    samples = list(iter_samples(root))
    if limit > 0:
        counts: dict[str, int] = {}
        kept = []
        for sample in samples:
            counts[sample.condition] = counts.get(sample.condition, 0) + 1
            if counts[sample.condition] <= limit:
                kept.append(sample)
        samples = kept
    return samples


def relative_name(sample: Sample, root: pathlib.Path) -> str:
    try:
        return sample.image_path.relative_to(root).as_posix()
    except ValueError:
        return sample.image_path.name


def _cache_key(samples: list[Sample], root: pathlib.Path, embedder, kind: str = "") -> str:
    digest = hashlib.sha256()
    weights = pathlib.Path(embedder.weights) if embedder.weights else None
    digest.update(f"{embedder.backbone}|{embedder.input_size}|{weights.name if weights else ''}|"
                  f"{weights.stat().st_size if weights and weights.is_file() else 0}".encode())
    descriptor_id = getattr(embedder, "descriptor_id", embedder.backbone)
    if descriptor_id != embedder.backbone or kind:
        # (the plain embedding keeps the key it had before descriptors existed: old caches stay valid)
        digest.update(f"|{descriptor_id}|{kind}".encode())
    for sample in samples:
        stat = sample.image_path.stat()
        digest.update(f"{relative_name(sample, root)}|{stat.st_size}|{int(stat.st_mtime)}".encode())
    return digest.hexdigest()[:16]


def _cache_path(cache_dir, samples, root, embedder, kind: str = "") -> pathlib.Path:
    cache_dir = pathlib.Path(cache_dir) if cache_dir is not None else default_cache_dir()
    label = getattr(embedder, "descriptor_id", embedder.backbone).replace("/", "_")
    prefix = f"dawn_{kind}_" if kind else "dawn_"
    return cache_dir / f"{prefix}{label}_{embedder.input_size}_{_cache_key(samples, root, embedder, kind)}.npz"


def _each_batch(samples, root, embedder, batch_size: int, progress: bool, label: str):
    """
    (names, conditions, small frames) per batch of decodable images.

    The undecodable are said on stderr and collected in the returned list (filled as the batches go).
    """
    from tqdm import tqdm

    unreadable: list[str] = []

    def batches():
        names, conditions, frames = [], [], []
        for sample in tqdm(samples, desc=label, unit="img", disable=not progress):
            name = relative_name(sample, root)
            try:
                image = load_image(sample.image_path)
            except ValueError as error:
                print(f"left out {name}: {error}", file=sys.stderr)
                unreadable.append(name)
                continue
            # Resize here, not in the embedder, so that only small frames wait in the batch.
            frames.append(embedder.resize(image))
            names.append(name)
            conditions.append(sample.condition)
            if len(frames) >= batch_size:
                yield names, conditions, frames
                names, conditions, frames = [], [], []
        if frames:
            yield names, conditions, frames

    return batches(), unreadable


def embed_dawn(root: str | os.PathLike, embedder, limit: int = 0, cache_dir: str | os.PathLike | None = None,
               batch_size: int = 16, progress: bool = True) -> DawnEmbeddings:
    """Descriptors of every (or the first ``limit`` per condition) DAWN image, cached."""
    root = pathlib.Path(root)
    samples = select_samples(root, limit)
    cache = _cache_path(cache_dir, samples, root, embedder)
    if cache.is_file():
        data = np.load(cache, allow_pickle=False)
        scene = data["scene"] if "scene" in data.files else None
        if scene is None and getattr(embedder, "descriptor", "embedding") == "embedding":
            scene = data["embeddings"]  # a cache from before descriptors: the embedding is the scene
        return DawnEmbeddings(data["names"], data["conditions"], data["embeddings"],
                              [str(u) for u in data["unreadable"]], cached=True, scene_embeddings=scene)
    batches, unreadable = _each_batch(samples, root, embedder, batch_size, progress,
                                      f"describing DAWN ({getattr(embedder, 'descriptor_id', embedder.backbone)})")
    names, conditions, vectors, scenes = [], [], [], []
    for batch_names, batch_conditions, frames in batches:
        descriptors, scene = embedder.embed_with_scene(frames)
        names += batch_names
        conditions += batch_conditions
        vectors.append(descriptors)
        if scene is not None:
            scenes.append(scene)
    embeddings = np.concatenate(vectors) if vectors else np.zeros((0, embedder.dimension), np.float32)
    scene = np.concatenate(scenes) if scenes else None
    result = DawnEmbeddings(np.array(names), np.array(conditions), embeddings, unreadable,
                            scene_embeddings=scene)
    cache.parent.mkdir(parents=True, exist_ok=True)
    extra = {"scene": scene} if scene is not None else {}
    np.savez(cache, names=result.names, conditions=result.conditions, embeddings=embeddings,
             unreadable=np.array(unreadable, dtype=str), **extra)
    return result


def dawn_blocks(root: str | os.PathLike, embedder, limit: int = 0, cache_dir: str | os.PathLike | None = None,
                batch_size: int = 16, progress: bool = True) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """
    (names, conditions, every raw block name -> (N, d) float32) of the DAWN images, cached.

    The blocks are :meth:`SceneEmbedder.blocks_batch` with ``detail`` (evaluate_descriptors).
    """
    root = pathlib.Path(root)
    samples = select_samples(root, limit)
    cache = _cache_path(cache_dir, samples, root, embedder, kind="blocks")
    if cache.is_file():
        data = np.load(cache, allow_pickle=False)
        return data["names"], data["conditions"], {k[6:]: data[k] for k in data.files if k.startswith("block_")}
    batches, _ = _each_batch(samples, root, embedder, batch_size, progress, "DAWN feature blocks")
    names, conditions, parts = [], [], {}
    for batch_names, batch_conditions, frames in batches:
        names += batch_names
        conditions += batch_conditions
        for name, values in embedder.blocks_batch(frames, detail=True).items():
            parts.setdefault(name, []).append(values)
    blocks = {name: np.concatenate(values) for name, values in parts.items()}
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, names=np.array(names), conditions=np.array(conditions),
             **{f"block_{name}": values for name, values in blocks.items()})
    return np.array(names), np.array(conditions), blocks
