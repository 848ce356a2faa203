"""
evaluate_dawn: C1 vs C2 on DAWN, the paper's Tables I-II and Fig. 3, every routing mode, the fusion.

    evaluate_dawn [--dawn PATH] [--limit N] [--split all|even|odd] [--run NAME] [--output DIR]
                  [--cache FILE | --no-cache] [--modes M ...] [--headline MODE]
                  [--experience-predictions JSON] [--no-panels] [--tune]

For every DAWN image (1,027; ``--limit N``: the first N of each condition) it runs, ROS-free, the
modules the quality node runs: WEM (condition, severity), PEE (reliability map of the original
frame), CAPE (``cadenet_quality.cape.enhance``), the detector (``cadenet_common.detector``, offline
YOLO11n at conf 0.25, NMS IoU 0.45, 640 px; the paper used YOLOv11m) and EG-NMS
(``cadenet_quality.egnms.entropy_guided_nms``), and scores with ``cadenet_datasets.scoring``
(class-aware greedy matching at IoU 0.5, conf 0.25, DAWN's VOC names mapped to COCO ids).

- C1: the detector on the original frame (also the safety stream of the fused output);
- C2: the detector on the CAPE-enhanced frame, for each routing mode (``MODES``): the condition
  from the ground truth (the paper's upper bound), from WEM, from the experience stream's k-NN
  leave-one-out estimate (its own functions, over its cached embeddings), or from WEM with the
  k-NN label taken when WEM is ambiguous (the quality node's rule); with the paper's CAPE, the
  project's (guided filter and brightness gate), each switch off, or the tuned CAPE
  (``cape.TUNED_ROUTING``, chosen by ``--tune`` on the even-index half); and two test-time
  choices without ground truth (``choose_by_confidence_delta``): the confidence gate (the
  enhanced frame's detections only if the node's proxy quality signal is > 0, else the original
  frame's) and the choice between the tuned filter and an alternative one;
- fused: EG-NMS of C1 (safety) and C2 (quality) with the PEE map, every box it keeps scored
  (what the tracker receives; every input box had detector confidence >= 0.25): with the paper's
  score floor 0, and with the floor chosen on the even half (``choose_floor``).

Tuning is done on the even-index half only (``--tune`` for CAPE, ``choose_floor`` for the
fusion); the report gives every number on all images and on the odd-index (held-out) half.

Work is done once: each image is decoded once; WEM/PEE, each distinct enhanced image (hashed by
content: two routes that give the same pixels share one inference, and an unchanged frame is C1)
and each detector output are cached in an SQLite file (``--cache``, default
results/.cache/evaluate_dawn.sqlite3), keyed by the image, the route, the source code of the
modules involved and the detector, so a rerun only scores. Writes ``results/<run>/``:
metrics.json (every number, per-image records), report.md (tables beside the paper's) and
figures and panels (see :mod:`cadenet_evaluation.dawn.report`).

DAWN: M. A. Kenk and M. Hassaballah, arXiv:2008.05402, 2020.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

from cadenet_datasets import scoring
from cadenet_datasets.dawn import default_dawn_root
from cadenet_evaluation.dawn.cache import EvaluationCache
from cadenet_evaluation.dawn.evaluator import make_detector, run_evaluation, select_samples
from cadenet_evaluation.dawn.fusion import add_fusions, choose_floor, floor_curve
from cadenet_evaluation.dawn.labels import load_experience_labels
from cadenet_evaluation.dawn.modes import DEFAULT_HEADLINE, EXPERIENCE_VARIANT, GOAL_MODES, MODES
from cadenet_evaluation.dawn.tables import build_metrics, json_default
from cadenet_evaluation.dawn.tuning import run_tuning
from cadenet_quality.cape import FILTERS
from cadenet_quality.egnms import NMS_IOU


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (0 = all)")
    parser.add_argument("--split", choices=("all", "even", "odd"), default="all",
                        help="every image, or the even-index (tuning) / odd-index (held-out) half")
    parser.add_argument("--run", default="dawn_eval", help="run name: results go to <output>/<run>")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results"))
    parser.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("results/.cache/evaluate_dawn.sqlite3"),
                        help="SQLite cache of WEM/PEE, enhanced-image hashes and detections")
    parser.add_argument("--no-cache", action="store_true", help="keep the cache in memory only")
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES), metavar="MODE",
                        help=f"routing modes (default: all): {', '.join(MODES)}")
    parser.add_argument("--headline", default=None, help="the end-to-end mode the report leads with")
    parser.add_argument("--experience-predictions", type=pathlib.Path, default=None,
                        help="JSON of the experience stream's k-NN leave-one-out label per image")
    parser.add_argument("--model", default="yolo11n", help="detector for C1 and C2 (offline: yolo11n)")
    parser.add_argument("--image-size", type=int, default=640)
    parser.add_argument("--no-panels", action="store_true", help="skip the qualitative [GT | C1 | C2] panels")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--tune", action="store_true",
                        help="instead: try every TUNING_CANDIDATES filter on the even-index half, print the choice")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    root = args.dawn or default_dawn_root()
    if not root.is_dir():
        print(f"evaluate_dawn: DAWN not found at {root}; pass --dawn PATH or set $CADENET_SHARED", file=sys.stderr)
        return 2
    samples = select_samples(root, args.limit, args.split)
    if not samples:
        print(f"evaluate_dawn: no DAWN images under {root}", file=sys.stderr)
        return 2
    from cadenet_common.model_files import ModelNotFoundError

    try:
        detector, detector_id = make_detector(args.model, scoring.CONFIDENCE, NMS_IOU, args.image_size)
    except ModelNotFoundError as error:
        print(f"evaluate_dawn: {error}", file=sys.stderr)
        return 2
    if args.tune:
        return run_tuning(args, root, detector, detector_id)
    modes = [MODES[name] for name in args.modes]
    experience, experience_note = {}, "not asked for (no experience mode selected)"
    labels_start = time.perf_counter()
    if any(m.label_source in EXPERIENCE_VARIANT for m in modes):
        experience, experience_note = load_experience_labels(root, args.limit, args.experience_predictions,
                                                             not args.no_progress)
    labels_s = time.perf_counter() - labels_start
    skipped = [m.name for m in modes if m.label_source in EXPERIENCE_VARIANT
               and EXPERIENCE_VARIANT[m.label_source] not in experience]
    if skipped:
        print(f"evaluate_dawn: skipping mode(s) {', '.join(skipped)}: {experience_note}", file=sys.stderr)
    modes = [m for m in modes if m.name not in skipped]
    print(f"evaluate_dawn: {len(samples)} images from {root}; detector {detector_id}; modes "
          f"{', '.join(m.name for m in modes)}")
    cache = EvaluationCache(None if args.no_cache else args.cache)
    try:
        results, evaluator, failures = run_evaluation(samples, detector, detector_id, cache, modes, experience,
                                                      not args.no_progress)
    finally:
        cache.close()
    if not results:
        print("evaluate_dawn: no image could be evaluated", file=sys.stderr)
        return 2
    mode_names = [m.name for m in modes if all(m.name in r.routes for r in results)]
    headline = args.headline or next((m for m in DEFAULT_HEADLINE if m in mode_names), None)
    if headline is not None and headline not in mode_names:
        print(f"evaluate_dawn: headline mode {headline!r} did not run; modes: {mode_names}", file=sys.stderr)
        return 2
    fusion_start = time.perf_counter()
    curves = {}
    if any(r.index % 2 == 0 for r in results):  # the floor is chosen on the even half
        curves = {m: floor_curve(results, m) for m in dict.fromkeys([*GOAL_MODES, headline]) if m in mode_names}
    chosen = {m: choose_floor(curve) for m, curve in curves.items()}
    default_floor = chosen.get(headline, 0.0)
    floors = {m: chosen.get(m, default_floor) for m in mode_names}
    add_fusions(results, mode_names, floors)
    evaluator.clock.record("fusion", time.perf_counter() - fusion_start)
    args_summary = {"dawn": str(root), "limit_per_condition": args.limit, "split": args.split,
                    "detector": detector_id, "model": args.model, "paper_detector": "YOLOv11m",
                    "confidence": scoring.CONFIDENCE, "match_iou": scoring.IOU_THRESHOLD, "nms_iou": NMS_IOU,
                    "deadband": scoring.DEADBAND, "cache": None if args.no_cache else str(args.cache),
                    "filters": sorted(FILTERS), "cpu_count": os.cpu_count()}
    wall = time.perf_counter() - start
    metrics = build_metrics(results, evaluator, failures, mode_names, floors, args_summary, wall, experience_note,
                            headline, curves)
    metrics["speed"]["experience_labels_s"] = labels_s
    from cadenet_evaluation.dawn import report

    output = args.output / args.run
    paths = report.write_report(output, metrics, results, panels=not args.no_panels)
    metrics["speed"]["wall_s_with_report"] = time.perf_counter() - start
    (output / "metrics.json").write_text(json.dumps(metrics, indent=1, default=json_default))
    print(report.console_summary(metrics))
    print(f"wrote {output / 'metrics.json'}, {paths['report']} and {len(paths['figures'])} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
