"""
seed_sed: fill the Scene Embedding Database from DAWN, offline.

    seed_sed [--sed PATH] [--dawn PATH] [--limit N] [--backbone NAME] [--descriptor NAME]
             [--quality-json PATH | --with-quality | --no-quality] [--detector NAME]

Every DAWN image becomes one SED row: its scene descriptor (``--descriptor``, default
``weather``: seed with the descriptor the node runs, rows are keyed by its id), its condition
from the folder (source GROUND_TRUTH), and the CAPE filter with its parameters and quality signal, from the first of:

1. ``--quality-json PATH``: a CAPE + detector evaluation with per-image records, a list (or a
   dict holding one under "images", "per_image" or "records") of objects with the image
   ("image", "name" or "path"; matched by file name), "delta_f1", and optionally "filter_name"
   (or "filter"), "filter_parameters" (or "parameters"), "confidence_delta", "severity";
2. ``--with-quality`` (the default where cadenet_quality and a detector are available): per image,
   the detector on the original (C1) and on the CAPE-enhanced frame for its condition (C2),
   delta-F1 = F1(C2) - F1(C1) against DAWN's boxes (cadenet_common.scoring, IoU 0.5, conf 0.25),
   plus the proxy confidence delta; about 0.2 s an image here;
3. otherwise the filter of the condition's default routing with quality 0 (no recommendation
   will come from these rows until feedback with a positive quality arrives), said so.

Rows already seeded (same origin ``dawn:<Cond>/<file>``) are skipped, so a rerun is cheap and
safe. Seeding writes in transactions of ``--batch`` rows.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

from cadenet_common.conditions import SOURCE_GROUND_TRUTH
from cadenet_common.dawn import load_image
from cadenet_experience.dawn_embeddings import (add_dawn_arguments, embed_dawn, relative_name, root_and_embedder,
                                                select_samples)
from cadenet_experience.sed import DEFAULT_MAX_ENTRIES, default_sed_path, SceneEmbeddingDatabase, SceneEntry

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
        from cadenet_common.scoring import match_image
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


def main(argv=None) -> int:
    args = parse_args(argv)
    root, embedder = root_and_embedder(args, "seed_sed")
    if root is None:
        return 2
    from tqdm import tqdm

    sed_path = args.sed or default_sed_path()
    database = SceneEmbeddingDatabase(sed_path, embedder.descriptor_id, embedder.dimension, args.max_entries)
    done = database.origins(active_only=True)
    data = embed_dawn(root, embedder, args.limit, args.cache_dir)
    vectors = {str(name): vector for name, vector in zip(data.names, data.embeddings)}
    samples = [s for s in select_samples(root, args.limit)
               if relative_name(s, root) in vectors and ORIGIN_PREFIX + relative_name(s, root) not in done]
    records, meter, how = quality_source(args)
    print(f"seed_sed: {sed_path} holds {len(database)} {embedder.descriptor_id} rows; adding {len(samples)} DAWN "
          f"images ({len(vectors) - len(samples)} already there or unreadable); {how}")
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
