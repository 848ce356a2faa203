"""
tracker_replay: the tracker re-run offline on the inputs a graph run gave it, for choosing its settings.

    evaluate_clips --split even --rates 10 --save-events      # a graph run that keeps the tracker's inputs
    tracker_replay results/clip_eval_even/events_10fps.pkl --set report_min_hits=1,2,3 --set late_births=true,false

A graph run at the camera's rate is minutes; the tracker's share of it is milliseconds. So the choice of tracker
settings replays what the tracker node received in one recorded run (safety detections, their low-score candidates,
the camera motion, the quality arrays, in their order of arrival: ``evaluate_graph.Recording.events``) through
``TemporalTracker`` as ``tracker_node`` drives it (an update per safety frame, once its camera motion is there,
with that frame's candidates; quality arrays buffered as they arrive), for every combination of the values
given, and scores the reported tracks against the ground truth per condition. Made on clips of the even half; the
chosen values become the node's defaults, and the held-out numbers come from the graph itself (``evaluate_clips``).
"""
from __future__ import annotations

import argparse
import itertools
import json
import pathlib
import sys

import numpy as np

from cadenet_evaluation.dawn import streams
from cadenet_evaluation.evaluate_clips import read_recording


def replay(events: list, config, ids: dict | None = None) -> dict:
    """
    Return ``{stamp ns: reported tracks as Detections}`` of a TemporalTracker fed ``events`` as the node feeds it.

    ``ids``, when given, is filled with each stamp's track ids (the rows of its Detections).
    """
    from cadenet_common.detections import Detections
    from cadenet_tracker.tracker import TemporalTracker
    from cadenet_tracker.input_sync import MotionSync

    tracker = TemporalTracker(config)
    sync = MotionSync()  # the node's own pairing of each safety array with its frame's motion
    candidates: dict = {}
    sizes: dict = {}  # the safety arrays' frame sizes (runs recorded before they were kept: none)
    out = {}

    def update(pairs):
        for (stamp, detections), motion in pairs:
            affine, scene_change = None, False
            if motion is not None:
                affine, scene_change, previous = motion
                if affine is not None and (tracker.stamp is None or abs(previous * 1e-9 - tracker.stamp) > 1e-6):
                    affine = None  # relative to a frame the tracker did not see (as the node's motion_mismatch)
            tracks = tracker.update(stamp * 1e-9, detections, affine, scene_change, candidates.pop(stamp, None),
                                    sizes.pop(stamp, None))
            out[stamp] = Detections(tracks.boxes.astype(np.float32), tracks.confidences.astype(np.float32),
                                    tracks.class_ids.astype(np.int32))
            if ids is not None:
                ids[stamp] = tracks.ids.astype(np.int64)

    for kind, stamp, value in events:
        if kind == "quality":
            tracker.add_late(stamp * 1e-9, value)
        elif kind == "candidates":
            candidates[stamp] = value
        elif kind == "frame_size":
            sizes[stamp] = value
        elif kind == "motion":
            update(sync.motion(stamp, value))
        elif kind == "safety":  # a recorded run's motion always came: wait for it however late
            update(sync.safety(stamp, (stamp, value), 0.0, float("inf"), True))
    update(sync.expired(float("inf")))
    return out


def score(tracks: dict, frames: list) -> dict:
    from cadenet_common.detections import Detections

    detections = [tracks.get(f.stamp, Detections.empty()) for f in frames]
    return streams.score_streams({"tracks": detections}, [f.ground_truth for f in frames],
                                 [f.condition for f in frames])["tracks"]


def typed(text: str):
    """Return a parameter value as given on a command line: true/false, an int, a float, else the string."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_sets(items: list[str]) -> dict:
    """``key=v1,v2`` -> {key: [typed values]}."""
    grid = {}
    for item in items:
        key, _, values = item.partition("=")
        if not key or not values:
            raise ValueError(f"--set takes KEY=V1,V2,..., got {item!r}")
        grid[key.strip()] = [typed(v.strip()) for v in values.split(",")]
    return grid


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tracker_replay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("events", type=pathlib.Path, help="events_<rate>.pkl of evaluate_clips --save-events")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2",
                        help="tracker parameters to try (every combination); the node's defaults otherwise")
    parser.add_argument("--output", type=pathlib.Path, default=None, help="JSON of every combination's table")
    parser.add_argument("--max-precision-loss", type=float, default=0.005,
                        help="the choice: the highest tracks recall among the combinations whose precision is at most "
                             "this below the safety stream's (0.005: half of issue 17's bar of 0.01, a margin for the "
                             "held-out half)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from cadenet_tracker.node_parameters import PARAMETERS, tracker_config

    try:
        grid = parse_sets(args.set)
    except ValueError as error:
        print(f"tracker_replay: {error}", file=sys.stderr)
        return 2
    saved = read_recording(args.events)
    frames, events = saved["frames"], saved["events"]
    base = {spec.name: spec.default for spec in PARAMETERS}
    for param in saved.get("params", []):  # the recorded run's own tracker settings are the base
        node, _, rest = param.partition(":")
        if node == "tracker_node":
            key, _, value = rest.partition(":=")
            base[key] = typed(value)
    for name in ("safety", "tracks"):
        a = saved["tables"][name]["all"]
        print(f"recorded {name}: P {a['precision']:.4f} R {a['recall']:.4f} F1 {a['f1']:.4f}")
    rows = []
    for combination in itertools.product(*grid.values()) if grid else [()]:
        values = dict(zip(grid, combination))
        try:
            config = tracker_config({**base, **values})
        except (TypeError, ValueError) as error:
            print(f"tracker_replay: {values}: {error}", file=sys.stderr)
            return 2
        table = score(replay(events, config), frames)
        rows.append({"values": values, "table": table})
        a = table["all"]
        worst = min(table[c]["f1"] for c in streams.CONDITION_ORDER if c in table)
        print(f"{json.dumps(values)}: P {a['precision']:.4f} R {a['recall']:.4f} F1 {a['f1']:.4f} "
              f"worst condition F1 {worst:.4f}", flush=True)
    safety = saved["tables"]["safety"]
    floor = safety["all"]["precision"] - args.max_precision_loss
    allowed = [r for r in rows if r["table"]["all"]["precision"] >= floor]
    best = max(allowed, key=lambda r: r["table"]["all"]["recall"], default=None)
    if best is None:
        print(f"no combination keeps precision within {args.max_precision_loss} of the safety stream's")
    else:
        t = best["table"]
        gains = ", ".join(f"{c} {t[c]['f1'] - safety[c]['f1']:+.4f}" for c in streams.CONDITION_ORDER if c in t)
        print(f"choice {json.dumps(best['values'])}: recall {t['all']['recall'] - safety['all']['recall']:+.4f}, "
              f"precision {t['all']['precision'] - safety['all']['precision']:+.4f} against safety; F1 per condition "
              f"{gains}")
    if args.output:
        args.output.write_text(json.dumps({"events": str(args.events), "rows": rows, "choice": best}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
