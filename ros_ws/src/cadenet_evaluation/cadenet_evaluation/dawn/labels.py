"""The experience stream's k-NN leave-one-out weather labels, for the experience routing modes."""
from __future__ import annotations

import json
import pathlib

# --------------------------------------------------------------------------- experience labels


def load_experience_labels(root: pathlib.Path, limit: int, path: pathlib.Path | None,
                           progress: bool = True) -> tuple[dict, str]:
    """
    Return the experience stream's k-NN leave-one-out labels, and where they came from.

    The labels are ``{variant: {file name: label}}``; where there are none, ``{}`` and the reason.

    Variants: ``knn`` (plain leave-one-out: no image is its own neighbour) and ``knn_no_duplicates``
    (every DAWN image at cosine >= 0.95 to the query is left out as well: near-identical frames of
    one scene make plain leave-one-out optimistic). ``path``: a JSON the experience evaluation
    wrote (``{file name: label}``, ``{"predictions": ...}`` or a list of records), used as ``knn``.
    Otherwise the experience package computes them (its embeddings, cached under results/cache,
    and its ``knn_predictions``), over the same images as this run (all of DAWN, or the first
    ``limit`` of each condition).
    """
    if path is not None:
        if not path.is_file():
            return {}, f"experience predictions {path} not found"
        return {"knn": _labels_from_json(json.loads(path.read_text()))}, f"k-NN leave-one-out labels from {path}"
    try:
        from cadenet_evaluation.evaluate_weather import knn_predictions
        from cadenet_training.dawn_embeddings import embed_dawn
        from cadenet_experience.embedding import SceneEmbedder
        from cadenet_experience.knn import DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K
    except ImportError as error:
        return {}, f"the experience package is not importable ({error})"
    try:
        embedder = SceneEmbedder()
        data = embed_dawn(root, embedder, limit, progress=progress)
        truth = [str(c) for c in data.conditions]
        names = [pathlib.Path(str(n)).name for n in data.names]
        labels = {}
        for variant, threshold in (("knn", None), ("knn_no_duplicates", 0.95)):
            predictions, _ = knn_predictions(data.embeddings, truth, DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE, threshold)
            labels[variant] = dict(zip(names, map(str, predictions)))
    except Exception as error:  # weights missing, API changed, ...: the experience modes are skipped
        return {}, f"the experience k-NN evaluation failed: {type(error).__name__}: {error}"
    note = (f"cadenet_experience k-NN weather vote (weather_k={DEFAULT_WEATHER_K}, T={DEFAULT_TEMPERATURE}) over "
            f"{embedder.backbone} embeddings of {len(names)} DAWN images, leave-one-out"
            f"{' (embeddings from its cache)' if data.cached else ''}")
    return labels, note


def _labels_from_json(data) -> dict:
    if isinstance(data, dict) and "predictions" in data:
        data = data["predictions"]
    if isinstance(data, dict):
        return {pathlib.Path(str(k)).name: str(v) for k, v in data.items()}
    labels = {}
    for record in data:
        name = record.get("image") or record.get("name") or record.get("path")
        label = record.get("predicted") or record.get("prediction") or record.get("label")
        if name and label:
            labels[pathlib.Path(str(name)).name] = str(label)
    return labels
