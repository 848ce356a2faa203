"""
seed_sed: fill the Scene Embedding Database from DAWN, offline, and train the weather classifier beside it.

    seed_sed [--sed PATH] [--dawn PATH] [--split all|even|odd] [--limit N] [--backbone NAME] [--descriptor NAME]
             [--quality-json PATH | --with-quality | --no-quality] [--detector NAME]
             [--no-classifier] [--classifier PATH] [--retrain] [--classifier-kind probe|finetune]
             [--classifier-epochs N] [--classifier-input-size S]

``--split`` picks the images (cadenet_datasets.dawn.split_samples): ``all`` (the default, what ``make demo``
seeds), ``even`` (the even-index images of each condition sorted by name: the tuning half, what a held-out
evaluation seeds) or ``odd``. The file then holds DAWN rows of that split only: DAWN rows of other
images (an earlier seeding of another split) are deleted, and said so; rows from feedback are kept.
``--limit N`` keeps the first N images of each condition before the split (tests).

Every selected image becomes one SED row: its scene descriptor (``--descriptor``, default
``weather``: seed with the descriptor the node runs, rows are keyed by its id), its condition
from the folder (source GROUND_TRUTH), and the CAPE filter with its parameters and quality signal, from the first of:

1. ``--quality-json PATH``: a CAPE + detector evaluation with per-image records, a list (or a
   dict holding one under "images", "per_image" or "records") of objects with the image
   ("image", "name" or "path"; matched by file name), "delta_f1", and optionally "filter_name"
   (or "filter"), "filter_parameters" (or "parameters"), "confidence_delta", "severity";
2. ``--with-quality`` (the default where cadenet_quality and a detector are available): per image,
   the detector on the original (C1) and on the CAPE-enhanced frame for its condition (C2),
   delta-F1 = F1(C2) - F1(C1) against DAWN's boxes (cadenet_datasets.scoring, IoU 0.5, conf 0.25),
   plus the proxy confidence delta; about 0.2 s an image here;
3. otherwise the filter of the condition's default routing with quality 0 (no recommendation
   will come from these rows until feedback with a positive quality arrives), said so.

Rows already seeded (same origin ``dawn:<Cond>/<file>``) are skipped, so a rerun is cheap and
safe. Seeding writes in transactions of ``--batch`` rows.

Weather classifier (unless ``--no-classifier``), trained on the same images
(cadenet_experience.weather_classifier): by default (``--classifier-kind probe``) a softmax probe on the frozen
EfficientNet-Lite0's stage features, cross-validation within the images picking its L2 penalty and the calibration
temperature; ``--classifier-kind finetune`` fine-tunes the whole network instead (cross-validation picks the
stopping epoch). It is written beside the SED as ``<sed stem>.weather.safetensors`` plus
``<sed stem>.weather.json`` (or ``--classifier PATH``), where the experience node looks for it by
default. The same folds choose the weight of the k-NN vote in the published mixture (each fold's vote over the
other fold's rows; stored as ``knn_weight``). It is trained only when the file is missing or was trained on other
images or another configuration (the training key in its metadata: a hash of the image list with labels and
sizes, the split and the config); ``--retrain`` forces it. For DAWN's even half the probe takes about a minute
(one forward pass an image, then 2 x 8 small convex fits); the fine-tune makes at most 2 x 6 passes, 34-37 minutes
measured on the shared, busy development machine. A rerun skips in a second.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

from cadenet_common.conditions import CONDITIONS, SOURCE_GROUND_TRUTH
from cadenet_datasets.dawn import load_image, split_samples, SPLITS
from cadenet_experience.sed import DEFAULT_MAX_ENTRIES, default_sed_path, SceneEmbeddingDatabase, SceneEntry
from cadenet_experience.weather_classifier import CLASSIFIER_KINDS
from cadenet_training.classifier_training import TrainingConfig
from cadenet_training.dawn_embeddings import (add_dawn_arguments, embed_dawn, relative_name, root_and_embedder,
                                              select_samples)

ORIGIN_PREFIX = "dawn:"


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sed", type=pathlib.Path, default=None, help="SED file (default: $CADENET_SED or "
                        "~/.cadenet/sed.sqlite3)")
    add_dawn_arguments(parser)
    parser.add_argument("--max-entries", type=int, default=DEFAULT_MAX_ENTRIES)
    quality = parser.add_mutually_exclusive_group()
    quality.add_argument("--quality-json", type=pathlib.Path, default=None, help="per-image CAPE evaluation JSON")
    quality.add_argument("--with-quality", dest="with_quality", action="store_true", default=None,
                         help="measure delta-F1 per image with the detector (default where possible)")
    quality.add_argument("--no-quality", dest="with_quality", action="store_false",
                         help="store quality 0 (fast)")
    parser.add_argument("--detector", default="yolo11m", help="quality detector (falls back to yolo11n offline)")
    parser.add_argument("--batch", type=int, default=256, help="rows per transaction")
    parser.add_argument("--split", choices=SPLITS, default="all",
                        help="DAWN images to seed and train on: all (default, the demo), even (the tuning half, for "
                             "held-out evaluation) or odd")
    parser.add_argument("--no-classifier", action="store_true", help="do not train the weather classifier")
    parser.add_argument("--classifier", type=pathlib.Path, default=None,
                        help="classifier weights to write (default: <sed stem>.weather.safetensors beside the SED)")
    parser.add_argument("--retrain", action="store_true", help="train the classifier even if it is up to date")
    parser.add_argument("--classifier-kind", choices=CLASSIFIER_KINDS, default=TrainingConfig.kind,
                        help="probe: a softmax probe on the frozen network's stage features (about a minute); "
                             "finetune: the whole network fine-tuned (about 35 minutes on 2 cores)")
    parser.add_argument("--classifier-epochs", type=int, default=TrainingConfig.max_epochs,
                        help="longest schedule; cross-validation picks the stopping epoch within it")
    parser.add_argument("--classifier-input-size", type=int, default=TrainingConfig.input_size, help="px")
    parser.add_argument("--classifier-folds", type=int, default=TrainingConfig.folds,
                        help="cross-validation folds within the training images")
    return parser.parse_args(argv)


def read_quality_json(path: pathlib.Path) -> dict[str, dict]:
    """File name -> record, from the per-image evaluation JSON described in the module doc."""
    data = json.loads(path.read_text())
    if isinstance(data, dict):
        data = next((data[key] for key in ("images", "per_image", "records") if isinstance(data.get(key), list)), None)
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a list of per-image records (or one under 'images'/'per_image')")
    records = {}
    for record in data:
        image = record.get("image") or record.get("name") or record.get("path")
        if image is None or "delta_f1" not in record:
            continue
        records[pathlib.Path(str(image)).name] = {
            "filter_name": record.get("filter_name") or record.get("filter") or "",
            "filter_parameters": record.get("filter_parameters") or record.get("parameters") or {},
            "delta_f1": float(record["delta_f1"]),
            "confidence_delta": float(record.get("confidence_delta", math.nan)),
            "severity": float(record.get("severity", math.nan)),
        }
    if not records:
        raise ValueError(f"{path}: no record has an image name and a delta_f1")
    return records


class QualityMeter:
    """C1 / C2 of one image with the quality detector and CAPE (cadenet_quality)."""

    def __init__(self, detector_name: str):
        from cadenet_quality.pipeline import make_quality_detector

        self.detector, self.description = make_quality_detector(detector_name, allow_download=False)

    def measure(self, image: np.ndarray, condition: str, ground_truth) -> dict:
        from cadenet_datasets.scoring import match_image
        from cadenet_quality.cape import enhance
        from cadenet_quality.pipeline import confidence_delta
        from cadenet_quality.wem import estimate_weather

        severity = float(estimate_weather(image).severities.get(condition, 0.5))
        enhancement = enhance(image, condition, severity)
        original = self.detector.detect(image)
        enhanced = self.detector.detect(enhancement.image)
        return {"filter_name": enhancement.filter_name, "filter_parameters": dict(enhancement.parameters),
                "delta_f1": match_image(ground_truth, enhanced).f1 - match_image(ground_truth, original).f1,
                "confidence_delta": confidence_delta(original, enhanced), "severity": severity}


def default_filter(condition: str) -> tuple[str, dict]:
    try:
        from cadenet_quality.cape import filter_for, FILTERS
    except ImportError:
        return "", {}
    name = filter_for(condition)
    return name, dict(FILTERS[name].default_params)


def quality_source(args):
    """Return (records or None, meter or None, a line saying which)."""
    if args.quality_json is not None:
        records = read_quality_json(args.quality_json)
        return records, None, f"quality from {args.quality_json} ({len(records)} records)"
    if args.with_quality is False:
        return None, None, "quality 0 (--no-quality): rows give no recommendation until feedback arrives"
    try:
        meter = QualityMeter(args.detector)
        return None, meter, f"quality measured per image: {meter.description}, CAPE by condition"
    except Exception as error:  # ImportError (no cadenet_quality), ModelNotFoundError
        if args.with_quality:
            raise
        return None, None, (f"quality 0: cannot measure ({type(error).__name__}: {error}); rows give no "
                            f"recommendation until feedback arrives")


def selected_samples(root: pathlib.Path, limit: int, split: str) -> list:
    """Return the DAWN samples to seed: the first ``limit`` of each condition (0 = all), then the split."""
    return split_samples(select_samples(root, limit), split)


def knn_out_of_fold(names: list, labels: list, folds: dict, vectors: dict, classes: tuple) -> np.ndarray | None:
    """
    Return the k-NN weather vote of each training image over the other folds' images (the node's vote, defaults).

    (N, C) probabilities in ``classes`` order, or None where a descriptor is missing.
    """
    from cadenet_experience.knn import DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K, vote_matrix

    if any(name not in vectors for name in names):
        return None
    matrix = np.stack([vectors[name] for name in names]).astype(np.float64)
    fold = np.array([folds[name] for name in names])
    similarities = matrix @ matrix.T
    similarities[fold[:, None] == fold[None, :]] = -np.inf   # never a neighbour from the image's own fold
    codes = np.array([classes.index(label) for label in labels])
    return vote_matrix(similarities, codes, len(classes), DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE)


def train_weather_classifier(args, root: pathlib.Path, samples: list, weights: pathlib.Path,
                             vectors: dict | None = None) -> str:
    """Train the classifier on ``samples`` unless ``weights`` is up to date; returns a line saying what happened."""
    from tqdm import tqdm

    from cadenet_experience.weather_classifier import ClassifierUnavailableError, read_metadata, save_classifier
    from cadenet_training.classifier_training import train_classifier, training_key, TrainingData

    config = TrainingConfig(kind=args.classifier_kind, input_size=args.classifier_input_size,
                            max_epochs=args.classifier_epochs, folds=args.classifier_folds)
    labelled = [s for s in samples if s.condition in CONDITIONS]
    names = [relative_name(s, root) for s in labelled]
    labels = [s.condition for s in labelled]
    sizes = [s.image_path.stat().st_size for s in labelled]
    key = training_key(names, labels, sizes, config, args.split)
    if weights.is_file() and not args.retrain:
        try:
            metadata = read_metadata(weights)
            if metadata.training_key == key:
                return (f"weather classifier {weights} is up to date (trained on {metadata.training_images} "
                        f"{metadata.training_split} images, cross-validated accuracy "
                        f"{metadata.cross_validation.get('accuracy', float('nan')):.3f}); --retrain to train again")
            print(f"seed_sed: {weights} was trained on other images or settings: training again")
        except ClassifierUnavailableError as error:
            print(f"seed_sed: {error}: training again")

    def readable():
        for sample, name, size in tqdm(list(zip(labelled, names, sizes)), desc="weather classifier: reading images",
                                       unit="img"):
            try:
                yield load_image(sample.image_path), sample.condition, name, size
            except ValueError as error:
                print(f"seed_sed: classifier leaves out {name}: {error}", file=sys.stderr)

    if len(set(labels)) < 2:
        return "weather classifier not trained: the selection has fewer than two conditions"
    data = TrainingData.from_samples(readable(), config)  # resized while read: full frames never wait together
    if len(set(data.labels)) < 2:
        return "weather classifier not trained: the selection has fewer than two conditions"
    classes = tuple(c for c in CONDITIONS if c in set(data.labels))
    model, metadata = train_classifier(data, config, args.split, classes,
                                       log=lambda line: print(f"seed_sed: {line}"))
    metadata.training_key = key  # over every labelled image of the split, so a rerun finds it up to date
    cv = metadata.cross_validation
    knn = knn_out_of_fold(data.names, data.labels, cv["fold_of"], vectors or {}, classes)
    if knn is not None:
        from cadenet_training.classifier_training import choose_knn_weight

        clf = np.array([cv["probabilities"][name] for name in data.names])
        codes = [classes.index(label) for label in data.labels]
        metadata.knn_weight, cv["knn_weight_grid"] = choose_knn_weight(clf, knn, codes)
        cv["knn_accuracy"] = float(np.mean(knn.argmax(axis=1) == np.array(codes)))
        cv["combined_accuracy"] = cv["knn_weight_grid"][str(metadata.knn_weight)]["accuracy"]
        print(f"seed_sed: weather classifier mixed with the k-NN vote at weight {metadata.knn_weight:.2f} "
              f"(cross-validated accuracy: classifier {cv['accuracy']:.3f}, k-NN {cv['knn_accuracy']:.3f}, "
              f"mixture {cv['combined_accuracy']:.3f})")
    save_classifier(weights, model, metadata)
    chosen = f"L2 penalty {metadata.l2:g}" if metadata.kind == "probe" else f"stopped at epoch {metadata.epochs}"
    return (f"weather classifier ({metadata.kind}) trained on {metadata.training_images} {args.split} images in "
            f"{metadata.train_seconds:.0f} s (cross-validated accuracy {metadata.cross_validation['accuracy']:.3f}, "
            f"{chosen}, temperature {metadata.temperature:.2f}): {weights}")


def main(argv=None) -> int:
    args = parse_args(argv)
    root, embedder = root_and_embedder(args, "seed_sed")
    if root is None:
        return 2
    from tqdm import tqdm

    from cadenet_experience.weather_classifier import classifier_path_for

    sed_path = args.sed or default_sed_path()
    database = SceneEmbeddingDatabase(sed_path, embedder.descriptor_id, embedder.dimension, args.max_entries)
    selection = selected_samples(root, args.limit, args.split)
    wanted = {ORIGIN_PREFIX + relative_name(s, root) for s in selection}
    outside = {o for o in database.origins() if o.startswith(ORIGIN_PREFIX) and o not in wanted}
    if outside:
        removed = database.remove_origins(outside)
        print(f"seed_sed: removed {removed} DAWN rows of {len(outside)} images outside the {args.split} split "
              f"(limit {args.limit or 'none'}) from {sed_path}")
    done = database.origins(active_only=True)
    data = embed_dawn(root, embedder, args.limit, args.cache_dir)
    vectors = {str(name): vector for name, vector in zip(data.names, data.embeddings)}
    samples = [s for s in selection
               if relative_name(s, root) in vectors and ORIGIN_PREFIX + relative_name(s, root) not in done]
    records, meter, how = quality_source(args) if samples else (None, None, "nothing to measure")
    print(f"seed_sed: {sed_path} holds {len(database)} {embedder.descriptor_id} rows; adding {len(samples)} of the "
          f"{len(selection)} DAWN images of the {args.split} split ({len(selection) - len(samples)} already there or "
          f"unreadable); {how}")
    pending, added, improved = [], 0, 0
    for sample in tqdm(samples, desc="seeding the SED", unit="img"):
        name = relative_name(sample, root)
        quality = None
        if records is not None:
            quality = records.get(sample.image_path.name)
        elif meter is not None:
            quality = meter.measure(load_image(sample.image_path), sample.condition, sample.ground_truth)
        if quality is None:
            filter_name, parameters = default_filter(sample.condition)
            quality = {"filter_name": filter_name, "filter_parameters": parameters, "delta_f1": 0.0}
        improved += quality["delta_f1"] > 0
        pending.append(SceneEntry(
            embedding=vectors[name], condition=sample.condition, condition_source=SOURCE_GROUND_TRUTH,
            filter_name=quality["filter_name"], filter_parameters=quality["filter_parameters"],
            delta_f1=quality["delta_f1"], confidence_delta=quality.get("confidence_delta", math.nan),
            severity=quality.get("severity", math.nan), origin=ORIGIN_PREFIX + name))
        if len(pending) >= args.batch:
            added += len(database.append_many(pending))
            pending = []
    if pending:
        added += len(database.append_many(pending))
    counts = database.count_by_condition()
    print(f"seed_sed: added {added} rows ({improved} with delta-F1 > 0, i.e. usable for rec*); the SED now holds "
          f"{len(database)} rows: " + ", ".join(f"{c} {n}" for c, n in counts.items())
          + f"; integrity {database.integrity_check()}")
    database.close()
    if not args.no_classifier:
        weights = args.classifier or classifier_path_for(sed_path)
        print(f"seed_sed: {train_weather_classifier(args, root, selection, weights, vectors)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
