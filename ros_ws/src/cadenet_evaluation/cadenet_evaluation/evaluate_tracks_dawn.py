"""
evaluate_tracks_dawn: /cadenet/tracks of the real graph on DAWN's held-out half, scored against the bag's truth.

    evaluate_tracks_dawn                           # the odd (held-out) half at the camera's 10 fps, real nodes
    evaluate_tracks_dawn --split even              # the tuning half (where the tracker's choices are made)
    evaluate_tracks_dawn --limit 10 -p tracker_node:scene_start_min_score:=0.4

What users do: they replay DAWN as a bag and subscribe to /cadenet/tracks. The command builds the bag of one half
(``make_bag DAWN <data>/dawn_<split>_bag --split <split>``: the odd-index images of each condition, sorted by name,
10 fps of bag time, with /dawn/ground_truth), starts safety_node, quality_node and tracker_node as processes with
their own parameter files (``cadenet_bringup.launcher``; ``--nodes`` for others, ``-p`` for overrides), plays the
bag at its real rate, records /cadenet/safety/detections and /cadenet/tracks (``evaluate_graph.graph_recorder``)
and scores both per condition against the ground truth with ``cadenet_datasets.scoring`` (class-aware greedy
matching at IoU 0.5, DAWN's classes; the safety stream at confidence 0.25, the tracks with every box published).

DAWN is a set of unrelated stills: each frame is a new scene. The goal (issue 11): tracks recall >= 0.95 x the
safety stream's, at precision >= the safety stream's - 0.02. Writes ``results/evaluate_tracks_dawn/<split>.json``
and ``<split>.png``.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

from cadenet_common.shared_data import shared_dir
from cadenet_evaluation.dawn import streams
from cadenet_evaluation.evaluate_graph import build_bag, graph_recorder, read_frames, Recording
from cadenet_evaluation.graph_replay import replay
from cadenet_evaluation.results import write_json_and_figure

NODES = ("safety_node", "quality_node", "tracker_node")
GOAL_RECALL_RATIO = 0.95
GOAL_PRECISION_DROP = 0.02


def run_graph_on_bag(bag: pathlib.Path, nodes: list, overrides: list, rate: float, domain_id: int,
                     log_dir: pathlib.Path, frames: int) -> Recording:
    """Start ``nodes`` (the real processes), play ``bag`` at ``rate``, record what the graph publishes."""
    recording = Recording("tracks", False, {"overrides": list(overrides)})
    start = time.perf_counter()
    _, recording.exit_code = replay(bag, nodes, overrides, domain_id, log_dir, lambda: graph_recorder(recording),
                                    lambda: len(recording.safety), frames, rate)
    recording.wall_s = time.perf_counter() - start
    return recording


def score(recording: Recording, frames: list) -> dict:
    """Per-condition tables of the safety stream (conf 0.25) and the tracks (every box), same frames."""
    from cadenet_common.detections import Detections

    empty = Detections.empty()
    outputs = {"safety": [recording.safety.get(f.stamp, empty) for f in frames],
               "tracks": [recording.tracks.get(f.stamp, empty) for f in frames]}
    return streams.score_streams(outputs, [f.ground_truth for f in frames], [f.condition for f in frames])


def goal(tables: dict) -> dict:
    safety, tracks = tables["safety"]["all"], tables["tracks"]["all"]
    ratio = tracks["recall"] / safety["recall"] if safety["recall"] > 0 else float("nan")
    drop = tracks["precision"] - safety["precision"]
    return {"recall_ratio": ratio, "precision_difference": drop,
            "met": bool(ratio >= GOAL_RECALL_RATIO and drop >= -GOAL_PRECISION_DROP)}


def plot(tables: dict):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = [c for c in tables["safety"] if isinstance(tables["safety"][c], dict) and "recall" in tables["safety"][c]]
    figure, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    x = np.arange(len(rows))
    for axis, metric in zip(axes, ("recall", "precision")):
        for offset, name, color in ((-0.2, "safety", "tab:blue"), (0.2, "tracks", "tab:orange")):
            axis.bar(x + offset, [tables[name][r][metric] for r in rows], 0.4, label=name, color=color)
        axis.set_xticks(x, rows)
        axis.set_ylim(0, 1)
        axis.set_title(metric)
        axis.grid(axis="y", alpha=0.3)
    axes[0].legend()
    figure.suptitle("DAWN through the graph: /cadenet/safety/detections (conf 0.25) vs /cadenet/tracks")
    figure.tight_layout()
    return figure


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="evaluate_tracks_dawn", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--split", choices=("odd", "even", "all"), default="odd",
                        help="odd: the held-out half (default); even: the tuning half")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (before the split)")
    parser.add_argument("--data", type=pathlib.Path, default=pathlib.Path("data"), help="where the bag is built")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor (1: the camera's 10 fps)")
    parser.add_argument("--nodes", default=",".join(NODES), help="graph nodes to start (comma-separated)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for one node, e.g. tracker_node:scene_start_min_score:=0.4")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),
                        help="ROS_DOMAIN_ID of the run (default: the environment's)")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/evaluate_tracks_dawn"))
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    dawn = args.dawn or shared_dir() / "dawn"
    if not dawn.is_dir():
        print(f"evaluate_tracks_dawn: no DAWN at {dawn} (give --dawn)", file=sys.stderr)
        return 2
    suffix = "" if not args.limit else f"_first{args.limit}"
    bag = args.data / f"dawn_{args.split}_bag{suffix}"
    build_bag(dawn, bag, args.split, args.limit)
    frames = read_frames(bag)
    nodes = [n for n in args.nodes.split(",") if n]
    recording = run_graph_on_bag(bag, nodes, args.param, args.rate, args.domain_id, args.output / "logs",
                                 len(frames))
    tables = score(recording, frames)
    verdict = goal(tables)
    tracker = next((v for k, v in recording.diagnostics.items() if k.endswith("tracker_node")), {})
    print(f"\nDAWN {args.split} half through {', '.join(nodes)} at {args.rate:g} x 10 fps ({len(frames)} frames; "
          f"{len(recording.safety)} safety arrays, {len(recording.tracks)} track arrays; tracker: scene changes "
          f"{tracker.get('scene_changes', '-')}, camera motion used {tracker.get('camera_motion_used', '-')})")
    print(streams.format_table(tables, base="safety"))
    print(f"goal (tracks recall >= {GOAL_RECALL_RATIO} x safety's, precision >= safety's - {GOAL_PRECISION_DROP}): "
          f"recall ratio {verdict['recall_ratio']:.3f}, precision {verdict['precision_difference']:+.3f}: "
          f"{'MET' if verdict['met'] else 'MISSED'}")
    report = {"split": args.split, "limit": args.limit, "bag": str(bag), "nodes": nodes, "overrides": args.param,
              "rate": args.rate, "frames": len(frames), "safety_arrays": len(recording.safety),
              "track_arrays": len(recording.tracks), "tables": tables, "goal": verdict,
              "tracker_diagnostics": tracker, "exit_code": recording.exit_code, "wall_s": recording.wall_s}
    name = args.split + suffix
    json_path, png = write_json_and_figure(args.output, name, report, plot(tables))
    print(f"results: {json_path}, {png}")
    return 0 if recording.exit_code == 0 else recording.exit_code


if __name__ == "__main__":
    sys.exit(main())
