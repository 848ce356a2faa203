"""
evaluate_pipeline: quality_node's own pipeline over one half of DAWN, offline, for exploring its parameters.

    evaluate_pipeline --split even                                   # the node's defaults vs its safety stream
    evaluate_pipeline --split even --preset paper --preset clahe --preset union
    evaluate_pipeline --split even --config tiles2x2:tile_rows=2,tile_cols=2 --config wbf5:quality_min_score=0.5
    evaluate_pipeline --split even --weather gt                       # route by the true weather (an upper bound)

The fast path for choosing settings on the even (tuning) half: every configuration is quality_node's pipeline
(``cadenet_evaluation.dawn.node_pipeline``) built from the node's parameter file plus the configuration's overrides
(parameter names as the node declares them), fed per frame the safety node's detections (its parameter file, its
detector) and the latched weather the node would hold (``--weather``: ``knn``, the experience stream's k-NN
leave-one-out label of the previous frame, as in a paced graph run; ``gt``; ``none``: WEM alone). Detector
outputs are cached by image content (``--cache``), so a configuration costs only the image work once its frames,
enhanced frames and tiles have been detected. Scores every configuration's published detections and the safety
stream per condition (``cadenet_evaluation.dawn.streams``), prints a table and the issue's goals, and writes
``results/<run>/pipeline.json``. The truth is the graph (``evaluate_graph``); this is for choosing.

Each configuration runs its own quality detector (``quality_model`` is a parameter like any other: the same
YOLO11n at another input shape, ``make models``). ``--choose`` also times every configuration's pipeline
(``--time-frames`` frames, default 20, one core, in this run) and picks, among those meeting every goal on the
split with the precision margin ``--precision-margin``, the one with the most recall gain per millisecond:
how the quality stream's tiles and a larger single view were chosen between (``choice.json``).

    evaluate_pipeline --split even --choose --config single1280:quality_model=yolo11n_1280x736,tile_rows=0
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

from cadenet_datasets.dawn import iter_samples, load_image, split_samples, SPLITS
from cadenet_evaluation.dawn import streams
from cadenet_evaluation.dawn.cache import EvaluationCache
from cadenet_evaluation.dawn.node_pipeline import (CachedDetector, latched_sequence, OfflineQualityNode,
                                                   quality_detector, safety_detector, safety_values)
from cadenet_quality.node_parameters import effective_values, node_values
from cadenet_quality.pipeline import preset_values

DEFAULT_CACHE = pathlib.Path("results/.cache/evaluate_dawn.sqlite3")


def parse_value(text: str):
    """Return a parameter value from its command-line text, typed as YAML types it (as ``-p`` does)."""
    import yaml

    return yaml.safe_load(text)


def parse_config(text: str) -> tuple[str, dict]:
    """``name:key=value,key=value`` (or ``name`` alone: no overrides) -> (name, overrides)."""
    name, _, body = text.partition(":")
    overrides = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        if not key or not _:
            raise ValueError(f"configuration {text!r}: {item!r} is not key=value")
        overrides[key.strip()] = parse_value(value.strip())
    return name, overrides


def weather_labels(samples, mode: str, root: pathlib.Path) -> list:
    """Per frame: the weather estimate made from it (the label the experience stream would latch), or None."""
    if mode == "none":
        return [None] * len(samples)
    if mode == "gt":
        return [s.condition for s in samples]
    if mode == "knn":
        from cadenet_evaluation.dawn.labels import load_experience_labels

        labels, note = load_experience_labels(root, 0, None)
        if "knn" not in labels:
            raise RuntimeError(f"no k-NN labels: {note}")
        print(f"evaluate_pipeline: weather from {note}")
        return [labels["knn"].get(s.image_path.name) for s in samples]
    raise ValueError(f"unknown weather source {mode!r}")


def time_pipeline(samples, values: dict, overrides: dict, frames: int, parameter_file=None) -> dict:
    """
    Return the node's pipeline time per frame next to its detector's alone, both uncached, on one core.

    Every ``len(samples) // frames``-th sample; a ratio within one run, so it holds on a busy machine too.
    """
    import numpy as np

    from cadenet_evaluation.dawn.node_pipeline import latched_from_label

    detector, _ = quality_detector(values)
    safety, _ = safety_detector(safety_values(), values["threads"])
    node = OfflineQualityNode(detector, parameter_file, overrides)  # the configuration ``values`` were read from
    alone, total, stages = [], [], {}
    for sample in samples[::max(1, len(samples) // frames)][:frames]:
        image = load_image(sample.image_path)
        frame_safety = safety.detect(image)
        start = time.perf_counter()
        detector.detect(image)
        alone.append(time.perf_counter() - start)
        result = node.process(image, frame_safety, latched_from_label(sample.condition))
        total.append(result.total_time)
        for stage, seconds in result.stage_times.items():
            stages.setdefault(stage, []).append(seconds)
    return {"frames": len(total), "detector_alone_ms": float(np.median(alone) * 1e3),
            "pipeline_ms": float(np.median(total) * 1e3), "ratio": float(np.median(total) / np.median(alone)),
            "stage_p50_ms": {k: float(np.median(v) * 1e3) for k, v in stages.items()}}


def choose(report: dict, timings: dict, precision_margin: float) -> dict:
    """
    Return every configuration's recall gain per ms, and the winner.

    The winner has the most gain per ms among those that meet every goal with ``precision_margin`` to spare on
    precision.
    """
    rows = {}
    for name, timing in timings.items():
        goals = report["goals"][name]
        gain = goals["recall_gain_vs_safety"]["value"]
        eligible = all(row["met"] for row in goals.values()) and \
            goals["precision_vs_safety"]["margin"] >= precision_margin
        rows[name] = {"recall_gain": gain, "precision_vs_safety": goals["precision_vs_safety"]["value"],
                      "macro_f1_gain": goals["macro_f1_gain"]["value"], "pipeline_ms": timing["pipeline_ms"],
                      "detector_ms": timing["detector_alone_ms"], "gain_per_ms": gain / timing["pipeline_ms"],
                      "eligible": bool(eligible)}
    eligible = [n for n, r in rows.items() if r["eligible"]]
    winner = max(eligible, key=lambda n: rows[n]["gain_per_ms"]) if eligible else None
    return {"rows": rows, "winner": winner, "precision_margin": precision_margin}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="evaluate_pipeline", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--split", choices=SPLITS, default="even", help="even: the tuning half (default)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition of the split")
    parser.add_argument("--preset", action="append", default=[], help="add a cadenet_quality preset as a "
                        "configuration (paper, clahe, union)")
    parser.add_argument("--config", action="append", default=[], metavar="NAME:KEY=VALUE,...",
                        help="add a configuration: the node's parameters with these overrides")
    parser.add_argument("--no-defaults", action="store_true", help="leave out the node's defaults")
    parser.add_argument("--params-file", type=pathlib.Path, default=None, help="quality_node parameter file "
                        "(default: the node's installed config/quality.yaml)")
    parser.add_argument("--weather", choices=("knn", "gt", "none"), default="knn")
    parser.add_argument("--same-frame-weather", action="store_true",
                        help="each frame gets its own estimate (not the previous frame's)")
    parser.add_argument("--cache", type=pathlib.Path, default=DEFAULT_CACHE)
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results"))
    parser.add_argument("--run", default="pipeline_eval")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--time-frames", type=int, default=0, metavar="N",
                        help="instead: time the first configuration's pipeline on N frames against its detector alone "
                             "(with --choose: the frames every configuration is timed on)")
    parser.add_argument("--choose", action="store_true",
                        help="also time every configuration and pick the most recall gain per ms (module doc)")
    parser.add_argument("--precision-margin", type=float, default=0.005,
                        help="--choose: precision margin over its goal a winner needs (0.005)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from cadenet_training.dawn_embeddings import dawn_root

    root = dawn_root(args.dawn, "evaluate_pipeline")
    if root is None:
        return 2
    try:
        configs = ([] if args.no_defaults else [("defaults", {})]) + \
            [(name, preset_values(name)) for name in args.preset] + [parse_config(text) for text in args.config]
        for _, overrides in configs:
            node_values(args.params_file, overrides)  # refuse a bad configuration before any work
    except ValueError as error:
        print(f"evaluate_pipeline: {error}", file=sys.stderr)
        return 2
    if not configs:
        print("evaluate_pipeline: no configuration to run", file=sys.stderr)
        return 2
    samples = split_samples(iter_samples(root), args.split)
    if args.limit > 0:
        samples = [s for c in streams.CONDITION_ORDER for s in [x for x in samples if x.condition == c][:args.limit]]
    if args.time_frames > 0 and not args.choose:
        name, overrides = configs[0]
        timing = time_pipeline(samples, node_values(args.params_file, overrides), overrides, args.time_frames,
                               args.params_file)
        print(f"evaluate_pipeline: {name}: pipeline p50 {timing['pipeline_ms']:.0f} ms a frame, the detector alone "
              f"{timing['detector_alone_ms']:.1f} ms: {timing['ratio']:.1f} detector times ({timing['frames']} frames, "
              f"one core); stages p50 " + ", ".join(f"{k} {v:.0f}" for k, v in timing["stage_p50_ms"].items()))
        output = args.output / args.run
        output.mkdir(parents=True, exist_ok=True)
        (output / "timing.json").write_text(json.dumps({"config": name, "overrides": overrides, **timing}, indent=1))
        return 0
    from tqdm import tqdm

    start = time.perf_counter()
    cache = EvaluationCache(args.cache)
    values = node_values(args.params_file)
    safety, safety_id = safety_detector(safety_values(), values["threads"])
    cached_safety = CachedDetector(safety, safety_id, cache)
    detectors, nodes = {}, {}
    for name, overrides in configs:  # one detector per distinct quality_model (and its settings)
        config_values = effective_values(node_values(args.params_file, overrides))
        key = tuple(config_values[k] for k in ("quality_model", "quality_model_fallback", "allow_download",
                                               "confidence", "detector_iou", "image_size", "device", "threads"))
        if key not in detectors:
            detectors[key] = CachedDetector(*quality_detector(config_values), cache)
        nodes[name] = OfflineQualityNode(detectors[key], args.params_file, overrides)
    latched = latched_sequence(weather_labels(samples, args.weather, root), not args.same_frame_weather)
    outputs = {"safety": []} | {name: [] for name in nodes}
    inferences = dict.fromkeys(nodes, 0)
    routed = {name: {} for name in nodes}
    kept = []
    try:
        for index, sample in enumerate(tqdm(samples, desc=f"pipeline ({args.split} half)", unit="img",
                                            disable=args.no_progress)):
            try:
                image = load_image(sample.image_path)
            except ValueError as error:
                print(f"evaluate_pipeline: skipped {sample.image_path}: {error}", file=sys.stderr)
                continue
            kept.append(sample)
            frame_safety = cached_safety.detect(image)
            outputs["safety"].append(frame_safety)
            for name, node in nodes.items():
                result = node.process(image, frame_safety, latched[index])
                outputs[name].append(result.fused)
                inferences[name] += result.inferences
                key = f"{result.weather.condition}->{result.filter_name}"
                routed[name][key] = routed[name].get(key, 0) + 1
            if index % 20 == 19:
                cache.commit()
    finally:
        cache.close()
    tables = streams.score_streams(outputs, [s.ground_truth for s in kept], [s.condition for s in kept])
    print(streams.format_table(tables))
    report = {"split": args.split, "images": len(kept), "weather": args.weather, "configs": dict(configs),
              "tables": tables, "inferences_per_frame": {n: c / max(1, len(kept)) for n, c in inferences.items()},
              "routing": routed, "goals": {}, "wall_s": time.perf_counter() - start,
              "detections_computed": sum(d.computed for d in detectors.values()) + cached_safety.computed}
    for name in nodes:
        if name in ("clahe", "union"):
            continue
        report["goals"][name] = streams.goal_check(tables, name)
        missed = [g for g, row in report["goals"][name].items() if not row["met"]]
        print(f"{name}: {len(report['goals'][name]) - len(missed)}/{len(report['goals'][name])} goals met"
              + (f"; missed {', '.join(missed)}" if missed else "")
              + f"; {report['inferences_per_frame'][name]:.2f} inferences/frame")
    output = args.output / args.run
    output.mkdir(parents=True, exist_ok=True)
    if args.choose:
        frames = args.time_frames or 20
        timings = {name: time_pipeline(kept, node_values(args.params_file, overrides), overrides, frames,
                                       args.params_file) for name, overrides in configs}
        report["choice"] = choice = choose(report, timings, args.precision_margin)
        print(f"\n| configuration | ΔR | ΔP | Δ macro F1 | pipeline ms (p50, {frames} frames, one core) | ΔR per "
              f"second | eligible |\n|---|---|---|---|---|---|---|")
        for name, row in choice["rows"].items():
            print(f"| {name} | {row['recall_gain']:+.4f} | {row['precision_vs_safety']:+.4f} | "
                  f"{row['macro_f1_gain']:+.4f} | {row['pipeline_ms']:.0f} | {row['gain_per_ms'] * 1e3:.3f} | "
                  f"{'yes' if row['eligible'] else 'no'} |")
        print(f"chosen by recall gain per ms on the {args.split} half: {choice['winner']}")
        (output / "choice.json").write_text(json.dumps(choice, indent=1))
    (output / "pipeline.json").write_text(json.dumps(report, indent=1, default=str))
    print(f"wrote {output / 'pipeline.json'} ({report['wall_s']:.0f} s, {report['detections_computed']} "
          f"detector runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
