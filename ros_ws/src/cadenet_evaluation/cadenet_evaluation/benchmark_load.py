"""
benchmark_load: the safety stream and the background streams' restarts beside other programs.

    benchmark_load --bag data/dawn_bag                    # `make load`
    benchmark_load --bag data/dawn_bag --repeats 3 --duration 30 --compare-normal

A car's computer is never idle. Two measurements, each against its quiet twin in the same run:
  1. saturation: safety + tracker + bag player at ``--rate`` x the bag's rate (3: DAWN at 30 fps), the
     launcher's core split and scheduling (graph.yaml: the safety node and tracker under SCHED_RR where
     permitted), alternately quiet and beside one busy process per core at ``--nice`` (0: any other program),
     ``--repeats`` times each; prints the safety stream's throughput and latency p50/p95 and the ratios
     loaded / quiet against the goal (throughput >= 0.90 where the real-time policy is allowed). With
     ``--compare-normal`` the same pair again under the normal scheduler (``cadenet_launch --no-realtime``),
     which shows what the policy buys.
  2. restart: the whole graph under ``cadenet_launch`` on the bag, beside one busy process per core at
     ``--restart-nice`` (19), with the quality and experience nodes killed (SIGKILL) ``--kills`` times;
     prints how long until the quality stream publishes again after each kill (goal <= 15 s).
Writes results/benchmark_load/{load.json,load.png}.
"""
from __future__ import annotations

import argparse
from contextlib import nullcontext
import json
import pathlib
import subprocess
import sys
import time

import numpy as np

from cadenet_evaluation.benchmark_isolation import pooled
from cadenet_evaluation.benchmark_safety import node_in_graph
from cadenet_evaluation.load import busy_load, launched_processes, respawn_delay, restarted_output

GOALS = {"throughput": 0.90, "restart_s": 15.0}
SAFETY_PATH = ("safety_node", "tracker_node")


def saturation_runs(args, realtime: bool) -> dict:
    """Alternate quiet and loaded runs of the safety path; return both pooled, with their ratios."""
    runs = {"quiet": [], "loaded": []}
    label = "real-time" if realtime else "normal scheduler"
    for repeat in range(args.repeats):
        for name in ("quiet", "loaded"):
            print(f"benchmark_load: {label}, run {repeat + 1}/{args.repeats}, {name}", flush=True)
            log_dir = args.results / "logs" / f"{'rt' if realtime else 'normal'}_{name}{repeat}"
            with busy_load(nice=args.nice) if name == "loaded" else nullcontext():
                result = node_in_graph(args.bag, args.rate, args.duration, args.model, SAFETY_PATH,
                                       log_dir=log_dir, core_split_nodes=True, realtime=realtime)
            if result["exit_code"] != 0 or not result["frames_out"]:
                raise RuntimeError(f"the {label} {name} run failed (exit {result['exit_code']}); see {log_dir}")
            runs[name].append(result)
    quiet, loaded = pooled(runs["quiet"]), pooled(runs["loaded"])
    all_ms = {name: np.concatenate([r["all_ms"] for r in results]).tolist() for name, results in runs.items()}
    return {"quiet": quiet, "loaded": loaded, "all_ms": all_ms,
            "ratios": {"throughput": loaded["throughput_fps"] / quiet["throughput_fps"],
                       "p50": loaded["p50_ms"] / quiet["p50_ms"], "p95": loaded["p95_ms"] / quiet["p95_ms"]}}


RESTART_GIVE_UP_S = 120.0


def restart_times(args) -> list[float | None]:
    """
    Kill quality and experience ``args.kills`` times under load; return the s to the restarted quality node's output.

    A kill after which the quality stream is not back within ``RESTART_GIVE_UP_S`` counts as None (and ends the
    series: the stream is down).
    """
    import rclpy

    from cadenet_bringup.probe import GraphProbe, ProbeSpinner
    from cadenet_common.ros import topics

    command = [sys.executable, "-m", "cadenet_bringup.launcher", "--bag", args.bag, "--rate", "1.0",
               "--log-dir", str(args.results / "logs" / "restart"), "-p", "bag_player:loop:=true",
               *[item for override in args.param for item in ("-p", override)]]
    rclpy.init(args=[])  # not sys.argv: its -p NODE:KEY:=VALUE would read as remap rules
    probe = GraphProbe("benchmark_load_probe")
    spinner = ProbeSpinner(probe)

    def quality_outputs() -> int:
        with probe.lock:
            return len(probe.arrivals[topics.QUALITY_DETECTIONS])

    def quality_restarted(before: int, earliest_restart: float) -> bool:
        with probe.lock:
            arrivals = list(probe.arrivals[topics.QUALITY_DETECTIONS])
        return restarted_output([a.frame_sequence for a in arrivals], before, [a.received for a in arrivals],
                                earliest_restart) is not None

    def wait_for(predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.05)
        return False

    times = []
    quality_respawn_delay = respawn_delay("quality_node")
    with busy_load(nice=args.restart_nice):
        launcher = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        try:
            if not wait_for(lambda: quality_outputs() >= 3, 180):
                raise RuntimeError("the quality stream never published; see the logs under "
                                   f"{args.results / 'logs' / 'restart'}")
            for kill in range(args.kills):
                time.sleep(args.settle)  # the background streams have loaded and settled
                before = quality_outputs()
                killed_at = time.monotonic()
                for executable in ("quality_node", "experience_node"):
                    for process in launched_processes(launcher.pid, executable):
                        process.kill()
                if not wait_for(lambda: quality_restarted(before, killed_at + quality_respawn_delay),
                                RESTART_GIVE_UP_S):
                    print(f"benchmark_load: kill {kill + 1}/{args.kills}: the quality stream was not back within "
                          f"{RESTART_GIVE_UP_S:.0f} s", flush=True)
                    times.append(None)
                    break
                times.append(time.monotonic() - killed_at)
                print(f"benchmark_load: kill {kill + 1}/{args.kills}: quality back after {times[-1]:.1f} s",
                      flush=True)
        finally:
            launcher.send_signal(2)
            try:
                launcher.wait(timeout=60)
            except subprocess.TimeoutExpired:
                launcher.kill()
            spinner.close()
            rclpy.try_shutdown()
    return times


def print_saturation(report: dict, args) -> None:
    print(f"\nSafety stream beside one busy process per core at nice {args.nice} ({args.rate:g} x the bag rate, "
          f"{args.duration:g} s x {args.repeats} runs each, core split and scheduling as cadenet_launch)")
    print(f"  {'':<34}{'throughput':>12}{'p50':>10}{'p95':>10}")
    for scheduler in ("realtime", "normal"):
        if scheduler not in report:
            continue
        part = report[scheduler]
        for name in ("quiet", "loaded"):
            row = part[name]
            print(f"  {scheduler + ', ' + name:<34}{row['throughput_fps']:>8.1f} fps{row['p50_ms']:>7.1f} ms"
                  f"{row['p95_ms']:>7.1f} ms")
        r = part["ratios"]
        print(f"  {scheduler + ', loaded / quiet':<34}{r['throughput']:>12.3f}{r['p50']:>10.3f}{r['p95']:>10.3f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="benchmark_load", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True)
    parser.add_argument("--rate", type=float, default=3.0, help="playback factor (3: the 10 fps DAWN bag at 30 fps)")
    parser.add_argument("--duration", type=float, default=20.0, help="s of bag time per saturation run (20)")
    parser.add_argument("--repeats", type=int, default=2, help="quiet / loaded pairs (2)")
    parser.add_argument("--nice", type=int, default=0, help="niceness of the busy processes of part 1 (0)")
    parser.add_argument("--compare-normal", action="store_true",
                        help="also run part 1 under the normal scheduler")
    parser.add_argument("--kills", type=int, default=3, help="restarts to time in part 2 (3; 0 skips it)")
    parser.add_argument("--restart-only", action="store_true", help="part 2 alone")
    parser.add_argument("--restart-nice", type=int, default=19, help="niceness of the busy processes of part 2")
    parser.add_argument("--settle", type=float, default=20.0, help="s between a restart and the next kill")
    parser.add_argument("--model", default="yolo11n")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for part 2's graph, e.g. experience_node:sed_path:=...")
    parser.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results/benchmark_load"))
    args = parser.parse_args(argv)
    if not pathlib.Path(args.bag, "metadata.yaml").is_file():
        print(f"benchmark_load: {args.bag} is not a rosbag2 (make_bag writes one)", file=sys.stderr)
        return 2
    report = {"rate": args.rate, "duration_s": args.duration, "repeats": args.repeats, "nice": args.nice,
              "goals": GOALS}
    met = {}
    if not args.restart_only:
        try:
            report["realtime"] = saturation_runs(args, realtime=True)
            if args.compare_normal:
                report["normal"] = saturation_runs(args, realtime=False)
        except RuntimeError as error:
            print(f"benchmark_load: {error}", file=sys.stderr)
            return 1
        print_saturation(report, args)
        met["throughput"] = report["realtime"]["ratios"]["throughput"] >= GOALS["throughput"]
        print(f"  {'goal (real-time)':<34}{'>= 0.90':>12}   met: {met['throughput']}", flush=True)
    try:
        report["restart_s"] = restart_times(args) if args.kills > 0 else []
    except RuntimeError as error:
        print(f"benchmark_load: {error}", file=sys.stderr)
        report["restart_s"] = [None]
    if report["restart_s"]:
        seen = [t for t in report["restart_s"] if t is not None]
        worst = max(seen) if len(seen) == len(report["restart_s"]) else float("inf")
        met["restart"] = worst <= GOALS["restart_s"]
        print(f"\nQuality back after SIGKILL of quality + experience, beside one busy process per core at nice "
              f"{args.restart_nice}: " + ", ".join("never" if t is None else f"{t:.1f}" for t in report["restart_s"])
              + f" s (worst {worst:.1f} s; goal <= {GOALS['restart_s']:.0f} s, met: {met['restart']})")
    report["met"] = met
    args.results.mkdir(parents=True, exist_ok=True)
    slim = {k: ({kk: vv for kk, vv in v.items() if kk != "all_ms"} if isinstance(v, dict) and "all_ms" in v else v)
            for k, v in report.items()}
    (args.results / "load.json").write_text(json.dumps(slim, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    restarts = report.get("restart_s") or []
    panels = (["latency"] if not args.restart_only else []) + (["restart"] if restarts else [])
    figure, axes = plt.subplots(1, max(len(panels), 1), figsize=(7 * max(len(panels), 1), 4), squeeze=False)
    for axis, panel in zip(axes[0], panels):
        if panel == "latency":
            for scheduler in ("realtime", "normal"):
                for name in ("quiet", "loaded"):
                    if scheduler in report:
                        values = report[scheduler]["all_ms"][name]
                        axis.hist(values, bins=50, alpha=0.5, histtype="stepfilled",
                                  label=f"{scheduler}, {name}: {report[scheduler][name]['throughput_fps']:.1f} fps")
            axis.set_xlabel("safety latency, frame arrival to publish (ms)")
            axis.set_ylabel("frames")
            axis.set_title(f"safety stream at saturation, quiet vs one busy process per core (nice {args.nice})")
            axis.legend()
        else:  # a kill that never came back is drawn at the give-up time, in red
            heights = [RESTART_GIVE_UP_S if t is None else t for t in restarts]
            axis.bar(range(1, len(heights) + 1), heights, color=["tab:red" if t is None else "tab:blue"
                                                                 for t in restarts])
            axis.axhline(GOALS["restart_s"], color="black", linestyle="--", label=f"goal {GOALS['restart_s']:.0f} s")
            axis.set_xlabel("kill of quality + experience")
            axis.set_ylabel("s until the restarted quality node's first output")
            axis.set_title(f"restarts beside one busy process per core (nice {args.restart_nice})")
            axis.legend()
    figure.tight_layout()
    figure.savefig(args.results / "load.png", dpi=120)
    plt.close(figure)
    print(f"  written: {args.results / 'load.json'}, {args.results / 'load.png'}")
    return 0 if all(met.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
