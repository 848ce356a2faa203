"""Scene embeddings of the DAWN images, computed once and cached (evaluate_weather, seed_sed,
benchmark_knn share them).

Cache: ``<cache_dir>/dawn_<backbone>_<input_size>_<key>.npz`` where ``key`` hashes the
backbone's weights file (name and size) and every image's relative path, size and mtime, so a
changed dataset or backbone never reads stale vectors. Default cache dir: ``results/cache``
(git-ignored), or ``$CADENET_CACHE``.
"""
from __future__ import annotations

import hashlib
import os
import pathlib
import sys
from dataclasses import dataclass

import numpy as np

from cadenet_safety.dawn import Sample, default_dawn_root, iter_samples, load_image


def add_dawn_arguments(parser) -> None:
    """The command-line options every DAWN tool of this package shares."""
    from cadenet_experience.embedding import BACKBONES, DEFAULT_BACKBONE, DEFAULT_INPUT_SIZE

    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (0 = all)")
    parser.add_argument("--backbone", choices=BACKBONES, default=DEFAULT_BACKBONE)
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
    """(DAWN root, SceneEmbedder) for the options of :func:`add_dawn_arguments`; (None, None),
    said on stderr, without DAWN. The embedder runs on ``--threads`` torch threads."""
    root = dawn_root(args.dawn, tool)
    if root is None:
        return None, None
    import torch

    from cadenet_experience.embedding import SceneEmbedder

    torch.set_num_threads(max(1, args.threads))
    return root, SceneEmbedder(args.backbone, args.embedding_weights, args.input_size)


def default_cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("CADENET_CACHE", "results/cache"))


@dataclass
class DawnEmbeddings:
    names: np.ndarray          # relative paths, e.g. "Fog/foggy-001.jpg"
    conditions: np.ndarray     # "fog", "rain", "sand", "snow"
    embeddings: np.ndarray     # (N, D) float32, unit norm
    unreadable: list           # relative paths that could not be decoded (left out)
    cached: bool = False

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


def _cache_key(samples: list[Sample], root: pathlib.Path, embedder) -> str:
    digest = hashlib.sha256()
    weights = pathlib.Path(embedder.weights)
    digest.update(f"{embedder.backbone}|{embedder.input_size}|{weights.name}|"
                  f"{weights.stat().st_size if weights.is_file() else 0}".encode())
    for sample in samples:
        stat = sample.image_path.stat()
        digest.update(f"{relative_name(sample, root)}|{stat.st_size}|{int(stat.st_mtime)}".encode())
    return digest.hexdigest()[:16]


def embed_dawn(root: str | os.PathLike, embedder, limit: int = 0, cache_dir: str | os.PathLike | None = None,
               batch_size: int = 16, progress: bool = True) -> DawnEmbeddings:
    """Embeddings of every (or the first ``limit`` per condition) DAWN image, cached."""
    root = pathlib.Path(root)
    samples = select_samples(root, limit)
    cache_dir = pathlib.Path(cache_dir) if cache_dir is not None else default_cache_dir()
    cache = cache_dir / f"dawn_{embedder.backbone}_{embedder.input_size}_{_cache_key(samples, root, embedder)}.npz"
    if cache.is_file():
        data = np.load(cache, allow_pickle=False)
        return DawnEmbeddings(data["names"], data["conditions"], data["embeddings"],
                              [str(u) for u in data["unreadable"]], cached=True)
    from tqdm import tqdm

    names, conditions, vectors, unreadable, batch = [], [], [], [], []

    def flush() -> None:
        if batch:
            vectors.append(embedder.embed_batch(batch))
            batch.clear()

    for sample in tqdm(samples, desc=f"embedding DAWN ({embedder.backbone})", unit="img", disable=not progress):
        name = relative_name(sample, root)
        try:
            image = load_image(sample.image_path)
        except ValueError as error:
            print(f"left out {name}: {error}", file=sys.stderr)
            unreadable.append(name)
            continue
        # Resize here, not in the embedder, so that only small frames wait in the batch.
        batch.append(embedder.resize(image))
        names.append(name)
        conditions.append(sample.condition)
        if len(batch) >= batch_size:
            flush()
    flush()
    embeddings = np.concatenate(vectors) if vectors else np.zeros((0, embedder.dimension), np.float32)
    result = DawnEmbeddings(np.array(names), np.array(conditions), embeddings, unreadable)
    cache_dir.mkdir(parents=True, exist_ok=True)
    np.savez(cache, names=result.names, conditions=result.conditions, embeddings=embeddings,
             unreadable=np.array(unreadable, dtype=str))
    return result

