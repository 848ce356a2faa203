"""
benchmark_safety: per-frame latency and throughput of the safety stream on a bag.

    benchmark_safety --bag data/dawn_bag               # `make benchmark`
    benchmark_safety --bag data/dawn_bag --rate 3 --duration 30

Two measurements in one run, so they compare as a ratio on the same (noisy) machine:
  1. the detector alone, in this process, on the bag's first ``--frames`` camera frames;
  2. the safety node as its own process fed by the bag player at ``--rate`` x the recorded
     rate (faster than it can keep up with, so throughput is its saturated rate): latency
     from frame arrival to publish (p50/p95, from DetectionArray.processing_time), output
     frames per second, frames dropped for newer ones.
Writes results/benchmark_safety/{benchmark.json,latency.png}.
"""
from __future__ import annotations

import argparse
import json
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


def detector_alone(bag: str, frames: int, model: str) -> dict:
    detector = Detector(model)
    detector.warm_up()
    store = typestore()
    times = []
    with BagReader(bag) as reader:
        camera = [t for t, (kind, _) in reader.topics.items() if kind == IMAGE_TYPE]
        for message in tqdm(reader.messages(camera), total=frames, desc="detector alone", unit="frame"):
            if len(times) >= frames:
                break
            bgr = image_to_bgr8(store.deserialize_cdr(message.data, message.msgtype))
            start = time.perf_counter()
            detector.detect(bgr)
            times.append(time.perf_counter() - start)
    ms = np.array(times) * 1e3
    return {"frames": len(ms), "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "fps": float(1e3 / ms.mean()), "model": detector.source, "all_ms": ms.tolist()}


def node_in_graph(bag: str, rate: float, duration: float, model: str, only=("safety_node",), overrides=(),
                  log_dir: pathlib.Path = pathlib.Path("results/benchmark_safety/logs"),
                  core_split_nodes: bool = False) -> dict:
    """
    Play ``duration`` s of the bag at ``rate`` to the graph's ``only`` nodes; measure the safety stream.

    With ``core_split_nodes`` the nodes get the launcher's core split (the safety stream's cores of
    its own), as ``cadenet_launch`` runs them.
    """
    import rclpy

    from cadenet_bringup.launcher import core_split, Graph, graph_nodes, player_node, run_graph
    from cadenet_bringup.probe import GraphProbe, ProbeSpinner

    nodes = graph_nodes(only=list(only), overrides=[f"safety_node:model:={model}", *overrides])
    cameras = sum(1 for n in nodes if n.executable in ("safety_node", "quality_node", "experience_node"))
    player = player_node(bag, rate, max(1, cameras), [f"duration:={duration}", f"topics:=['{CAMERA_TOPIC}']"])
    nodes.append(player)
    if core_split_nodes:
        core_split(nodes)
    rclpy.init()
    probe = GraphProbe("benchmark_probe")
    spinner = ProbeSpinner(probe)
    graph = Graph(nodes, prefix_output=False, log_dir=log_dir).start()
    try:
        code = run_graph(graph, drain=3.0)
    finally:
        with probe.lock:
            arrivals = list(probe.arrivals[topics.SAFETY_DETECTIONS])
            diagnostics = dict(probe.diagnostics)
        spinner.close()
        rclpy.try_shutdown()
    player_stats = diagnostics.get("cadenet: bag_player", {})
    frames_in = int(player_stats.get(f"published{CAMERA_TOPIC}", 0))
    latency = np.array([a.processing_time for a in arrivals]) * 1e3
    span = arrivals[-1].received - arrivals[0].received if len(arrivals) > 1 else float("nan")
    safety_stats = diagnostics.get("cadenet: safety_node", {})
    return {"exit_code": code, "input_rate_fps": None, "frames_in": frames_in, "frames_out": len(arrivals),
            "frames_dropped": int(safety_stats.get("frames_dropped", frames_in - len(arrivals))),
            "p50_ms": float(np.median(latency)) if len(latency) else None,
            "p95_ms": float(np.percentile(latency, 95)) if len(latency) else None,
            "throughput_fps": (len(arrivals) - 1) / span if len(arrivals) > 1 else None,
            "all_ms": latency.tolist()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="benchmark_safety", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True)
    parser.add_argument("--rate", type=float, default=3.0, help="playback factor for the node run (3)")
    parser.add_argument("--duration", type=float, default=40.0, help="s of bag time to play (40)")
    parser.add_argument("--frames", type=int, default=100, help="frames for the detector-alone run")
    parser.add_argument("--model", default="yolo11n")
    parser.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results/benchmark_safety"))
    args = parser.parse_args(argv)
    if not pathlib.Path(args.bag, "metadata.yaml").is_file():
        print(f"benchmark_safety: {args.bag} is not a rosbag2 (make_bag writes one)", file=sys.stderr)
        return 2
    with BagReader(args.bag) as reader:
        period = reader.duration / max(1, reader.topics.get(CAMERA_TOPIC, ("", 1))[1] - 1) * 1e-9
    alone = detector_alone(args.bag, args.frames, args.model)
    node = node_in_graph(args.bag, args.rate, args.duration, args.model)
    node["input_rate_fps"] = args.rate / period if period > 0 else None

    print("\nSafety stream benchmark (this machine, CPU)")
    print(f"  detector alone   : p50 {alone['p50_ms']:.1f} ms, p95 {alone['p95_ms']:.1f} ms, "
          f"{alone['fps']:.1f} fps over {alone['frames']} frames ({alone['model']})")
    if node["p50_ms"] is not None:
        print(f"  safety node      : latency p50 {node['p50_ms']:.1f} ms, p95 {node['p95_ms']:.1f} ms "
              f"(frame arrival -> publish)")
        print(f"                     throughput {node['throughput_fps']:.1f} fps at an input of "
              f"{node['input_rate_fps']:.1f} fps; {node['frames_out']} of {node['frames_in']} frames answered, "
              f"{node['frames_dropped']} dropped for newer ones")
        print(f"  node / detector  : p50 ratio {node['p50_ms'] / alone['p50_ms']:.2f} "
              f"(transport + conversion + publish overhead)")
    print(f"  paper (GPU)      : {PAPER_GPU_MS:.0f} ms, ~44 fps on an RTX 3050 Laptop GPU")
    args.results.mkdir(parents=True, exist_ok=True)
    (args.results / "benchmark.json").write_text(json.dumps({"detector_alone": alone, "safety_node": node,
                                                             "paper_gpu_ms": PAPER_GPU_MS}, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axis = plt.subplots(figsize=(7, 4))
        axis.hist(alone["all_ms"], bins=40, alpha=0.6, label="detector alone")
        if node["all_ms"]:
            axis.hist(node["all_ms"], bins=40, alpha=0.6, label="safety node (arrival to publish)")
        axis.axvline(PAPER_GPU_MS, color="k", linestyle="--", label="paper, GPU")
        axis.set_xlabel("ms per frame")
        axis.set_ylabel("frames")
        axis.legend()
        figure.tight_layout()
        figure.savefig(args.results / "latency.png", dpi=120)
    except ImportError:
        pass
    print(f"  written: {args.results / 'benchmark.json'}, {args.results / 'latency.png'}")
    return node["exit_code"]


if __name__ == "__main__":
    sys.exit(main())
