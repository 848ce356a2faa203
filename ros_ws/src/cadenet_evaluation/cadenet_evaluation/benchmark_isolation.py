"""
benchmark_isolation: what the rest of the graph costs the safety stream at saturation (the paper's claim: nothing).

    benchmark_isolation --bag data/dawn_bag                 # DAWN at 30 fps: faster than the safety node
    benchmark_isolation --bag data/dawn_bag --repeats 3 --duration 30
    benchmark_isolation --bag data/dawn_bag --with overlay_node,foxglove_bridge   # B with the live views on

With the camera faster than the safety node can follow (``--rate`` x the bag's rate; the DAWN bag
is 10 fps, so the default 3 gives 30 fps), the same core budget (the launcher's core split: the
safety stream on cores of its own) and the nodes' own parameter files, it runs alternately
  A. safety + tracker + bag player, and
  B. the full graph (safety, tracker, quality, experience; with ``--with`` the optional live views too) + bag player,
``--repeats`` times each (A B A B ...: slow drifts of the machine hit both), and prints side by side
the safety stream's throughput (fps out), its latency p50/p95 (frame arrival to publish, from
DetectionArray.processing_time) and the ratios B / A against the goals: throughput >= 0.95,
p50 <= 1.10, p95 <= 1.25. Writes results/benchmark_isolation/{isolation.json,isolation.png}.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from cadenet_evaluation.benchmark_safety import node_in_graph

GOALS = {"throughput": 0.95, "p50": 1.10, "p95": 1.25}
SAFETY_ALONE = ("safety_node", "tracker_node")
FULL_GRAPH = ("safety_node", "tracker_node", "quality_node", "experience_node")


def pooled(runs: list[dict]) -> dict:
    """Return the throughput and latency percentiles over every frame of the runs of one configuration."""
    latency = np.concatenate([np.asarray(r["all_ms"]) for r in runs]) if runs else np.zeros(0)
    fps = [r["throughput_fps"] for r in runs if r["throughput_fps"]]
    return {"runs": len(runs), "throughput_fps": float(np.mean(fps)) if fps else float("nan"),
            "p50_ms": float(np.percentile(latency, 50)) if latency.size else float("nan"),
            "p95_ms": float(np.percentile(latency, 95)) if latency.size else float("nan"),
            "frames_in": int(sum(r["frames_in"] for r in runs)), "frames_out": int(sum(r["frames_out"] for r in runs)),
            "per_run_fps": fps}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="benchmark_isolation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True)
    parser.add_argument("--rate", type=float, default=3.0, help="playback factor (3: the 10 fps DAWN bag at 30 fps)")
    parser.add_argument("--duration", type=float, default=20.0, help="s of bag time per run (20)")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each configuration, alternated (2)")
    parser.add_argument("--model", default="yolo11n")
    parser.add_argument("--with", dest="enable", default="",
                        help="optional nodes to add to the full graph, e.g. overlay_node,foxglove_bridge")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for the full graph's nodes, e.g. experience_node:sed_path:=...")
    parser.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results/benchmark_isolation"))
    args = parser.parse_args(argv)
    if not pathlib.Path(args.bag, "metadata.yaml").is_file():
        print(f"benchmark_isolation: {args.bag} is not a rosbag2 (make_bag writes one)", file=sys.stderr)
        return 2
    runs = {"alone": [], "full": []}
    for repeat in range(args.repeats):
        full_graph = FULL_GRAPH + tuple(n for n in args.enable.split(",") if n)
        for name, only in (("alone", SAFETY_ALONE), ("full", full_graph)):
            print(f"benchmark_isolation: run {repeat + 1}/{args.repeats}, {name}: {', '.join(only)}", flush=True)
            result = node_in_graph(args.bag, args.rate, args.duration, args.model, only, args.param,
                                   args.results / "logs" / f"{name}{repeat}", core_split_nodes=True)
            if result["exit_code"] != 0 or not result["frames_out"]:
                print(f"benchmark_isolation: the {name} run failed (exit {result['exit_code']}); see "
                      f"{args.results / 'logs'}", file=sys.stderr)
                return 1
            runs[name].append(result)
    alone, full = pooled(runs["alone"]), pooled(runs["full"])
    ratios = {"throughput": full["throughput_fps"] / alone["throughput_fps"],
              "p50": full["p50_ms"] / alone["p50_ms"], "p95": full["p95_ms"] / alone["p95_ms"]}
    met = {"throughput": ratios["throughput"] >= GOALS["throughput"], "p50": ratios["p50"] <= GOALS["p50"],
           "p95": ratios["p95"] <= GOALS["p95"]}
    print(f"\nSafety stream isolation at saturation ({args.rate:g} x the bag rate, {args.duration:g} s x "
          f"{args.repeats} runs each, core split as cadenet_launch)")
    print(f"  {'':<26}{'throughput':>12}{'p50':>10}{'p95':>10}")
    for label, row in (("safety + tracker", alone), ("full graph", full)):
        print(f"  {label:<26}{row['throughput_fps']:>8.1f} fps{row['p50_ms']:>7.1f} ms{row['p95_ms']:>7.1f} ms")
    print(f"  {'full / alone':<26}{ratios['throughput']:>12.3f}{ratios['p50']:>10.3f}{ratios['p95']:>10.3f}")
    print(f"  {'goal':<26}{'>= 0.95':>12}{'<= 1.10':>10}{'<= 1.25':>10}")
    print(f"  {'met':<26}{str(met['throughput']):>12}{str(met['p50']):>10}{str(met['p95']):>10}")
    args.results.mkdir(parents=True, exist_ok=True)
    report = {"rate": args.rate, "duration_s": args.duration, "repeats": args.repeats, "alone": alone, "full": full,
              "ratios": ratios, "goals": GOALS, "met": met,
              "runs": {k: [{key: value for key, value in r.items() if key != "all_ms"} for r in v]
                       for k, v in runs.items()}}
    (args.results / "isolation.json").write_text(json.dumps(report, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4))
    for name, label in (("alone", "safety + tracker"), ("full", "full graph")):
        axis.hist(np.concatenate([r["all_ms"] for r in runs[name]]), bins=50, alpha=0.55,
                  label=f"{label}: {pooled(runs[name])['throughput_fps']:.1f} fps")
    axis.set_xlabel("safety latency, frame arrival to publish (ms)")
    axis.set_ylabel("frames")
    axis.set_title("safety stream at saturation: alone vs the full graph")
    axis.legend()
    figure.tight_layout()
    figure.savefig(args.results / "isolation.png", dpi=120)
    plt.close(figure)
    print(f"  written: {args.results / 'isolation.json'}, {args.results / 'isolation.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
