"""
evaluate_clips: the real graph at the camera's real rate on moving-camera clips of DAWN, scored from its topics.

    evaluate_clips                                   # what `make eval` runs: held-out half, 10 and 30 fps
    evaluate_clips --split even --rates 10 -p tracker_node:late_births:=false     # a choice, on the tuning half
    evaluate_clips --per-condition 40 --clip-seconds 2 --clip-zoom 1.5            # other clips, a quicker look

A car's camera never waits for the quality stream, and a drive is a video: an object the quality stream finds in
frame t is still there at t + 4. DAWN is stills, so each still becomes a short clip of a moving camera
(``make_bag --clip-seconds``, :mod:`cadenet_bag.moving_clips`: a crop that zooms in and drifts over the still,
resized back to its size, road shake, per-frame sensor noise; the ground truth moves with the crop; the scene
changes between clips). The command

1. builds one clip bag per rate (``make_bag DAWN <data>/clips/<split>_<rate>fps --split <split> --rate R
   --clip-seconds S ... --compressed``: JPEG frames, as most cameras and recordings deliver them; 1 s of clip is 10
   frames at 10 fps and 30 at 30 fps, the same motion);
2. seeds the scene database from the tuning (even) half only, as ``evaluate_graph`` does;
3. runs the real nodes as processes with their own parameter files and the shipped priorities, the player
   **unpaced** at the bag's rate, and beside the graph's tracker a second tracker node on the same inputs with
   ``late_fusion:=ignore`` (the tracker ignoring the quality stream: what the late stream adds to the tracks);
4. records every output topic and scores, per condition and in all, ``safety`` (the safety topic at conf 0.25),
   ``fused`` (the quality topic's array of a frame where it came, else that frame's safety array), ``tracks``
   (/cadenet/tracks) and ``tracks_ignoring_quality``; with the quality stream's coverage (frames it answered)
   and lag (p50 / p95 of its processing time), per condition too;
5. writes ``results/<run>/``: report.md, metrics.json and gains.png, and prints the issue's goals for the first
   rate (held-out half: tracks recall and precision against safety, every condition's tracks F1, coverage and the
   fused recall gain).

Every choice is made with ``--split even``; the odd half (the default) is only scored.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np

from cadenet_evaluation.dawn import streams

IGNORING = "ignoring_quality"
# Issue 17's goals on held-out clips at 10 fps, unpaced, the shipped defaults.
GOALS = {
    "tracks_recall_gain": (0.05, "tracks recall - safety recall"),
    "tracks_precision_change": (-0.01, "tracks precision - safety precision"),
    "worst_condition_tracks_f1_gain": (0.02, "every condition's tracks F1 - safety F1 (the smallest)"),
    "quality_coverage": (0.50, "frames the quality stream answered"),
    "fused_recall_gain": (0.05, "fused-else-safety recall - safety recall"),
}


def write_recording(path: pathlib.Path, frames: list, events: list, tables: dict, params: list) -> None:
    """
    Keep a run's recording (``--save-events``), read back with :func:`read_recording`.

    Its clips, the tracker's inputs in their order (``evaluate_graph.Recording.events``), its scores and the node
    parameters it was given: what tracker_replay, detector_noise and benchmark_tracker clips replay.
    """
    import pickle

    with open(path, "wb") as handle:
        pickle.dump({"frames": frames, "events": events, "tables": tables, "params": params}, handle)


def read_recording(path) -> dict:
    """Return a recording :func:`write_recording` kept: ``frames``, ``events``, ``tables``, ``params``."""
    import pickle

    with open(path, "rb") as handle:
        return pickle.load(handle)  # noqa: S301 (a file this project's evaluate_clips wrote)


def build_clip_bag(dawn: pathlib.Path, bag: pathlib.Path, split: str, rate: float, args) -> None:
    """make_bag with the clip options (skipped when the bag is up to date)."""
    from cadenet_bag.make_bag import main as make_bag

    argv = [str(dawn), str(bag), "--split", split, "--rate", f"{rate:g}", "--clip-seconds", f"{args.clip_seconds:g}",
            "--clip-zoom", f"{args.clip_zoom:g}", "--clip-pan", f"{args.clip_pan:g}", "--clip-shake",
            f"{args.clip_shake:g}", "--clip-noise", f"{args.clip_noise:g}", "--seed", str(args.seed), "--compressed",
            "--jpeg-quality", str(args.jpeg_quality), "--skip-existing"]
    if args.per_condition:
        argv += ["--per-condition", str(args.per_condition)]
    if make_bag(argv) != 0:
        raise RuntimeError(f"make_bag {' '.join(argv)} failed")


def clip_outputs(recording, frames) -> dict:
    """Per frame: safety, fused (else safety), tracks, and the tracks of the tracker ignoring the quality stream."""
    from cadenet_common.detections import Detections
    from cadenet_evaluation.evaluate_graph import stream_outputs

    outputs = stream_outputs(recording, frames)
    empty = Detections.empty()
    ignoring = recording.extra_tracks.get(IGNORING, {})
    outputs["tracks_ignoring_quality"] = [ignoring.get(f.stamp, empty) for f in frames]
    return outputs


def coverage_by_condition(recording, frames) -> dict:
    """Share of each condition's frames the quality stream answered, and its lag there (p50 ms)."""
    out = {}
    for condition in [c for c in streams.CONDITION_ORDER if any(f.condition == c for f in frames)] + ["all"]:
        chosen = [f for f in frames if condition in ("all", f.condition)]
        lags = [recording.quality_latency[f.stamp] for f in chosen if f.stamp in recording.quality_latency]
        out[condition] = {"frames": len(chosen), "answered": len(lags),
                          "coverage": len(lags) / max(1, len(chosen)),
                          "lag_p50_ms": float(np.median(lags) * 1e3) if lags else None}
    return out


def goal_check(tables: dict, coverage: float) -> dict:
    safety, tracks, fused = tables["safety"], tables["tracks"], tables["fused"]
    present = [c for c in streams.CONDITION_ORDER if c in safety]
    values = {"tracks_recall_gain": tracks["all"]["recall"] - safety["all"]["recall"],
              "tracks_precision_change": tracks["all"]["precision"] - safety["all"]["precision"],
              "worst_condition_tracks_f1_gain": min(tracks[c]["f1"] - safety[c]["f1"] for c in present),
              "quality_coverage": coverage,
              "fused_recall_gain": fused["all"]["recall"] - safety["all"]["recall"]}
    return {name: {"value": float(value), "target": GOALS[name][0], "what": GOALS[name][1],
                   "met": bool(value >= GOALS[name][0])} for name, value in values.items()}


def _cell(row: dict) -> str:
    return f"{row['precision']:.3f} / {row['recall']:.3f} / {row['f1']:.3f}"


def report_lines(metrics: dict) -> list[str]:
    lines = [f"# Moving clips of DAWN's {metrics['split']} half at the camera's rate (unpaced)", "",
             f"`{metrics['command']}`", "",
             f"Clips: {json.dumps(metrics['clip'])}; {metrics['stills']} stills; scene database from the even half. "
             f"Load average at the end {metrics['load_average'][0]:.1f} on {metrics['cpu_count']} cores.", ""]
    for label, run in metrics["runs"].items():
        tables, cover = run["tables"], run["coverage"]
        lines += [f"## {label}: {run['frames']} frames, quality stream answered {cover['all']['coverage']:.0%} "
                  f"(lag p50 {run['speed']['latency_p50_ms'] or float('nan'):.0f} ms, p95 "
                  f"{run['speed']['latency_p95_ms'] or float('nan'):.0f} ms); safety answered "
                  f"{run['speed']['safety_arrays']} frames", "",
                  "Where the quality stream's time goes (p50 ms per stage of the frames it answered): "
                  + ", ".join(f"{k} {v:.0f}" for k, v in run["speed"]["stage_p50_ms"].items()), "",
                  "| condition | frames | quality coverage | safety P / R / F1 | fused P / R / F1 | tracks P / R / F1 "
                  "| tracks ignoring quality P / R / F1 | tracks ΔR | tracks ΔF1 |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for c in [c for c in streams.CONDITION_ORDER if c in tables["safety"]] + ["all"]:
            s, t = tables["safety"][c], tables["tracks"][c]
            lines.append(f"| {c} | {cover[c]['frames']} | {cover[c]['coverage']:.0%} | {_cell(s)} | "
                         f"{_cell(tables['fused'][c])} | {_cell(t)} | {_cell(tables['tracks_ignoring_quality'][c])} | "
                         f"{t['recall'] - s['recall']:+.4f} | {t['f1'] - s['f1']:+.4f} |")
        lines += ["", "| goal | value | target | met |", "|---|---|---|---|"]
        for name, goal in run["goals"].items():
            lines.append(f"| {goal['what']} | {goal['value']:+.4f} | >= {goal['target']:+.2f} | "
                         f"{'yes' if goal['met'] else '**no**'} |")
        lines.append("")
    return lines


def plot_gains(output: pathlib.Path, metrics: dict) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = metrics["runs"]
    fig, axes = plt.subplots(1, len(runs), figsize=(6 * len(runs), 4), squeeze=False)
    for ax, (label, run) in zip(axes[0], runs.items()):
        tables = run["tables"]
        conditions = [c for c in streams.CONDITION_ORDER if c in tables["safety"]] + ["all"]
        x = np.arange(len(conditions))
        for k, name in enumerate(("fused", "tracks", "tracks_ignoring_quality")):
            gains = [tables[name][c]["recall"] - tables["safety"][c]["recall"] for c in conditions]
            ax.bar(x + (k - 1) * 0.27, gains, 0.27, label=name)
        ax.axhline(0.05, color="k", lw=0.8, ls="--")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xticks(x, conditions)
        ax.set_title(f"{label}: recall gain over the safety topic")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = output / "gains.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    from cadenet_bag.moving_clips import ClipMotion

    defaults = ClipMotion()
    parser = argparse.ArgumentParser(prog="evaluate_clips", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--data", type=pathlib.Path, default=pathlib.Path("data"))
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results"))
    parser.add_argument("--run", default="", help="results go to <output>/<run> (default clip_eval_<split>)")
    parser.add_argument("--split", choices=("odd", "even"), default="odd",
                        help="odd: the held-out half (scored); even: the tuning half (choices are made there)")
    parser.add_argument("--rates", default="10,30", help="camera rates in fps, comma-separated (10,30)")
    parser.add_argument("--per-condition", type=int, default=0,
                        help="the first N stills of each condition, before the split (0 = all)")
    parser.add_argument("--clip-seconds", type=float, default=defaults.seconds)
    parser.add_argument("--clip-zoom", type=float, default=defaults.zoom)
    parser.add_argument("--clip-pan", type=float, default=defaults.pan)
    parser.add_argument("--clip-shake", type=float, default=defaults.shake)
    parser.add_argument("--clip-noise", type=float, default=defaults.noise)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jpeg-quality", type=int, default=95)
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="a parameter of a node of the graph (the ignoring tracker takes tracker_node's too)")
    parser.add_argument("--save-events", action="store_true",
                        help="keep the tracker's inputs of each run in their order of arrival (events_<rate>fps.pkl), "
                             "for choosing tracker settings offline with tracker_replay")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from cadenet_training.dawn_embeddings import dawn_root

    dawn = dawn_root(args.dawn, "evaluate_clips")
    if dawn is None:
        return 2
    try:
        rates = [float(r) for r in args.rates.split(",") if r.strip()]
        if not rates or min(rates) <= 0:
            raise ValueError
    except ValueError:
        print(f"evaluate_clips: --rates must be positive numbers, got {args.rates!r}", file=sys.stderr)
        return 2
    bad = [p for p in args.param if ":=" not in p or ":" not in p.split(":=", 1)[0]]
    if bad:
        print(f"evaluate_clips: -p takes NODE:KEY:=VALUE, got {bad}", file=sys.stderr)
        return 2
    from cadenet_evaluation.evaluate_graph import latency_summary, read_frames, run_graph_once, seed_database

    start = time.perf_counter()
    output = args.output / (args.run or f"clip_eval_{args.split}")
    output.mkdir(parents=True, exist_ok=True)
    sed = args.data / "sed_even.sqlite3"
    suffix = f"_pc{args.per_condition}" if args.per_condition else ""
    bags = {rate: args.data / "clips" / f"{args.split}_{rate:g}fps{suffix}" for rate in rates}
    try:
        for rate, bag in bags.items():
            build_clip_bag(dawn, bag, args.split, rate, args)
        seeding = seed_database(dawn, sed, "even", 0)
    except RuntimeError as error:
        print(f"evaluate_clips: {error}", file=sys.stderr)
        return 2
    print(seeding)
    # the ignoring tracker takes tracker_node's parameters too: the one difference is the late stream
    tracker_params = [p.split(":", 1)[1] for p in args.param if p.split(":", 1)[0] == "tracker_node"]
    metrics = {"command": " ".join(["evaluate_clips", *(argv if argv is not None else sys.argv[1:])]),
               "split": args.split, "dawn": str(dawn), "sed": str(sed), "params": args.param,
               "clip": {"seconds": args.clip_seconds, "zoom": args.clip_zoom, "pan": args.clip_pan,
                        "shake": args.clip_shake, "noise": args.clip_noise, "seed": args.seed,
                        "jpeg_quality": args.jpeg_quality},
               "cpu_count": os.cpu_count(), "runs": {}}
    exit_codes = []
    for rate, bag in bags.items():
        frames = read_frames(bag)
        metrics["stills"] = len({f.name.split("#")[0] for f in frames})
        label = f"{rate:g} fps"
        recording = run_graph_once(label, {}, bag, sed, False, args.domain_id, output / "logs" / f"{rate:g}fps",
                                   30.0, len(frames), node_overrides=args.param,
                                   extra_tracker_nodes={IGNORING: ["late_fusion:=ignore", *tracker_params]},
                                   record_events=args.save_events)
        exit_codes.append(recording.exit_code)
        tables = streams.score_streams(clip_outputs(recording, frames), [f.ground_truth for f in frames],
                                       [f.condition for f in frames])
        coverage = coverage_by_condition(recording, frames)
        if args.save_events:
            write_recording(output / f"events_{rate:g}fps.pkl", frames, recording.events, tables, args.param)
        metrics["runs"][label] = {"rate": rate, "bag": str(bag), "frames": len(frames), "tables": tables,
                                  "coverage": coverage, "speed": latency_summary(recording, frames),
                                  "goals": goal_check(tables, coverage["all"]["coverage"]),
                                  "tracker_diagnostics": {k: v for k, v in recording.diagnostics.items()
                                                          if "tracker_node" in k}}
        print(f"evaluate_clips: {label}: {len(recording.safety)} safety, {len(recording.fused)} quality, "
              f"{len(recording.tracks)} + {len(recording.extra_tracks.get(IGNORING, {}))} track arrays of "
              f"{len(frames)} frames in {recording.wall_s:.0f} s (exit {recording.exit_code})")
    metrics["load_average"] = os.getloadavg()
    metrics["wall_s"] = time.perf_counter() - start
    (output / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    lines = report_lines(metrics)
    figure = plot_gains(output, metrics)
    (output / "report.md").write_text("\n".join(lines + [f"![recall gains]({figure.name})", ""]))
    print("\n".join(lines))
    print(f"wrote {output / 'report.md'}, {output / 'metrics.json'} and {figure} ({metrics['wall_s'] / 60:.0f} min)")
    return 0 if all(code == 0 for code in exit_codes) else 1


if __name__ == "__main__":
    sys.exit(main())
