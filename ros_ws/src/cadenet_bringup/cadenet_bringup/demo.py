"""
cadenet_demo: run the whole graph on a bag and print what came out.

    cadenet_demo --bag data/dawn_bag            # what `make demo` runs
    cadenet_demo --bag data/dawn_bag --without experience_node --rate 0.5
    cadenet_demo --bag data/dawn_jpeg_bag       # JPEG frames (make_bag --compressed): every camera node decodes

Starts every node of the graph as its own process (as cadenet_launch does), replays the bag,
listens to the outputs, and prints frames in, detection arrays out, safety latency p50/p95,
dropped frames, quality and track output. Node logs go to <results>/logs/, the summary to
<results>/summary.json.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import rclpy
from tqdm import tqdm

from cadenet_bag.bagio import BagReader, CAMERA_TYPES
from cadenet_bringup.graph_spec import CAMERA_NODES, camera_subscribers, core_split, graph_nodes, player_node
from cadenet_bringup.probe import GraphProbe, ProbeSpinner
from cadenet_bringup.supervisor import Graph, run_graph
from cadenet_common.ros import topics


def camera_frame_count(bag: str) -> int:
    with BagReader(bag) as reader:
        return sum(count for msgtype, count in reader.topics.values() if msgtype in CAMERA_TYPES)


def transport_overrides(bag: str, overrides: list[str]) -> list[str]:
    """Return ``NODE:camera_transport:=compressed`` for every camera node a compressed bag needs it for."""
    with BagReader(bag) as reader:
        if reader.camera_transport == "raw":
            return []
    return [f"{node}:camera_transport:=compressed" for node in CAMERA_NODES
            if not any(o.startswith(f"{node}:camera_transport:=") for o in overrides)]


def print_summary(summary: dict, elapsed_nodes: list[str]) -> None:
    def fmt(value, unit=""):
        return "-" if value is None else (f"{value:.1f}{unit}" if isinstance(value, float) else f"{value}{unit}")

    rows = [
        ("frames in (camera)", fmt(summary["frames_in"])),
        ("safety detection arrays out", fmt(summary["safety_arrays_out"])),
        ("safety latency p50 / p95", f"{fmt(summary['safety_latency_ms_p50'], ' ms')} / "
                                     f"{fmt(summary['safety_latency_ms_p95'], ' ms')}"),
        ("safety throughput", fmt(summary["safety_throughput_fps"], " fps")),
        ("dropped frames (safety)", fmt(summary["dropped_frames"])),
        ("quality detection arrays out", fmt(summary["quality_arrays_out"])),
        ("quality lag (median, frames)", fmt(summary["quality_lag_frames_median"])),
        ("track arrays out", fmt(summary["track_arrays_out"])),
        ("weather states / last", f"{summary['weather_states']} / {summary['weather_last'] or '-'}"),
    ]
    width = max(len(name) for name, _ in rows)
    print("\nCADENet demo summary (" + ", ".join(elapsed_nodes) + ")")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="cadenet_demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True, help="rosbag2 folder (make_bag writes one)")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    parser.add_argument("--without", default="", help="comma-separated nodes to leave out")
    parser.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results/demo"))
    parser.add_argument("--drain", type=float, default=5.0, help="s to let the nodes finish after the bag")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for one node, e.g. experience_node:sed_path:=data/sed.sqlite3")
    args = parser.parse_args(argv)

    if not pathlib.Path(args.bag, "metadata.yaml").is_file():
        print(f"cadenet_demo: {args.bag} is not a rosbag2 (run make_bag first, or `make demo`)", file=sys.stderr)
        return 2
    frames_in = camera_frame_count(args.bag)
    without = [n for n in args.without.split(",") if n]
    nodes = graph_nodes(without=without, overrides=args.param + transport_overrides(args.bag, args.param))
    nodes.append(player_node(args.bag, args.rate, camera_subscribers(n.executable for n in nodes)))
    core_split(nodes)
    args.results.mkdir(parents=True, exist_ok=True)

    rclpy.init()
    probe = GraphProbe()
    spinner = ProbeSpinner(probe)
    graph = Graph(nodes, prefix_output=False, log_dir=args.results / "logs").start()
    print(f"cadenet_demo: {', '.join(n.name for n in nodes)} started (ROS_DOMAIN_ID="
          f"{os.environ.get('ROS_DOMAIN_ID', '0')}); logs in {args.results / 'logs'}")
    progress = tqdm(total=frames_in, desc="safety frames", unit="frame")

    def tick():
        done = min(frames_in, probe.count(topics.SAFETY_DETECTIONS))
        if done != progress.n:
            progress.update(done - progress.n)

    try:
        code = run_graph(graph, drain=args.drain, on_tick=tick)
    finally:
        progress.close()
        summary = probe.summary(frames_in)
        spinner.close()
        rclpy.try_shutdown()
    summary["exit_code"] = code
    (args.results / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    print_summary(summary, [n.name for n in nodes])
    print(f"  summary JSON: {args.results / 'summary.json'}")
    if code != 0:
        print(f"cadenet_demo: the graph stopped with exit code {code}; see {args.results / 'logs'}",
              file=sys.stderr)
        return code
    if summary["safety_arrays_out"] == 0:
        print("cadenet_demo: no safety detections came out", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
