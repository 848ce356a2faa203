"""
benchmark_safety: the safety stream's speed on a bag, and the goals of issue 18 side by side.

    benchmark_safety --bag data/dawn_bag               # `make benchmark`
    benchmark_safety --bag data/dawn_bag --rate 3 --duration 30 --no-quality

Everything in one run, so it compares as ratios on the same (noisy) machine; the node's model (``--model``,
default the safety node's own: the family of input shapes `make models` made, see ``cadenet_common.detector``)
beside today's (``--baseline``, the shipped 640x640 export) and, for the goal's detector time, yolo11n_640x384:
  1. each detector alone, in this process, one inference thread on one core, interleaved frame by frame on
     the bag's first ``--frames`` camera frames: the time of each and their ratio;
  2. each detector on DAWN's held-out odd half at the safety stream's confidence (0.25): precision and recall
     (cached by image content in ``--cache``);
  3. the safety node (+ tracker) with each model as its own processes at saturation: the bag player at
     ``--rate`` x the recorded rate (by default fast enough for the faster detector: 1.5 x its own limit from
     step 1, at least 30 fps; a 30 fps camera does not saturate a detector of 12 ms), the launcher's core split
     (the safety node's core of its own):
     latency from frame arrival to publish (p50/p95, from DetectionArray.processing_time), output frames per
     second, frames dropped for newer ones; the throughput over the detector's own limit on that core (1 /
     its time alone), and times today's 640x640 time (the machine-independent speed-up);
  4. (unless ``--no-quality``) the full graph at the bag's rate (10 fps), shipped defaults against today's
     (the 640x640 model in both streams, the quality stream's 2 x 2 tiles): the quality stream's latency p50.
Writes results/benchmark_safety/{benchmark.json,latency.png}.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np
from tqdm import tqdm

from cadenet_bag.bagio import BagReader, CAMERA_TOPIC, IMAGE_TYPE, typestore
from cadenet_common.detector import Detector
from cadenet_common.image_conversion import image_to_bgr8
from cadenet_common.ros import topics

PAPER_GPU_MS = 23.0  # YOLOv11n on an RTX 3050 Laptop GPU (paper, Section 4.2)
BASELINE = "yolo11n"  # today's safety detector: the shipped 640x640 export
SIXTEEN_NINE = "yolo11n_640x384"  # the goal's detector time: the shipped weights at 16:9
# Today's graph (before issue 18): the 640x640 model in both streams, the quality stream's 2 x 2 tiles.
TODAY = ("safety_node:model:=yolo11n", "quality_node:quality_model_fallback:=yolo11n",
         "quality_node:single_view_model:=''", "quality_node:tile_rows:=2", "quality_node:tile_cols:=2")
SATURATION_FACTOR = 1.5  # the saturation runs' camera, as a multiple of the faster detector's own limit
SATURATION_MIN_RATE = 3.0  # ... and at least 3 x the bag's 10 fps (the issue's 30 fps)
SATURATION_WALL_S = 20.0  # s of wall time a saturation run plays at most (the whole bag where it is shorter)
GOALS = {"detector_time_ratio": (0.65, "<="), "recall_difference": (0.005, "abs<="),
         "precision_difference": (0.005, "abs<="), "saturation_over_limit": (0.90, ">="),
         "speed_up": (1.3, ">="), "quality_latency_ratio": (0.5, "<=")}


def detectors_alone(bag: str, frames: int, models: list[str]) -> dict:
    """Time each model's ``detect`` on the bag's first frames, one thread on one core, interleaved per frame."""
    import cv2

    cv2.setNumThreads(1)
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(affinity)})  # the safety node's core under the launcher's split
    try:
        detectors = {}
        for model in models:
            detectors[model] = Detector(model, allow_download=False)
            detectors[model].limit_threads(1)
            detectors[model].warm_up()
        store = typestore()
        times = {model: [] for model in models}
        with BagReader(bag) as reader:
            camera = [t for t, (kind, _) in reader.topics.items() if kind == IMAGE_TYPE]
            for index, message in enumerate(tqdm(reader.messages(camera), total=frames, desc="detectors alone",
                                                 unit="frame")):
                if index >= frames:
                    break
                bgr = image_to_bgr8(store.deserialize_cdr(message.data, message.msgtype))
                for model in models[::1 if index % 2 else -1]:  # alternate who goes first
                    start = time.perf_counter()
                    detectors[model].detect(bgr)
                    times[model].append(time.perf_counter() - start)
    finally:
        os.sched_setaffinity(0, affinity)
    out = {}
    for model, detector in detectors.items():
        ms = np.array(times[model]) * 1e3
        out[model] = {"frames": len(ms), "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                      "fps": float(1e3 / ms.mean()), "model": detector.source,
                      "input_shapes": [list(s) for s in detector.input_shapes], "all_ms": ms.tolist()}
    return out


def held_out_accuracy(models: list[str], dawn, cache_path: pathlib.Path) -> dict:
    """Return each model's precision and recall on DAWN's held-out (odd) half at the safety confidence."""
    from cadenet_datasets import scoring
    from cadenet_datasets.dawn import iter_samples, load_image, split_samples
    from cadenet_evaluation.dawn.cache import EvaluationCache
    from cadenet_evaluation.dawn.node_pipeline import CachedDetector, detector_id
    from cadenet_evaluation.dawn.streams import counts_of, stream_table

    samples = split_samples(iter_samples(dawn), "odd")
    cache = EvaluationCache(cache_path)
    out = {}
    try:
        for model in models:
            detector = Detector(model, confidence=scoring.CONFIDENCE, allow_download=False)
            cached = CachedDetector(detector, detector_id(detector, scoring.CONFIDENCE, detector.iou,
                                                          detector.image_size), cache)
            detections, kept = [], []
            for sample in tqdm(samples, desc=f"held-out half, {model}", unit="img"):
                try:
                    image = load_image(sample.image_path)
                except ValueError:
                    continue
                detections.append(cached.detect(image))
                kept.append(sample)
            cache.commit()
            table = stream_table([s.condition for s in kept], counts_of([s.ground_truth for s in kept], detections,
                                                                        scoring.CONFIDENCE))
            out[model] = {"images": len(kept), "precision": table["all"]["precision"],
                          "recall": table["all"]["recall"], "macro_f1": table["macro_f1"], "table": table}
    finally:
        cache.close()
    return out


def node_in_graph(bag: str, rate: float, duration: float, model: str, only=("safety_node",), overrides=(),
                  log_dir: pathlib.Path = pathlib.Path("results/benchmark_safety/logs"),
                  core_split_nodes: bool = False, realtime: bool = True) -> dict:
    """
    Play ``duration`` s of the bag at ``rate`` to the graph's ``only`` nodes; measure the safety stream.

    With ``core_split_nodes`` the nodes get the launcher's core split (the safety stream's cores of
    its own), as ``cadenet_launch`` runs them; ``realtime=False`` runs them under the normal scheduler
    (``cadenet_launch --no-realtime``).
    """
    import rclpy

    from cadenet_bringup.graph_spec import camera_subscribers, core_split, graph_nodes, player_node
    from cadenet_bringup.supervisor import Graph, run_graph
    from cadenet_bringup.probe import GraphProbe, ProbeSpinner

    nodes = graph_nodes(only=list(only), overrides=[f"safety_node:model:={model}", *overrides], realtime=realtime)
    cameras = camera_subscribers(n.executable for n in nodes)
    player = player_node(bag, rate, cameras, [f"duration:={duration}", f"topics:=['{CAMERA_TOPIC}']"])
    nodes.append(player)
    if core_split_nodes:
        core_split(nodes)
    rclpy.init(args=[])  # not sys.argv: its -p NODE:KEY:=VALUE would read as remap rules
    probe = GraphProbe("benchmark_probe")
    spinner = ProbeSpinner(probe)
    graph = Graph(nodes, prefix_output=False, log_dir=log_dir).start()
    try:
        code = run_graph(graph, drain=3.0)
    finally:
        with probe.lock:
            arrivals = list(probe.arrivals[topics.SAFETY_DETECTIONS])
            quality = list(probe.arrivals[topics.QUALITY_DETECTIONS])
            diagnostics = dict(probe.diagnostics)
        spinner.close()
        rclpy.try_shutdown()
    player_stats = diagnostics.get("cadenet: bag_player", {})
    safety_stats = diagnostics.get("cadenet: safety_node", {})
    # the safety node's count is the newer (it reports through the drain; the player's last report may be a second
    # old when it exits): frames it received, and those the camera topic lost before it (newer frames came first)
    frames_in = max(int(player_stats.get(f"published{CAMERA_TOPIC}", 0)),
                    int(safety_stats.get("frames_received", 0)) + int(safety_stats.get("frames_lost_before_node", 0)))
    latency = np.array([a.processing_time for a in arrivals]) * 1e3
    span = arrivals[-1].received - arrivals[0].received if len(arrivals) > 1 else float("nan")
    # the camera's rate as it was played (the player may fall short of its nominal rate): frames over the output span
    input_fps = (frames_in - 1) / span if frames_in > 1 and span > 0 else None
    return {"exit_code": code, "input_rate_fps": input_fps, "frames_in": frames_in, "frames_out": len(arrivals),
            "saturated": len(arrivals) < frames_in,  # it had more frames than it could take
            "frames_dropped": int(safety_stats.get("frames_dropped", frames_in - len(arrivals))),
            "p50_ms": float(np.median(latency)) if len(latency) else None,
            "p95_ms": float(np.percentile(latency, 95)) if len(latency) else None,
            "throughput_fps": (len(arrivals) - 1) / span if len(arrivals) > 1 else None,
            "all_ms": latency.tolist(), "quality_arrays": len(quality),
            "quality_p50_ms": float(np.median([a.processing_time for a in quality]) * 1e3) if quality else None,
            "quality_p95_ms": float(np.percentile([a.processing_time for a in quality], 95) * 1e3) if quality
            else None}


def saturated_fps(run: dict) -> float:
    """Return a saturation run's throughput; NaN where the node answered every frame (then it is the camera's)."""
    return run["throughput_fps"] if run["saturated"] and run["throughput_fps"] else float("nan")


def goal_row(name: str, value) -> dict:
    """Return ``value`` against its goal in GOALS: the value, the goal's text, whether it is met."""
    target, comparison = GOALS[name]
    if value is None or value != value:
        return {"value": None, "goal": f"{comparison} {target}", "met": False}
    met = {"<=": value <= target, ">=": value >= target, "abs<=": abs(value) <= target}[comparison]
    return {"value": float(value), "goal": f"{comparison.replace('abs', '|x| ')} {target}", "met": bool(met)}


def print_goals(goals: dict, rows: dict) -> None:
    print("\nIssue 18 goals (one run, this machine; accuracy on DAWN's held-out odd half)")
    print(f"  {'metric':<58}{'today':>12}{'now':>12}{'ratio / diff':>14}  goal        met")
    for name, (label, today, now) in rows.items():
        goal = goals[name]
        value = "n/a" if goal["value"] is None else f"{goal['value']:.3f}"
        print(f"  {label:<58}{today:>12}{now:>12}{value:>14}  {goal['goal']:<10}  {goal['met']}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="benchmark_safety", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True)
    parser.add_argument("--rate", type=float, default=0.0, help="playback factor for the saturation runs (0: 1.5 x "
                        "the faster detector's own limit, at least 3, i.e. 30 fps)")
    parser.add_argument("--duration", type=float, default=0.0, help="s of bag time per saturation run (0: 20 s of "
                        "wall time at that rate, at most the whole bag)")
    parser.add_argument("--frames", type=int, default=100, help="frames for the detector-alone timing")
    parser.add_argument("--model", default=None, help="the safety model (default: the node's own, as it resolves)")
    parser.add_argument("--baseline", default=BASELINE, help=f"today's model ({BASELINE})")
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default ../shared/dawn)")
    parser.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("results/.cache/evaluate_dawn.sqlite3"))
    parser.add_argument("--quality-duration", type=float, default=40.0,
                        help="s of bag time of each full-graph run at the bag's rate (40)")
    parser.add_argument("--no-quality", action="store_true", help="leave out the full-graph quality latency runs")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for the full graph's nodes, e.g. experience_node:sed_path:=...")
    parser.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results/benchmark_safety"))
    args = parser.parse_args(argv)
    if not pathlib.Path(args.bag, "metadata.yaml").is_file():
        print(f"benchmark_safety: {args.bag} is not a rosbag2 (make_bag writes one)", file=sys.stderr)
        return 2
    from cadenet_datasets.dawn import default_dawn_root
    from cadenet_common.model_files import choose_model, resolve_local_model
    from cadenet_evaluation.benchmark_isolation import FULL_GRAPH, SAFETY_ALONE
    from cadenet_evaluation.dawn.node_pipeline import safety_values

    values = safety_values()
    model, why = choose_model(args.model or values["model"], "" if args.model else values["model_fallback"])
    if why:
        print(f"benchmark_safety: {why}")
    models = list(dict.fromkeys([model, args.baseline]))
    timed = list(dict.fromkeys([model, *([SIXTEEN_NINE] if resolve_local_model(SIXTEEN_NINE) else []),
                                args.baseline]))
    with BagReader(args.bag) as reader:
        period = reader.duration / max(1, reader.topics.get(CAMERA_TOPIC, ("", 1))[1] - 1) * 1e-9
        bag_seconds = reader.duration * 1e-9
    alone = detectors_alone(args.bag, args.frames, timed)
    fastest_limit = 1e3 / min(alone[name]["p50_ms"] for name in models)
    rate = args.rate or max(SATURATION_MIN_RATE, SATURATION_FACTOR * fastest_limit * period)
    duration = args.duration or min(bag_seconds, SATURATION_WALL_S * rate)
    print(f"benchmark_safety: saturation runs at x{rate:.1f} ({rate / period:.0f} fps; the faster detector's own "
          f"limit {fastest_limit:.0f} fps), {duration:.0f} s of bag time")
    dawn = args.dawn or default_dawn_root()
    accuracy = held_out_accuracy(models, dawn, args.cache) if pathlib.Path(dawn).is_dir() else {}
    nodes = {}
    for name in models:
        nodes[name] = node_in_graph(args.bag, rate, duration, name, SAFETY_ALONE,
                                    log_dir=args.results / "logs" / f"saturation_{name}", core_split_nodes=True)
        nodes[name]["nominal_input_fps"] = rate / period if period > 0 else None
    quality = {}
    if not args.no_quality:
        for name, overrides in (("today", TODAY), ("now", ())):
            quality[name] = node_in_graph(args.bag, 1.0, args.quality_duration, model if name == "now" else
                                          args.baseline, FULL_GRAPH, [*args.param, *overrides],
                                          args.results / "logs" / f"graph_{name}", core_split_nodes=True)

    new, old = alone[model], alone[args.baseline]
    sixteen_nine = alone.get(SIXTEEN_NINE, new)
    node = nodes[model]
    print("\nSafety stream benchmark (this machine, CPU)")
    for name in timed:
        a, n = alone[name], nodes.get(name, {"p50_ms": None})
        shapes = ", ".join(f"{w}x{h}" for h, w in a["input_shapes"])
        print(f"  {name}\n    alone: p50 {a['p50_ms']:.1f} ms, p95 {a['p95_ms']:.1f} ms, one core (inputs {shapes})")
        if n["p50_ms"] is not None:
            print(f"    node : latency p50 {n['p50_ms']:.1f} ms, p95 {n['p95_ms']:.1f} ms (arrival -> "
                  f"publish); {n['throughput_fps']:.1f} fps at an input of {n['input_rate_fps'] or 0:.1f} fps "
                  f"(nominal {n['nominal_input_fps']:.0f}{'' if n['saturated'] else ', NOT saturated'}); "
                  f"{n['frames_out']} of {n['frames_in']} frames answered, {n['frames_dropped']} dropped")
    print(f"  paper (GPU)        : {PAPER_GPU_MS:.0f} ms, ~44 fps on an RTX 3050 Laptop GPU")
    throughput, today_fps = saturated_fps(node), saturated_fps(nodes[args.baseline])
    acc_new, acc_old = accuracy.get(model, {}), accuracy.get(args.baseline, {})
    q_now, q_today = quality.get("now", {}).get("quality_p50_ms"), quality.get("today", {}).get("quality_p50_ms")
    goals = {
        "detector_time_ratio": goal_row("detector_time_ratio", sixteen_nine["p50_ms"] / old["p50_ms"]),
        "recall_difference": goal_row("recall_difference", acc_new.get("recall", float("nan"))
                                      - acc_old.get("recall", float("nan"))),
        "precision_difference": goal_row("precision_difference", acc_new.get("precision", float("nan"))
                                         - acc_old.get("precision", float("nan"))),
        "saturation_over_limit": goal_row("saturation_over_limit", throughput * new["p50_ms"] / 1e3),
        "speed_up": goal_row("speed_up", throughput * old["p50_ms"] / 1e3),
        "quality_latency_ratio": goal_row("quality_latency_ratio", q_now / q_today if q_now and q_today else None),
    }

    def fmt(value, spec=".3f"):
        return "n/a" if value is None or value != value else format(value, spec)

    rows = {
        "detector_time_ratio": ("safety detector time 640x384 / 640x640, one core (ms)", fmt(old["p50_ms"], ".1f"),
                                fmt(sixteen_nine["p50_ms"], ".1f")),
        "recall_difference": ("safety recall, held-out, conf 0.25", fmt(acc_old.get("recall")),
                              fmt(acc_new.get("recall"))),
        "precision_difference": ("safety precision, held-out, conf 0.25", fmt(acc_old.get("precision")),
                                 fmt(acc_new.get("precision"))),
        "saturation_over_limit": (f"safety node at saturation ({node['input_rate_fps'] or 0:.0f} fps in), alone / "
                                  "its detector's limit",
                                  fmt(today_fps * old["p50_ms"] / 1e3), fmt(throughput * new["p50_ms"] / 1e3)),
        "speed_up": ("that throughput x today's 640x640 time (fps)", fmt(today_fps, ".1f"), fmt(throughput, ".1f")),
        "quality_latency_ratio": ("quality latency p50, full graph at 10 fps (ms)", fmt(q_today, ".0f"),
                                  fmt(q_now, ".0f")),
    }
    print_goals(goals, rows)
    print(f"  (the node's detector, the family of shapes, on the bag's frames: p50 {new['p50_ms']:.1f} ms, "
          f"{new['p50_ms'] / old['p50_ms']:.3f} of 640x640; its limit is what the saturation row divides by)")
    if quality:
        for name in ("today", "now"):
            q = quality[name]
            print(f"  quality stream ({name}): {q['quality_arrays']} arrays of {q['frames_in']} frames, p50 "
                  f"{fmt(q['quality_p50_ms'], '.0f')} ms, p95 {fmt(q['quality_p95_ms'], '.0f')} ms; safety "
                  f"{q['frames_out']} of {q['frames_in']}")
    args.results.mkdir(parents=True, exist_ok=True)
    report = {"models": models, "why_fallback": why, "detector_alone": alone, "held_out": accuracy,
              "safety_node": nodes, "quality_full_graph": quality, "goals": goals, "paper_gpu_ms": PAPER_GPU_MS,
              "load_average": os.getloadavg()}
    (args.results / "benchmark.json").write_text(json.dumps(report, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4))
    for name in models:
        axis.hist(alone[name]["all_ms"], bins=40, alpha=0.5, label=f"{name} alone")
        if nodes[name]["all_ms"]:
            axis.hist(nodes[name]["all_ms"], bins=40, alpha=0.5, label=f"{name} node (arrival to publish)")
    axis.axvline(PAPER_GPU_MS, color="k", linestyle="--", label="paper, GPU")
    axis.set_xlabel("ms per frame")
    axis.set_ylabel("frames")
    axis.legend()
    figure.tight_layout()
    figure.savefig(args.results / "latency.png", dpi=120)
    plt.close(figure)
    print(f"  written: {args.results / 'benchmark.json'}, {args.results / 'latency.png'}")
    return max(n["exit_code"] for n in [*nodes.values(), *quality.values()])


if __name__ == "__main__":
    sys.exit(main())
