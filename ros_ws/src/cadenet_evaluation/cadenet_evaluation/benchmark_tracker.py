"""
benchmark_tracker: the KTT measured on MOT ground truth, on a two-stream MOT17 set-up, and for speed.

Subcommands (``all`` runs mot15, mot17 and speed in turn):

``mot15``    SORT's own Faster R-CNN detections of TUD-Campus and TUD-Stadtmitte (``$CADENET_SHARED/mot/
             MOT15/<seq>/det/det.txt``) at 25 fps stamps, scored with motmetrics (IoU >= 0.5) per sequence
             and combined, for the tuned (the node's default), mot15, paper and SORT-equivalent presets.
``mot17``    A two-stream input built from MOT17 ground truth (see :func:`perturb`): a safety stream with missed
             boxes, jitter and false positives, and a higher-recall quality detector whose boxes are fused with
             the safety boxes of the same frame *the way quality_node does* (:func:`node_fusion`: the node's
             fusion and its default parameters, each box labelled STREAM_SAFETY / STREAM_QUALITY / STREAM_FUSED),
             published k frames late and stamped with the source frame. The camera motion is the one the ground
             truth implies (:func:`ground_truth_motion`) on moving-camera sequences, none on static ones
             (``--camera-motion``). Per sequence and combined: MOTA/IDF1 of ignoring the late stream, of the same
             stream on time, and of each late method for k = 1..6, with and without camera-motion
             compensation; the issue's bar per sequence; a PNG of the curves and a JSON of every number under
             ``results/benchmark_tracker/``.
``diagnose`` Where the late stream's false positives come from, per sequence (default MOT17-05 and MOT17-09):
             reported boxes by whether the track was updated this frame or coasting, by what the quality stream
             said of it, in the death grace or not; and the late method with each of its mechanisms switched off.
``speed``    Tracker updates per second with 20 live tracks, pinned to one CPU core, in the configuration the
             node runs (default late method, the node's fused quality array 4 frames late, camera motion given)
             and in simpler ones; the verdict is the node's configuration.
"""
from __future__ import annotations

import argparse
from collections import Counter
import configparser
from dataclasses import asdict, dataclass, replace
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

from cadenet_common.detections import Detections, iou_matrix, STREAM_QUALITY
from cadenet_evaluation.peer_comparison import peer_verdict, peers_available, print_peer_verdict, score_peers
from cadenet_evaluation.peer_trackers import PEERS, time_peers
from cadenet_evaluation.results import write_json_and_figure
from cadenet_evaluation.tracker_replay import parse_sets
from cadenet_tracker.config import make_config, PRESETS, TrackerConfig
from cadenet_tracker.tracker import TemporalTracker

MOT15_SEQUENCES = ("TUD-Campus", "TUD-Stadtmitte")
MOT15_FPS = 25.0  # both TUD sequences (MOTChallenge seqinfo)
MOT17_SEQUENCES = ("MOT17-02", "MOT17-04", "MOT17-05", "MOT17-09")
# Camera of the MOT17 training sequences (MOTChallenge, Milan et al. 2016, Table 1). A sequence not listed is
# taken as moving (a car's camera always moves): it gets the camera motion its ground truth implies.
MOT17_CAMERA = {"MOT17-02": "static", "MOT17-04": "static", "MOT17-05": "moving", "MOT17-09": "static",
                "MOT17-10": "moving", "MOT17-11": "moving", "MOT17-13": "moving"}
DIAGNOSE_SEQUENCES = ("MOT17-05", "MOT17-09")
METRICS = ("mota", "idf1", "num_switches", "num_false_positives", "num_misses", "recall", "precision")
METRIC_NAMES = {"mota": "MOTA", "idf1": "IDF1", "num_switches": "IDsw", "num_false_positives": "FP",
                "num_misses": "FN", "recall": "recall", "precision": "precision"}
PUBLISHED = {  # SORT's README / paper with these very detections (MOT devkit)
    "SORT, TUD-Campus (published)": {"mota": 0.627, "num_switches": 6, "num_false_positives": 15,
                                     "num_misses": 113, "recall": 0.685, "precision": 0.943},
    "SORT defaults, both (published)": {"mota": 0.696, "idf1": 0.705, "num_switches": 16},
}
GOAL_MOT15 = {"mota": 0.74, "idf1": 0.78, "num_switches": 8}
GOAL_KEPT_GAIN = 0.7  # at k = 4 the default late method keeps this share of the on-time IDF1 gain
GOAL_K = 4
# Whether the presets' parameters were chosen on the TUD pair (then its numbers are not held out)
HELD_OUT_MOT15 = "not held out: the tuned preset's association parameters were chosen on these two sequences"
GOAL_PEER_IDF1_MARGIN = 0.02  # MOT17, on time: the KTT's IDF1 at least this above the best peer's
GOAL_SPEED = 1000.0  # updates/s with 20 live tracks
ALL = "all sequences"  # the aggregate row (motmetrics' OVERALL over the sequences)


def shared_root() -> Path:
    env = os.environ.get("CADENET_SHARED")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[4] / ".." / "shared"


def import_motmetrics():
    """
    Import motmetrics 1.4.0, which calls ``np.asfarray``, removed in numpy 2.

    ``np.asfarray`` is restored first (same meaning: asarray with a float dtype) rather than
    downgrading numpy.
    """
    if not hasattr(np, "asfarray"):
        np.asfarray = lambda a, dtype=float: np.asarray(a, dtype=dtype)
    import motmetrics
    return motmetrics


# --------------------------------------------------------------------------- MOT files

@dataclass
class Sequence:
    name: str
    fps: float
    frames: int
    width: int
    height: int
    ground_truth: dict  # frame -> (ids (N,), xyxy boxes (N, 4), visibility (N,))
    detections: dict | None = None  # frame -> Detections
    camera: str = "static"  # "static" or "moving" (MOT17_CAMERA)


def read_mot_rows(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", ndmin=2)


def xywh_to_xyxy(boxes: np.ndarray) -> np.ndarray:
    out = np.array(boxes, np.float64, copy=True)
    out[:, 2:4] += out[:, 0:2]
    return out


def group_by_frame(frames: np.ndarray, *columns: np.ndarray) -> dict:
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    starts = np.flatnonzero(np.r_[True, np.diff(frames) != 0])
    ends = np.r_[starts[1:], len(frames)]
    return {int(frames[s]): tuple(c[order][s:e] for c in columns) for s, e in zip(starts, ends)}


def load_mot_detections(path: Path) -> dict:
    """MOT det.txt (frame, -1, left, top, width, height, score, ...) -> frame -> Detections (person)."""
    rows = read_mot_rows(path)
    grouped = group_by_frame(rows[:, 0].astype(int), xywh_to_xyxy(rows[:, 2:6]), rows[:, 6])
    return {f: Detections(boxes=b, scores=s, class_ids=np.zeros(len(b), np.int32)) for f, (b, s) in grouped.items()}


def load_mot15(root: Path, name: str) -> Sequence | None:
    folder = root / "MOT15" / name
    gt_path, det_path = folder / "gt" / "gt.txt", folder / "det" / "det.txt"
    if not gt_path.is_file() or not det_path.is_file():
        return None
    gt = read_mot_rows(gt_path)
    ground_truth = group_by_frame(gt[:, 0].astype(int), gt[:, 1].astype(int), xywh_to_xyxy(gt[:, 2:6]),
                                  np.ones(len(gt)))
    detections = load_mot_detections(det_path)
    frames = int(max(max(ground_truth), max(detections)))
    return Sequence(name, MOT15_FPS, frames, 0, 0, ground_truth, detections)


def load_mot17(root: Path, name: str) -> Sequence | None:
    """MOT17 GT (frame, id, left, top, w, h, consider, class, visibility): consider = 1, class = 1 only."""
    folder = root / "MOT17" / name
    gt_path, info_path = folder / "gt" / "gt.txt", folder / "seqinfo.ini"
    if not gt_path.is_file() or not info_path.is_file():
        return None
    info = configparser.ConfigParser()
    info.read(info_path)
    seq = info["Sequence"]
    gt = read_mot_rows(gt_path)
    gt = gt[(gt[:, 6] == 1) & (gt[:, 7] == 1)]
    ground_truth = group_by_frame(gt[:, 0].astype(int), gt[:, 1].astype(int), xywh_to_xyxy(gt[:, 2:6]),
                                  np.clip(gt[:, 8], 0.0, 1.0))
    return Sequence(name, float(seq["frameRate"]), int(seq["seqLength"]), int(seq["imWidth"]),
                    int(seq["imHeight"]), ground_truth, camera=MOT17_CAMERA.get(name, "moving"))


def load_sequences(root: Path, names: list, loader, needs: str) -> list:
    """Return the sequences that load, saying which are skipped and why (missing files)."""
    sequences = []
    for name in names:
        sequence = loader(root, name)
        if sequence is None:
            print(f"[{loader.__name__[5:]}] skip {name}: needs {needs} under {root}")
        else:
            sequences.append(sequence)
    return sequences


# --------------------------------------------------------------------------- running and scoring

def ground_truth_motion(sequence: Sequence, min_objects: int = 2, threshold: float = 0.02) -> dict:
    """
    Return the camera motion the ground truth implies: frame f -> 2x3 affine from frame f - 1 to f.

    The boxes of the identities present in both frames move with the camera and by themselves; the camera's
    share is the 4-degree-of-freedom similarity (rotation, scale, translation) that most of their corners
    follow (RANSAC at ``threshold`` of the median box height, ``cv2.estimateAffinePartial2D``), what a
    camera-motion estimator would see if the people were the background. Pedestrians walking the same way
    pass for camera motion, so static cameras (MOT17_CAMERA) get none. Frames with fewer than ``min_objects``
    common identities get none either.
    """
    import cv2

    out = {}
    for frame in range(2, sequence.frames + 1):
        before, after = sequence.ground_truth.get(frame - 1), sequence.ground_truth.get(frame)
        if before is None or after is None:
            continue
        _, i, j = np.intersect1d(before[0], after[0], return_indices=True)
        if len(i) < min_objects:
            continue
        a, b = before[1][i], after[1][j]
        points_a = np.r_[a[:, :2], a[:, 2:]].astype(np.float32)
        points_b = np.r_[b[:, :2], b[:, 2:]].astype(np.float32)
        height = float(np.median(b[:, 3] - b[:, 1]))
        affine, _ = cv2.estimateAffinePartial2D(points_a, points_b, method=cv2.RANSAC,
                                                ransacReprojThreshold=max(1.0, threshold * height))
        if affine is not None:
            out[frame] = affine
    return out


def run_tracker(sequence: Sequence, config: TrackerConfig, safety: dict, quality: dict | None = None,
                delay: int = 0, motion: dict | None = None, hook=None) -> dict:
    """
    Return the reported tracks per frame (frame -> (ids, xyxy boxes)).

    Frame f is stamped (f - 1) / fps; the quality detections of frame f are handed to the tracker just before the safety
    update of frame f + delay; ``motion`` (frame -> affine from the previous frame) goes with each safety frame.
    ``hook(frame, tracker, tracks)`` is called after every update (the diagnosis looks inside the tracker).
    """
    tracker = TemporalTracker(config)
    empty = Detections.empty()
    motion = motion or {}
    out = {}
    for frame in range(1, sequence.frames + 1):
        if quality is not None and frame - delay >= 1:
            source = frame - delay
            tracker.add_late((source - 1) / sequence.fps, quality.get(source, empty))
        # the frame's size, as the node has it from each safety array (report_min_visible): MOT17's seqinfo; MOT15's
        # is not read (0 x 0, unknown)
        tracks = tracker.update((frame - 1) / sequence.fps, safety.get(frame, empty), motion.get(frame),
                                image_size=(sequence.width, sequence.height))
        out[frame] = (tracks.ids.copy(), tracks.boxes.copy())
        if hook is not None:
            hook(frame, tracker, tracks)
    return out


def xyxy_to_xywh(boxes: np.ndarray) -> np.ndarray:
    return np.c_[boxes[:, :2], boxes[:, 2:4] - boxes[:, :2]] if len(boxes) else np.zeros((0, 4))


def accumulate(mm, sequence: Sequence, hypotheses: dict):
    """Accumulate the motmetrics events of one sequence: a match needs IoU >= 0.5, as the MOT devkit."""
    acc = mm.MOTAccumulator(auto_id=True)
    none = (np.zeros(0, int), np.zeros((0, 4)))
    for frame in range(1, sequence.frames + 1):
        gt_ids, gt_boxes = sequence.ground_truth.get(frame, none + (None,))[:2]
        hyp_ids, hyp_boxes = hypotheses.get(frame, none)
        distances = mm.distances.iou_matrix(xyxy_to_xywh(gt_boxes), xyxy_to_xywh(hyp_boxes), max_iou=0.5)
        acc.update(list(gt_ids), list(hyp_ids), distances)
    return acc


def score(mm, accumulators: list, names: list) -> dict:
    """{name: {metric: value}} for every sequence and 'OVERALL' (motmetrics' compute_many)."""
    handler = mm.metrics.create()
    table = handler.compute_many(accumulators, metrics=list(METRICS), names=names, generate_overall=True)
    return {row: {m: float(table.loc[row, m]) for m in METRICS} for row in table.index}


def format_row(label: str, values: dict, width: int = 34) -> str:
    cells = []
    for metric in METRICS:
        value = values.get(metric)
        if value is None or (isinstance(value, float) and np.isnan(value)):
            cells.append(f"{'-':>10}")
        elif metric in ("mota", "idf1", "recall", "precision"):
            cells.append(f"{100 * value:10.1f}")
        else:
            cells.append(f"{int(round(value)):10d}")
    return f"{label:<{width}}" + "".join(cells)


def header_row(width: int = 34) -> str:
    return f"{'':<{width}}" + "".join(f"{METRIC_NAMES[m]:>10}" for m in METRICS)


def peers_skipped(args, tag: str) -> bool:
    """Return whether the peers do not run here (``--no-peers``, or no ``trackers`` package), printing why."""
    why = "--no-peers" if args.no_peers else peers_available()
    if why:
        print(f"{tag} peers skipped: {why}")
    return bool(why)


def run_peers(args, sequences: list, detections_of, mm, tag: str) -> dict:
    """
    Return {peer: {sequence or OVERALL: metrics}} of the peer trackers fed ``detections_of(sequence)``.

    Empty, with the reason printed, under ``--no-peers`` or where the ``trackers`` package is not installed.
    """
    if peers_skipped(args, f"[{tag}]"):
        return {}
    from tqdm import tqdm
    with tqdm(total=len(PEERS), desc=f"{tag} peers", disable=args.quiet) as progress:
        return score_peers(sequences, detections_of,
                           lambda seqs, hyps: score(mm, [accumulate(mm, s, h) for s, h in zip(seqs, hyps)],
                                                    [s.name for s in seqs]), progress)


# --------------------------------------------------------------------------- (a) MOT15

def benchmark_mot15(args) -> dict:
    mm = import_motmetrics()
    root = shared_root() / "mot"
    names = [s for s in (args.sequences or MOT15_SEQUENCES) if not s.startswith("MOT17")]
    sequences = load_sequences(root, names, load_mot15, "det/det.txt + gt/gt.txt")
    others = sorted(p.name for p in (root / "MOT15").glob("*") if p.is_dir() and p.name not in names) \
        if (root / "MOT15").is_dir() else []
    if others:
        print(f"[mot15] skip {', '.join(others)}: ground truth not available here (only detections)")
    if not sequences:
        print(f"[mot15] skipped: no MOT15 sequence with ground truth under {root}")
        return {}
    results = {}
    presets = args.presets or ["tuned", "mot15", "paper", "sort"]
    from tqdm import tqdm
    for preset in tqdm(presets, desc="mot15 presets", disable=args.quiet):
        config = make_config(preset, frame_period=1.0 / MOT15_FPS)
        accs = [accumulate(mm, seq, run_tracker(seq, config, seq.detections)) for seq in sequences]
        results[preset] = score(mm, accs, [s.name for s in sequences])
    peers = run_peers(args, sequences, lambda seq: seq.detections, mm, "mot15")
    print("\nMOT15, SORT's Faster R-CNN detections, 25 fps stamps, motmetrics IoU >= 0.5")
    print(f"({HELD_OUT_MOT15})")
    print(header_row())
    for label, values in PUBLISHED.items():
        print(format_row(label, values))
    for preset, table in {**results, **{f"peer {name}": table for name, table in peers.items()}}.items():
        for row, values in table.items():
            print(format_row(f"{preset}: {'both' if row == 'OVERALL' else row}", values))
    peer_goal = {}
    if peers:  # the node's default against the best peer, per sequence
        peer_goal = peer_verdict(results[presets[0]], peers, [s.name for s in sequences] + ["OVERALL"], strict=True)
        print_peer_verdict(f"goal, {presets[0]} against the best peer", peer_goal,
                           "ahead on MOTA and on IDF1, no more ID switches than the peer of the best IDF1")
    if len(sequences) == len(MOT15_SEQUENCES):
        for preset in presets:  # the goal is the node's default (tuned); the others for comparison
            overall = results[preset]["OVERALL"]
            met = (overall["mota"] >= GOAL_MOT15["mota"] and overall["idf1"] >= GOAL_MOT15["idf1"]
                   and overall["num_switches"] <= GOAL_MOT15["num_switches"])
            print(f"goal (both: MOTA >= 74, IDF1 >= 78, IDsw <= 8), {preset:>6}: MOTA {100 * overall['mota']:.1f}, "
                  f"IDF1 {100 * overall['idf1']:.1f}, IDsw {int(overall['num_switches'])}: "
                  f"{'MET' if met else 'MISSED'}")
    return {"sequences": [s.name for s in sequences], "results": results, "published": PUBLISHED,
            "peers": peers, "peer_verdict": peer_goal,
            "configs": {p: asdict(make_config(p, frame_period=1.0 / MOT15_FPS)) for p in presets}}


# --------------------------------------------------------------------------- (b) MOT17 two streams

@dataclass(frozen=True)
class StreamModel:
    """How a detector stream is simulated from ground truth (all stds relative to the box height)."""

    miss: float  # probability of missing a fully visible box
    miss_occluded: float  # extra miss probability at visibility 0 (linear in 1 - visibility)
    jitter: float  # std of the centre offset, in box heights; size is scaled by exp(N(0, jitter))
    false_positives: float  # mean number of false boxes per frame (Poisson)
    score_mean: float  # mean score of a true detection (false ones: score_mean - 0.3)


SAFETY_STREAM = StreamModel(miss=0.15, miss_occluded=0.5, jitter=0.06, false_positives=3.0, score_mean=0.7)
QUALITY_STREAM = StreamModel(miss=0.05, miss_occluded=0.25, jitter=0.03, false_positives=1.0, score_mean=0.8)


def perturb(sequence: Sequence, model: StreamModel, rng: np.random.Generator, stream: int = 0) -> dict:
    """
    Return a simulated detector stream.

    Each GT box is missed with probability ``miss + miss_occluded * (1 - visibility)``, the kept ones jittered, and
    Poisson(false_positives) boxes per frame added at uniform positions with sizes drawn from that frame's GT boxes.
    frame -> Detections (person), labelled ``stream``.
    """
    width = sequence.width or 1920
    height = sequence.height or 1080
    out = {}
    all_sizes = np.concatenate([b[:, 2:4] - b[:, :2] for _, b, _ in sequence.ground_truth.values()])
    for frame in range(1, sequence.frames + 1):
        _, boxes, visibility = sequence.ground_truth.get(frame, (None, np.zeros((0, 4)), np.zeros(0)))
        keep = rng.random(len(boxes)) >= model.miss + model.miss_occluded * (1.0 - visibility)
        b = boxes[keep]
        w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        cx = (b[:, 0] + b[:, 2]) * 0.5 + rng.normal(0.0, model.jitter, len(b)) * h
        cy = (b[:, 1] + b[:, 3]) * 0.5 + rng.normal(0.0, model.jitter, len(b)) * h
        w = w * np.exp(rng.normal(0.0, model.jitter, len(b)))
        h = h * np.exp(rng.normal(0.0, model.jitter, len(b)))
        true_boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
        true_scores = np.clip(rng.normal(model.score_mean, 0.12, len(b)), 0.05, 1.0)
        n_false = rng.poisson(model.false_positives)
        sizes = all_sizes[rng.integers(0, len(all_sizes), n_false)]
        corner = rng.random((n_false, 2)) * np.maximum([width, height] - sizes, 1.0)
        false_boxes = np.concatenate([corner, corner + sizes], axis=1)
        false_scores = np.clip(rng.normal(model.score_mean - 0.3, 0.12, n_false), 0.05, 1.0)
        out[frame] = Detections(boxes=np.concatenate([true_boxes, false_boxes]),
                                scores=np.concatenate([true_scores, false_scores]),
                                class_ids=np.zeros(len(b) + n_false, np.int32), streams=stream)
    return out


# The quality detector against the safety detector, YOLO11n on the DAWN clips of the even half at 10 fps, as
# `python -m cadenet_evaluation.detector_noise` measured them on results/clip_even_fast/events_10fps.pkl (used when
# that recording is not here: it takes a graph run)
# (and the share of box-error innovations the two streams have in common, fitted so that the safety boxes and the
# quality rows of quality_node's fused array err as alike as measured there: correlation 0.87 / 0.87 / 0.91 / 0.86)
RECORDED_QUALITY_RATIOS = {"miss_rate_ratio": 0.860, "jitter_ratio": 1.065, "false_positive_ratio": 1.094,
                           "shared_error": 0.8,
                           "source": "recorded: detector_noise on the even-half DAWN clips (10 fps), 2026-12-24"}
NOISE_MODELS = ("calibrated", "constants")


@dataclass(frozen=True)
class StreamModels:
    """The two simulated detector streams of the MOT17 benchmark, and where their numbers come from."""

    kind: str  # NOISE_MODELS
    safety: object  # StreamModel (constants) or detector_noise.CalibratedStreamModel
    quality: object
    source: str
    shared_error: float = 0.0  # calibrated: the share of box-error innovations the two streams have in common


def stream_models(kind: str, events: Path | None = None, cache={}) -> StreamModels:  # noqa: B006 (per process)
    """
    Return the streams of ``kind``: ``calibrated`` (measured) or ``constants`` (SAFETY_STREAM / QUALITY_STREAM).

    Calibrated: the safety stream is SORT's Faster R-CNN detections of the MOT15 TUD pair as measured against their
    ground truth (box errors and their correlation in time, misses by size and occlusion and their persistence,
    false positives and scores: :mod:`cadenet_evaluation.detector_noise`); the quality stream is that detector with
    the miss rate, box errors and false positives of YOLO11n's quality detector relative to its safety detector on
    the DAWN clips (measured from ``events`` where that recording is, else RECORDED_QUALITY_RATIOS), missing a subset
    of what the safety stream misses. None where the MOT15 data is absent (the caller says why).
    """
    if (kind, events) in cache:
        return cache[kind, events]
    if kind == "constants":
        models = StreamModels(kind, SAFETY_STREAM, QUALITY_STREAM, "hand-set constants (SAFETY_STREAM, QUALITY_STREAM)")
    else:
        from cadenet_evaluation import detector_noise

        statistics = detector_noise.mot15_statistics(shared_root() / "mot")
        if statistics is None:
            return None
        ratios, source = RECORDED_QUALITY_RATIOS, RECORDED_QUALITY_RATIOS["source"]
        data = detector_noise.dawn_clip_data(events) if events is not None and events.is_file() else None
        if data is not None:
            dawn = detector_noise.clip_statistics(data, str(events))
            ratios = detector_noise.relative_statistics(dawn["quality detector"], dawn["safety"])
            ratios["shared_error"] = detector_noise.shared_error_of(data, dawn)["shared_error"]
            source = f"measured on {events}"
        safety = detector_noise.CalibratedStreamModel.from_statistics(statistics)
        quality = safety.scaled(ratios["miss_rate_ratio"], ratios["jitter_ratio"], ratios["false_positive_ratio"],
                                name="quality: " + safety.name)
        models = StreamModels(kind, safety, quality,
                              f"calibrated: safety = {statistics.name} ({statistics.counts['matched']} matched boxes), "
                              f"quality = that x (misses {ratios['miss_rate_ratio']:.3f}, box errors "
                              f"{ratios['jitter_ratio']:.3f}, false positives {ratios['false_positive_ratio']:.3f}, "
                              f"sharing {ratios['shared_error']:.2f} of the safety stream's box errors; {source})",
                              shared_error=ratios["shared_error"])
    cache[kind, events] = models
    return models


def node_fusion(safety: Detections, quality: Detections) -> Detections:
    """
    Return what quality_node publishes for a frame: its fusion of the frame's safety boxes and its own detections.

    The node's code and default parameters (``cadenet_quality.fusion.fuse``, ``QualityConfig()``), with the quality
    detections as the enhanced frame's one view. Each box says where it came from (STREAM_SAFETY: a safety box
    republished unchanged; STREAM_QUALITY: the quality detector's alone; STREAM_FUSED: both). There is no image
    here, so the PEE reliability is a flat 0.5 (the EG-NMS fusion weighs both streams alike; WBF does not use it).
    """
    from cadenet_quality.fusion import fuse, View
    from cadenet_quality.pipeline import QualityConfig

    config = _quality_config(QualityConfig)
    view = View("enhanced", quality.with_stream(STREAM_QUALITY), config.fusion.weight_enhanced)
    return fuse(safety, [view], np.full((1, 1), 0.5, np.float32), config.fusion, config.nms_iou, config.score_floor)


def _quality_config(cls, cache={}):  # noqa: B006 (one default configuration per process)
    if cls not in cache:
        cache[cls] = cls()
    return cache[cls]


def simulate_streams(sequence: Sequence, seed: int, index: int, fused: bool = True,
                     models: StreamModels | None = None) -> tuple[dict, dict]:
    """
    Return the (safety, quality) streams of one sequence, of ``models`` (default: the hand-set constants).

    ``quality`` is the node's fused array (or, not ``fused``, the quality detector alone). One generator per seed,
    sequence and stream, so a subset of sequences gives the same streams.
    """
    rng = [np.random.default_rng([seed, index, stream]) for stream in (1, 2)]
    if models is None or models.kind == "constants":
        safety = perturb(sequence, SAFETY_STREAM, rng[0], stream=1)
        quality = perturb(sequence, QUALITY_STREAM, rng[1], stream=STREAM_QUALITY)
    else:
        from cadenet_evaluation.detector_noise import simulate

        size = (sequence.width or 1920, sequence.height or 1080)
        frames = range(1, sequence.frames + 1)
        # one seed for both streams' misses and the shared part of their box errors: one detector, two views
        safety, quality = (simulate(sequence.ground_truth, model, generator, *size, stream=stream, frames=frames,
                                    miss_rng=np.random.default_rng([seed, index, 3]),
                                    shared_rng=np.random.default_rng([seed, index, 4]),
                                    shared_error=models.shared_error)
                           for model, generator, stream in ((models.safety, rng[0], 1),
                                                            (models.quality, rng[1], STREAM_QUALITY)))
    if fused:
        empty = Detections.empty()
        quality = {f: node_fusion(safety.get(f, empty), q) for f, q in quality.items()}
    return safety, quality


@dataclass(frozen=True)
class Run:
    """One tracker run of the MOT17 benchmark."""

    label: str
    method: str  # late_fusion
    delay: int | None  # quality stream delay in frames; None: no quality stream
    k: int  # the k it stands for (which frames the quality stream covers with --quality-period 0)
    cmc: bool = True  # camera motion given to the tracker


def on_time_label(quality_period: int, k: int) -> str:
    return "on time (k=0)" if quality_period else f"on time, one in {k} (k=0)"


def quality_frames_text(quality_period: int) -> str:
    return {0: "one frame in k", 1: "every frame"}.get(quality_period, f"one frame in {quality_period}")


def quality_suffix(quality_period: int) -> str:
    return "" if quality_period == 1 else "_one_in_k" if quality_period == 0 else f"_one_in_{quality_period}"


def variant_suffix(args) -> str:
    """File-name suffix of a run on sequences seen differently (``--moving-camera``, ``--frame-step``)."""
    moved = f"_moved{args.moving_camera:g}" if args.moving_camera > 0 else ""
    return moved + (f"_step{args.frame_step}" if args.frame_step > 1 else "")


def mot17_runs(ks: list, quality_period: int, default_method: str) -> list:
    runs = [Run("ignore", "ignore", None, 0)]
    on_time_keys = sorted({quality_period or k for k in ks}) if quality_period else ks
    runs += [Run(on_time_label(quality_period, k), default_method, 0, k) for k in on_time_keys]
    for k in ks:
        runs += [Run(f"{method} k={k}", method, k, k) for method in ("history", "projection")]
    k_cmc = GOAL_K if GOAL_K in ks else ks[0]
    runs += [Run("ignore, no CMC", "ignore", None, 0, cmc=False),
             Run(on_time_label(quality_period, k_cmc) + ", no CMC", default_method, 0, k_cmc, cmc=False),
             Run(f"{default_method} k={k_cmc}, no CMC", default_method, k_cmc, k_cmc, cmc=False)]
    return runs


def mot17_sequences(args, default: tuple, tag: str) -> list:
    """Return the MOT17 sequences asked for (``--sequences``, else ``default``) that have ground truth here."""
    root = shared_root() / "mot"
    names = [s for s in (args.sequences or default) if s.startswith("MOT17")]
    sequences = load_sequences(root, names, load_mot17, "gt/gt.txt + seqinfo.ini")
    if not sequences:
        print(f"[{tag}] skipped: no MOT17 ground truth under {root}")
    return sequences


def mot17_config(args) -> TrackerConfig:
    """Return the MOT17 runs' tracker configuration: ``--mot17-preset`` with the ``--set KEY=VALUE`` values on top."""
    try:
        values = parse_sets(args.set)
    except ValueError as error:
        raise SystemExit(f"benchmark_tracker: {error}")
    unknown = sorted(set(values) - set(TrackerConfig.__dataclass_fields__))
    several = sorted(key for key, options in values.items() if len(options) != 1)
    if unknown or several:
        raise SystemExit(f"benchmark_tracker: --set takes one value of a TrackerConfig field: "
                         f"{', '.join(unknown + several)}")
    return make_config(args.mot17_preset, **{key: options[0] for key, options in values.items()})


def benchmark_mot17(args) -> dict:
    mm = import_motmetrics()
    sequences = mot17_sequences(args, MOT17_SEQUENCES, "mot17")
    if not sequences:
        return {}
    if args.moving_camera > 0 or args.frame_step > 1:
        sequences = [seen_differently(seq, args.moving_camera, args.frame_step) for seq in sequences]
    ks = args.k or [1, 2, 3, 4, 5, 6]
    base = mot17_config(args)
    default = base.late_fusion if base.late_fusion != "ignore" else "history"
    seeds = [args.seed + i for i in range(args.seeds)]
    models = stream_models(args.noise, args.events)
    if models is None:
        print(f"[mot17] skipped: the calibrated streams need MOT15's TUD pair under {shared_root() / 'mot'} "
              "(--noise constants runs without it)")
        return {}
    runs = mot17_runs(ks, args.quality_period, default)
    # the oracle once per sequence (a RANSAC per frame), the estimator's error drawn per seed from it
    oracles = {seq.name: ground_truth_motion(seq) for seq in sequences if gets_motion(seq, args.camera_motion)}

    def covered(k: int):
        # Every frame (a pipelined quality stream), or, with --quality-period 0, one frame in k: the
        # paper's Thread Q, busy k frame periods per frame, always taking the newest one.
        period = args.quality_period or max(k, 1)
        return lambda frame: frame % period == 0

    from tqdm import tqdm
    names = [s.name for s in sequences]
    per_seed = {run.label: [] for run in runs}
    progress = tqdm(total=len(runs) * len(seeds) * len(sequences), desc="mot17 tracker runs", disable=args.quiet)
    for seed in seeds:
        streams = {seq.name: simulate_streams(seq, seed, i, fused=args.quality_stream == "fused", models=models)
                   for i, seq in enumerate(sequences)}
        motions = {seq.name: sequence_motion(seq, args.camera_motion, seed, i, oracles.get(seq.name))
                   for i, seq in enumerate(sequences)}
        for run in runs:
            config = replace(base, late_fusion=run.method)
            accs = []
            for seq in sequences:
                safety, quality = streams[seq.name]
                keep = covered(run.k)
                late = None if run.delay is None else {f: d for f, d in quality.items() if keep(f)}
                motion = motions[seq.name] if run.cmc else None
                accs.append(accumulate(mm, seq, run_tracker(seq, config, safety, late, run.delay or 0, motion)))
                progress.update()
            table = score(mm, accs, names)
            per_seed[run.label].append({(ALL if row == "OVERALL" else row): values for row, values in table.items()})
        # the peers get what the KTT's on-time run gets: quality_node's array of every frame (safety + quality)
        peers = run_peers(args, sequences, lambda seq: streams[seq.name][1], mm, f"mot17 seed {seed}")
        for peer, table in peers.items():
            per_seed.setdefault(f"peer {peer}", []).append(
                {(ALL if row == "OVERALL" else row): values for row, values in table.items()})
    progress.close()
    rows = names + ([ALL] if len(names) > 1 else [])
    results = {row: {label: {m: float(np.mean([r[row][m] for r in per_seed[label]])) for m in METRICS}
                     for label in per_seed} for row in rows}
    print(f"\nMOT17 two-stream ({', '.join(names)}; seeds {seeds}, mean; preset {args.mot17_preset}"
          f"{''.join(', ' + item for item in args.set)}; quality stream: "
          f"{'the node fusion of safety + quality' if args.quality_stream == 'fused' else 'quality detector alone'}"
          f", {quality_frames_text(args.quality_period)}; camera motion on moving cameras: "
          f"{CAMERA_MOTION_MODES[args.camera_motion]})")
    print(f"  streams: {models.source}")
    if models.kind == "constants":
        print(f"  safety  {SAFETY_STREAM}\n  quality {QUALITY_STREAM}")
    for row in rows:
        camera = "" if row == ALL else f" ({next(s.camera for s in sequences if s.name == row)} camera, "
        camera += "" if row == ALL else f"{next(s.fps for s in sequences if s.name == row):g} fps)"
        print(f"\n{row}{camera}")
        print(header_row())
        for label, values in results[row].items():
            print(format_row(label, values))
    verdict = mot17_verdict(results, rows, ks, args.quality_period, default, per_seed)
    print_verdict(verdict, ks, default)
    peer_goal = {}
    peer_labels = [label for label in per_seed if label.startswith("peer ")]
    if peer_labels:
        on_time = on_time_label(args.quality_period, ks[0])
        peer_goal = peer_verdict({row: results[row][on_time] for row in rows},
                                 {label[5:]: {row: results[row][label] for row in rows} for label in peer_labels},
                                 rows, idf1_margin=GOAL_PEER_IDF1_MARGIN, switches=False)
        print_peer_verdict(f"goal, {on_time} against the best peer (the peers fed the same array of every frame)",
                           peer_goal, f"IDF1 >= the best peer's + {100 * GOAL_PEER_IDF1_MARGIN:.0f}, MOTA >= the "
                           "best peer's")
    report = {"sequences": names, "seeds": seeds, "k": ks, "quality_period": args.quality_period,
              "quality_stream": args.quality_stream, "camera_motion": args.camera_motion,
              "cameras": {s.name: s.camera for s in sequences}, "results": results, "per_seed": per_seed,
              "verdict": verdict, "peer_verdict": peer_goal, "preset": args.mot17_preset, "set": args.set,
              "config": asdict(base),
              "noise": models.kind, "streams_source": models.source,
              "safety_stream": asdict(models.safety), "quality_stream_model": asdict(models.quality)}
    name = f"mot17_idf1_vs_k{quality_suffix(args.quality_period)}{variant_suffix(args)}"
    _, png = write_json_and_figure(Path(args.output), name, report,
                                   plot_mot17(results, rows, ks, args.quality_period, default))
    print(f"plot: {png} (its numbers: {name}.json)")
    return report


def seen_differently(sequence: Sequence, moving_camera: float, frame_step: int) -> Sequence:
    """
    Return the sequence as another camera would have given it: the class of input, not the files at hand.

    ``moving_camera`` > 0 puts a static sequence behind a moving camera: every ground-truth box is carried by a
    camera that sways by ``0.1 * moving_camera`` of the width and ``0.03 *`` of the height and zooms by
    ``0.1 * moving_camera`` (:func:`camera_path`), and the sequence is then treated as a moving-camera one (the
    tracker gets the motion its ground truth implies, as MOT17-05). ``frame_step`` > 1 keeps one frame in that
    many, at that fraction of the frame rate (a slower camera: k frames late is k times longer).
    """
    from cadenet_common.camera_motion import transform_points

    ground_truth, name, camera = sequence.ground_truth, sequence.name, sequence.camera
    if moving_camera > 0 and camera == "static":
        width, height = sequence.width or 1920, sequence.height or 1080
        path = camera_path(sequence.frames + 1, (width / 2, height / 2),
                           (0.1 * moving_camera * width, 0.03 * moving_camera * height), 0.1 * moving_camera,
                           cumulative=True)
        ground_truth = {}
        for frame, (ids, boxes, visibility) in sequence.ground_truth.items():
            corners = transform_points(path[frame], boxes.reshape(-1, 2)).reshape(-1, 4)
            ground_truth[frame] = (ids, corners, visibility)
        name, camera = f"{name} moved", "moving (synthetic)"
    kept = range(1, sequence.frames + 1, frame_step)
    if frame_step > 1:
        ground_truth = {new: ground_truth[old] for new, old in enumerate(kept, 1) if old in ground_truth}
        name = f"{name} 1/{frame_step}"
    return replace(sequence, name=name, fps=sequence.fps / frame_step, frames=len(kept), ground_truth=ground_truth,
                   camera=camera)


# The camera-motion estimate's error on real frames (cadenet_evaluation.motion_error, `python -m
# cadenet_evaluation.motion_error --limit 0`, 2026-12-24; fractions of the frame height, growing with the true
# motion's size): "dawn", the node's estimator against the known crop motion of the even half's DAWN clips at 10 and
# 30 fps (median 0.017 % / 0.010 % of the height; a lower bound: a still has no parallax and nothing moves by
# itself); "dashcam", against a SIFT reference on the two dash-cam videos (median 0.16 %, on one video 2 %: agreement
# with a reference under parallax, a pessimistic bracket)
MOTION_ERROR_MODELS = {
    "dawn": {"translation_std": 2.86e-05, "translation_std_per_motion": 0.004355, "log_scale_std": 7.075e-05,
             "log_scale_std_per_motion": 0.006253, "rotation_std": 4.666e-05, "rotation_std_per_motion": 0.005413,
             "outlier_probability": 0.1071, "outlier_scale": 3.727, "correlation": 0.1601,
             "failure_probability": 0.01475, "failure_persistence": 0.8465, "scene_change_probability": 0.0008704},
    "dashcam": {"translation_std": 0.0009011, "translation_std_per_motion": 0.0, "log_scale_std": 0.002377,
                "log_scale_std_per_motion": 0.0, "rotation_std": 0.0002048, "rotation_std_per_motion": 0.02585,
                "outlier_probability": 0.1046, "outlier_scale": 12.66, "correlation": 0.6773},
}
CAMERA_MOTION_MODES = {"auto": "estimated (the ground truth's with the estimator's error on the DAWN clips)",
                       "estimated-dashcam": "estimated (with the dash-cam bracket of the estimator's error)",
                       "ground-truth": "the ground truth's (an oracle: upper bound)", "none": "none"}


def gets_motion(sequence: Sequence, mode: str) -> bool:
    """Whether ``--camera-motion mode`` gives the tracker a camera motion on ``sequence`` (see sequence_motion)."""
    return mode == "ground-truth" or (mode != "none" and sequence.camera != "static")


def sequence_motion(sequence: Sequence, mode: str, seed: int = 0, index: int = 0, truth: dict | None = None
                    ) -> dict | None:
    """
    Return the camera motion given to the tracker (see ``--camera-motion``) on a moving-camera sequence.

    ``auto``: what the node would have, the motion the ground truth implies with the error the node's estimator
    makes on real frames (MOTION_ERROR_MODELS["dawn"]; a frame where it fails has none); ``estimated-dashcam``: the
    same with the dash-cam bracket; ``ground-truth``: the oracle itself, an upper bound. Static cameras get none
    (``auto``), as the estimator's near-identity there gives the tracker nothing. ``truth``: the sequence's
    ground_truth_motion where the caller has it already (one per sequence, whatever the seed).
    """
    if not gets_motion(sequence, mode):
        return None
    truth = ground_truth_motion(sequence) if truth is None else truth
    if mode == "ground-truth":
        return truth
    from cadenet_evaluation.motion_error import apply, MotionErrorModel

    model = MotionErrorModel.from_dict(MOTION_ERROR_MODELS["dashcam" if mode == "estimated-dashcam" else "dawn"])
    return apply(truth, model, np.random.default_rng([seed, index, 5]), sequence.width or 1920,
                 sequence.height or 1080)


def kept_share(late: dict, on_time: dict, ignore: dict) -> float:
    """Return the share of the on-time IDF1 gain over ignoring the late stream that the late method keeps."""
    gain = on_time["idf1"] - ignore["idf1"]
    return (late["idf1"] - ignore["idf1"]) / gain if gain > 1e-9 else float("nan")


def mot17_verdict(results: dict, rows: list, ks: list, quality_period: int, default: str,
                  per_seed: dict | None = None) -> dict:
    """
    Return the issue's bar per sequence: never worse than ignoring the late stream, 70 % of the gain at k = 4.

    The verdict is on the seeds' mean; ``per_seed`` adds each seed's own kept share at k = 4, for its spread (a ratio
    of two differences of a few IDF1 points, so a single seed moves it by tens of percent on a short sequence).
    """
    verdict = {}
    for row in rows:
        table = results[row]
        ignore = table["ignore"]
        per_k = {}
        for k in ks:
            late, on_time = table[f"{default} k={k}"], table[on_time_label(quality_period, k)]
            kept = kept_share(late, on_time, ignore)
            not_worse = late["mota"] >= ignore["mota"] - 1e-9 and late["idf1"] >= ignore["idf1"] - 1e-9
            per_k[k] = {"mota_vs_ignore": late["mota"] - ignore["mota"],
                        "idf1_vs_ignore": late["idf1"] - ignore["idf1"],
                        "kept_idf1_gain": kept, "not_worse": bool(not_worse)}
        kept = per_k[GOAL_K]["kept_idf1_gain"] if GOAL_K in per_k else float("nan")
        met = all(v["not_worse"] for v in per_k.values()) and (GOAL_K not in per_k or kept >= GOAL_KEPT_GAIN)
        verdict[row] = {"per_k": per_k, "met": bool(met)}
        if per_seed and GOAL_K in per_k:
            late_label, on_label = f"{default} k={GOAL_K}", on_time_label(quality_period, GOAL_K)
            verdict[row]["kept_per_seed"] = [
                kept_share(late[row], on[row], ignore_seed[row])
                for late, on, ignore_seed in zip(per_seed[late_label], per_seed[on_label], per_seed["ignore"])]
    return verdict


def print_verdict(verdict: dict, ks: list, default: str) -> None:
    print(f"\nbar: the default late method ({default}) vs ignoring the late stream (MOTA / IDF1 points), and the "
          f"share of the on-time IDF1 gain kept at k = {GOAL_K} (>= {100 * GOAL_KEPT_GAIN:.0f} %)")
    width = max([16] + [len(row) + 2 for row in verdict])
    print(f"{'sequence':<{width}}" + "".join(f"{'k=' + str(k):>14}" for k in ks) + f"{'kept':>8}  verdict"
          + f"{'kept per seed':>22}")
    for row, item in verdict.items():
        cells = "".join(f"{100 * v['mota_vs_ignore']:+6.1f}/{100 * v['idf1_vs_ignore']:+5.1f}"
                        f"{'' if v['not_worse'] else '!':<2}" for v in item["per_k"].values())
        kept = item["per_k"].get(GOAL_K, {}).get("kept_idf1_gain", float("nan"))
        seeds = item.get("kept_per_seed", [])
        spread = f"{100 * min(seeds):5.0f} to {100 * max(seeds):3.0f} %" if len(seeds) > 1 else ""
        print(f"{row:<{width}}{cells}{100 * kept:7.0f}%  {'MET' if item['met'] else 'MISSED':<8}{spread:>20}")
    print("('!' marks a k where the late method is worse than ignoring the late stream; the verdict is on the mean "
          "over the seeds, the last column each seed's own share)")


def plot_mot17(results: dict, rows: list, ks: list, quality_period: int, default: str):
    """IDF1 and MOTA vs k per method and sequence, with the on-time, ignored and no-CMC references."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(2, len(rows), figsize=(4.2 * len(rows), 7), squeeze=False)
    for column, row in enumerate(rows):
        table = results[row]
        for line, metric in enumerate(("idf1", "mota")):
            axis = axes[line, column]
            for method, style in (("history", "o-"), ("projection", "s-")):
                axis.plot(ks, [100 * table[f"{method} k={k}"][metric] for k in ks], style, label=method)
            on_time = [100 * table[on_time_label(quality_period, k)][metric] for k in ks]
            ignore = 100 * table["ignore"][metric]
            axis.plot(ks, on_time, "k--", label="same stream on time (k=0)")
            axis.axhline(ignore, color="tab:red", ls="-.", label="late stream ignored")
            if metric == "idf1":
                target = [ignore + GOAL_KEPT_GAIN * (t - ignore) for t in on_time]
                axis.plot(ks, target, color="tab:green", ls=":", label=f"{100 * GOAL_KEPT_GAIN:.0f} % of the gain")
            no_cmc = [label for label in table if label.startswith(f"{default} k=") and label.endswith("no CMC")]
            for label in no_cmc:
                axis.plot([int(label.split("k=")[1].split(",")[0])], [100 * table[label][metric]], "x",
                          color="tab:purple", ms=9, label=f"{default}, no CMC")
            axis.set_title(f"{row}: {METRIC_NAMES[metric]}", fontsize=10)
            axis.set_xlabel("quality stream delay k (frames)")
            axis.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    figure.suptitle("KTT late fusion, two-stream MOT17 simulated from ground truth (quality stream: the node's fused "
                    f"array, {quality_frames_text(quality_period)})")
    figure.tight_layout()
    return figure


# --------------------------------------------------------------------------- (c) where false positives come from

ABLATIONS = (  # (label, TrackerConfig overrides, camera motion given)
    ("no death grace (late_grace off)", {"late_grace": False}, True),
    ("no reports confirmed by the quality stream", {"report_quality_confirmed": False}, True),
    ("coasting reports ignore quality misses", {"coast_max_quality_misses": 1000}, True),
    ("tracks the quality stream misses stay reported", {"report_max_quality_misses": 0}, True),
    ("no re-update after a gap (OC-SORT)", {"reupdate_after_gap": False}, True),
    ("no second association stage", {"second_stage_distance": 0.0}, True),
    ("births from late detections", {"late_births": True}, True),
    ("no camera-motion compensation", {}, False),
)


def classify_reports(sequence: Sequence, tracker: TemporalTracker, tracks, frame: int, counts: Counter,
                     quality: bool) -> None:
    """Count this frame's reported boxes as TP / FP (one-to-one at IoU >= 0.5) by the state of their track."""
    from scipy.optimize import linear_sum_assignment

    if not len(tracks):
        return
    gt = sequence.ground_truth.get(frame)
    good = np.zeros(len(tracks), bool)
    if gt is not None and len(gt[1]):
        overlap = iou_matrix(tracks.boxes, gt[1])
        rows, cols = linear_sum_assignment(-overlap)
        good[rows[overlap[rows, cols] >= 0.5]] = True
    index = np.searchsorted(tracker.tracks.ids, tracks.ids)
    period = tracker.period
    since = tracks.time_since_update
    grace = since > (tracker.config.max_age + 0.5) * period
    for j, i in enumerate(index):
        state = "updated now" if since[j] <= 0.5 * period else "coasting"
        if grace[j]:
            state += ", in death grace"
        if not quality:
            evidence = "-"
        elif not np.isfinite(tracker.tracks.last_quality[i]) and tracker.tracks.quality_misses[i] == 0:
            evidence = "no quality frame yet"
        else:
            misses = int(tracker.tracks.quality_misses[i])
            evidence = {0: "quality saw it", 1: "quality missed 1"}.get(misses, "quality missed 2+")
        counts[(state, evidence, "TP" if good[j] else "FP")] += 1


def benchmark_diagnose(args) -> dict:
    mm = import_motmetrics()
    sequences = mot17_sequences(args, DIAGNOSE_SEQUENCES, "diagnose")
    if not sequences:
        return {}
    k = (args.k or [GOAL_K])[0]
    models = stream_models(args.noise, args.events)
    if models is None:
        print("[diagnose] skipped: the calibrated streams need MOT15's TUD pair (--noise constants runs without it)")
        return {}
    base = mot17_config(args)
    default = base.late_fusion if base.late_fusion != "ignore" else "history"
    report = {}
    for index, seq in enumerate(sequences):
        motion = sequence_motion(seq, args.camera_motion, args.seed, index)
        seeds = [args.seed + i for i in range(args.seeds)]
        streams = [simulate_streams(seq, seed, index, fused=args.quality_stream == "fused", models=models)
                   for seed in seeds]
        runs = [("ignore", replace(base, late_fusion="ignore"), None, True),
                ("on time (k=0)", replace(base, late_fusion=default), 0, True),
                (f"{default} k={k}", replace(base, late_fusion=default), k, True)]
        runs += [(f"{default} k={k}, {label}", replace(base, late_fusion=default, **overrides), k, cmc)
                 for label, overrides, cmc in ABLATIONS]
        metrics, breakdown = {}, {}
        for label, config, delay, cmc in runs:
            counts = Counter()
            accs = []

            def look(frame, tracker, tracks, counts=counts, quality=delay is not None):
                classify_reports(seq, tracker, tracks, frame, counts, quality)

            for safety, quality in streams:
                hyp = run_tracker(seq, config, safety, None if delay is None else quality, delay or 0,
                                  motion if cmc else None, look if label.count(",") == 0 else None)
                accs.append(accumulate(mm, seq, hyp))
            metrics[label] = score(mm, accs, [f"{seq.name}#{s}" for s in seeds])["OVERALL"]
            if counts:
                breakdown[label] = {" | ".join(key): value for key, value in sorted(counts.items())}
        print(f"\n{seq.name} ({seq.camera} camera, {seq.fps:g} fps), quality stream {k} frames late, seeds {seeds}: "
              "reported boxes by the state of their track (TP / FP, precision)")
        states = sorted({key.rsplit(" | ", 1)[0] for table in breakdown.values() for key in table})
        print(f"{'track state | what the quality stream said':<62}" + "".join(f"{label:>22}" for label in breakdown))
        for state in states:
            cells = ""
            for table in breakdown.values():
                tp, fp = table.get(f"{state} | TP", 0), table.get(f"{state} | FP", 0)
                cells += f"{tp:>9d} /{fp:>6d} {tp / (tp + fp) if tp + fp else float('nan'):4.2f}"
            print(f"{state:<62}{cells}")
        print(f"\n{seq.name}: the late method with each of its mechanisms switched off")
        print(header_row(62))
        for label, values in metrics.items():
            print(format_row(label, values, 62))
        report[seq.name] = {"k": k, "seeds": seeds, "metrics": metrics, "reports_by_state": breakdown}
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    (out / "diagnose.json").write_text(json.dumps(report, indent=1, default=float))
    print(f"\nnumbers: {out / 'diagnose.json'}")
    return report


# --------------------------------------------------------------------------- (d) speed

def camera_path(frames: int, centre=(960.0, 540.0), sway=(40.0, 10.0), zoom: float = 0.03,
                cumulative: bool = False) -> list:
    """
    Return a dash-cam-like camera: a slow sway (px) and a zoom breathing around 1 (about ``centre``).

    As per-frame 2x3 affines from the previous frame (frame 0 from the start), or, with ``cumulative``, from the
    start to each frame.
    """
    from cadenet_common.camera_motion import compose, IDENTITY, invert

    centre = np.asarray(centre, np.float64)
    previous, out = IDENTITY.copy(), []
    for i in range(frames):
        scale = 1.0 + zoom * np.sin(i / 25.0)
        shift = np.array([sway[0] * np.sin(i / 40.0), sway[1] * np.sin(i / 15.0)])
        current = np.c_[scale * np.eye(2), (1.0 - scale) * centre + shift]
        out.append(current if cumulative else compose(current, invert(previous)))
        previous = current
    return out


def synthetic_scene(n_objects: int, frames: int, rng: np.random.Generator, fps: float = 30.0,
                    motions: list | None = None) -> np.ndarray:
    """
    Return the true xyxy boxes (frames, n, 4) of n boxes moving at constant velocity, bouncing in 1920x1080.

    With ``motions`` (per-frame affines) the boxes are also moved by the camera.
    """
    from cadenet_common.camera_motion import compose, IDENTITY, scale_of, transform_points

    size = np.c_[rng.uniform(30, 80, n_objects), rng.uniform(60, 200, n_objects)]
    position = rng.uniform([0, 0], [1920 - 80, 1080 - 200], (n_objects, 2))
    velocity = rng.uniform(-150, 150, (n_objects, 2))
    out = np.zeros((frames, n_objects, 4))
    camera = IDENTITY.copy()
    for i in range(frames):
        position += velocity / fps
        bounce = (position < 0) | (position + size > [1920, 1080])
        velocity[bounce] *= -1
        if motions is not None:
            camera = compose(motions[i], camera)
        centre = transform_points(camera, position + size / 2)
        half = size / 2 * scale_of(camera)
        out[i] = np.c_[centre - half, centre + half]
    return out


def jittered(boxes: np.ndarray, jitter_px: float, rng: np.random.Generator, stream: int = 1) -> list:
    """Return detections of every box of every frame, with Gaussian corner jitter."""
    return [Detections(boxes=b + rng.normal(0, jitter_px, b.shape), scores=rng.uniform(0.6, 1.0, len(b)),
                       class_ids=np.zeros(len(b), np.int32), streams=stream) for b in boxes]


SPEED_NODE = "node: history, fused quality 4 late, CMC"
SPEED_CASES = (  # label, preset, late method (None: no quality stream), camera motion given
    (SPEED_NODE, "tuned", "history", True),
    ("history, fused quality 4 late, no CMC", "tuned", "history", False),
    ("projection, fused quality 4 late, CMC", "tuned", "projection", True),
    ("safety only (tuned), CMC", "tuned", None, True),
    ("paper preset, safety only", "paper", None, False),
)


def benchmark_speed(args) -> dict:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
        pinned = True
    except (AttributeError, OSError):
        pinned = False
    rng = np.random.default_rng(args.seed)
    fps, delay = 30.0, GOAL_K
    frames = args.speed_frames
    motions = camera_path(frames)
    truth = synthetic_scene(20, frames, rng, fps, motions)
    scene = jittered(truth, 1.5, rng)
    quality = [node_fusion(s, q) for s, q in zip(scene, jittered(truth, 0.75, rng, STREAM_QUALITY))]
    results = {}
    from tqdm import tqdm
    for label, preset, mode, cmc in tqdm(SPEED_CASES, desc="speed", disable=args.quiet):
        rates = []
        for _ in range(args.repeats):
            tracker = TemporalTracker(make_config(preset, **({"late_fusion": mode} if mode else {})))
            live = []
            start = time.perf_counter()
            for i, detections in enumerate(scene):
                if mode and i >= delay:
                    tracker.add_late((i - delay) / fps, quality[i - delay])
                live.append(len(tracker.update(i / fps, detections, motions[i] if cmc else None)))
            rates.append(frames / (time.perf_counter() - start))
        results[label] = {"updates_per_s_median": float(np.median(rates)), "rates": rates,
                          "mean_live_tracks": float(np.mean(live[10:]))}
    print(f"\nspeed: {frames} frames x {args.repeats} repeats, 20 objects under a moving camera, "
          f"{'one core (sched_setaffinity)' if pinned else 'unpinned'}")
    for label, values in results.items():
        print(f"  {label:<42} {values['updates_per_s_median']:8.0f} updates/s "
              f"(median; {values['mean_live_tracks']:.1f} tracks reported)")
    peers = {}
    if not peers_skipped(args, " "):
        # the same frames of safety detections, each peer's own update only (what the node's safety-only case does)
        peers = time_peers(scene, fps, args.repeats)
        for name, rate in peers.items():
            print(f"  {'peer ' + name + ' (library defaults), safety only':<42} {rate:8.0f} updates/s (median)")
    node, no_cmc = results[SPEED_NODE]["updates_per_s_median"], results[SPEED_CASES[1][0]]["updates_per_s_median"]
    print(f"  camera-motion compensation costs {100 * (no_cmc / node - 1):.0f} % of the update rate "
          f"({1e3 / node - 1e3 / no_cmc:.3f} ms per update)")
    estimator = time_motion_estimator()
    if estimator:
        print("  camera-motion estimate (safety_node, per frame, one core): " + ", ".join(
            f"{name} {ms:.2f} ms" for name, ms in estimator.items()))
    print(f"goal: >= 1,000 updates/s with 20 live tracks in the node's configuration ({SPEED_NODE}) -> {node:.0f}: "
          f"{'MET' if node >= GOAL_SPEED else 'MISSED'}")
    if "ByteTrack" in peers:
        print(f"goal: the node's configuration faster than ByteTrack in the same run -> {node:.0f} against "
              f"{peers['ByteTrack']:.0f} updates/s: {'MET' if node > peers['ByteTrack'] else 'MISSED'}")
    return {"pinned_one_core": pinned, "frames": frames, "results": results, "node_case": SPEED_NODE,
            "motion_estimator_ms": estimator, "peers_updates_per_s": peers}


def time_motion_estimator(frames: int = 30) -> dict:
    """Median ms per frame of the camera-motion estimator on the dash-cam clips (when they are there)."""
    from cadenet_common.camera_motion import CameraMotionEstimator, read_video_frames

    out = {}
    for path in sorted((shared_root() / "video").glob("*.mp4")):
        images = read_video_frames(path, frames)
        if len(images) < 2:
            continue
        estimator, times = CameraMotionEstimator(), []
        for image in images:
            start = time.perf_counter()
            estimator.update(image)
            times.append(time.perf_counter() - start)
        out[f"{path.name} {images[0].shape[1]}x{images[0].shape[0]}"] = 1e3 * float(np.median(times[1:]))
    return out


# --------------------------------------------------------------------------- (e) DAWN clips, real detections

def benchmark_clips(args) -> dict:
    """Score the KTT (the node's defaults, safety stream only) and the peers on YOLO11n's DAWN clip detections."""
    from cadenet_evaluation import tracker_clips
    from cadenet_evaluation.detector_noise import clip_identities
    from cadenet_tracker.node_parameters import PARAMETERS, tracker_config

    path = Path(args.clip_events)
    if not path.is_file():
        print(f"[clips] skipped: no recording at {path} (evaluate_clips --split odd --rates 10 --save-events "
              f"--run {path.parent.name} writes it: a graph run of about 10 minutes)")
        return {}
    mm = import_motmetrics()
    frames, events, safety = tracker_clips.load_recording(path)
    identities, counts = clip_identities(frames)
    config = tracker_config({spec.name: spec.default for spec in PARAMETERS})  # the node's defaults, as it runs
    ours_label = "KTT (node defaults, safety only)"
    hypotheses = {ours_label: tracker_clips.ktt_hypotheses(events, frames, config)}
    if not peers_skipped(args, "[clips]"):
        for name in PEERS:
            hypotheses[f"peer {name}"] = tracker_clips.peer_hypotheses(name, frames, safety)
    results = tracker_clips.score_trackers(mm, frames, identities, hypotheses)
    print(f"\nDAWN clips of {path} ({counts['clips']} clips, {len(frames)} frames at 10 fps): the safety stream's "
          "real YOLO11n detections, class-aware motmetrics IoU >= 0.5; the peers restart at every clip")
    rows = [row for row in results[ours_label] if row != "OVERALL"] + ["OVERALL"]
    for row in rows:
        print(f"\n{'all conditions' if row == 'OVERALL' else row}")
        print(header_row(40))
        for label, table in results.items():
            print(format_row(label, table[row], 40))
    peer_goal = {}
    peers = {label[5:]: table for label, table in results.items() if label.startswith("peer ")}
    if peers:
        peer_goal = peer_verdict(results[ours_label], peers, rows, switches=False)
        for item in peer_goal.values():  # the goal is IDF1 only (MOTA printed for reference)
            item["met"] = item["checks"]["idf1"]
        print_peer_verdict("goal, the KTT (safety only) against the best peer", peer_goal,
                           "IDF1 >= the best peer's (MOTA for reference)", overall="all")
    return {"events": str(path), "identity_counts": counts, "results": results, "peer_verdict": peer_goal}


# --------------------------------------------------------------------------- main

def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="benchmark_tracker", description=__doc__.split("\n\n")[0])
    parser.add_argument("command", nargs="?", default="all",
                        choices=("all", "mot15", "mot17", "diagnose", "speed", "clips"))
    parser.add_argument("--sequences", nargs="*", help="sequence names (MOT15 and/or MOT17-xx)")
    parser.add_argument("--presets", nargs="*", choices=sorted(PRESETS), help="MOT15 presets (default all)")
    parser.add_argument("--mot17-preset", default=None, choices=sorted(PRESETS),
                        help="tracker preset of the MOT17 runs (late_fusion set per method); default: the one for the "
                             "simulated detector's scores: mot15 for the calibrated streams (they score as SORT's "
                             "Faster R-CNN does), tuned (the node's, for YOLO11n's scores) for --noise constants")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="mot17 / diagnose: a tracker value on top of --mot17-preset, e.g. "
                             "report_max_quality_misses=6 (repeatable; for trying a setting on the streams it is "
                             "chosen on)")
    parser.add_argument("--seed", type=int, default=0, help="first seed of the MOT17 perturbation; speed scene seed")
    parser.add_argument("--seeds", type=int, default=3, help="MOT17: number of seeds (seed, seed+1, ...), averaged")
    parser.add_argument("--quality-period", type=int, default=1,
                        help="MOT17: the quality stream covers one frame in this many; 0 = one in k (the paper's "
                             "Thread Q, busy k frames per frame)")
    parser.add_argument("--quality-stream", default="fused", choices=("fused", "independent"),
                        help="MOT17: the late stream is the node's fusion of safety + quality (what quality_node "
                             "publishes) or the quality detector alone")
    parser.add_argument("--camera-motion", default="auto", choices=list(CAMERA_MOTION_MODES),
                        help="MOT17: camera motion given to the tracker on moving-camera sequences (none on static "
                             "ones): auto = the motion the ground truth implies with the error the node's estimator "
                             "makes on real frames (measured on the DAWN clips), estimated-dashcam = with the larger "
                             "disagreement measured on the dash-cam clips, ground-truth = the oracle (an upper bound)")
    parser.add_argument("--moving-camera", type=float, default=0.0,
                        help="MOT17: put the static sequences behind a synthetic moving camera of this amplitude "
                             "(1 = sway by a tenth of the width, zoom by 10 %%), given to the tracker as moving-camera "
                             "sequences are; 0 = off")
    parser.add_argument("--frame-step", type=int, default=1,
                        help="MOT17: keep one frame in this many (a camera at that fraction of the frame rate)")
    parser.add_argument("--k", type=int, nargs="*", help="quality delays in frames (default 1..6; diagnose: 4)")
    parser.add_argument("--noise", default="calibrated", choices=NOISE_MODELS,
                        help="MOT17: the simulated detector streams: calibrated = measured on real detections "
                             "(detector_noise: MOT15's Faster R-CNN, YOLO11n's two streams on the DAWN clips), "
                             "constants = the hand-set SAFETY_STREAM / QUALITY_STREAM")
    parser.add_argument("--events", type=Path, default=Path("results/clip_even_fast/events_10fps.pkl"),
                        help="MOT17, calibrated: a recording of the DAWN clips of the even half (evaluate_clips "
                             "--save-events) to measure the quality stream against the safety stream; without it the "
                             "recorded ratios")
    parser.add_argument("--clip-events", default="results/clip_odd_events/events_10fps.pkl",
                        help="clips: a graph run's recording of the DAWN clips (evaluate_clips --save-events); the "
                             "odd (held-out) half by default")
    parser.add_argument("--no-peers", action="store_true",
                        help="do not run the peer trackers (SORT, ByteTrack, OC-SORT, BoT-SORT of Roboflow's trackers)")
    parser.add_argument("--speed-frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", default="results/benchmark_tracker", help="folder of the JSON and PNG")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if args.mot17_preset is None:
        args.mot17_preset = "mot15" if args.noise == "calibrated" else "tuned"
    if args.command == "diagnose" and "--seeds" not in (argv if argv is not None else sys.argv):
        args.seeds = 2
    mot17_config(args)  # a bad --set stops here, before anything runs
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    report = {}
    if args.command in ("all", "mot15"):
        report["mot15"] = benchmark_mot15(args)
    if args.command in ("all", "mot17"):
        report["mot17"] = benchmark_mot17(args)
    if args.command == "diagnose":
        report["diagnose"] = benchmark_diagnose(args)
    if args.command in ("all", "clips"):
        report["clips"] = benchmark_clips(args)
    if args.command in ("all", "speed"):
        report["speed"] = benchmark_speed(args)
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = quality_suffix(args.quality_period) + variant_suffix(args) if args.command != "speed" else ""
    path = out_dir / f"{args.command}{suffix}.json"
    path.write_text(json.dumps(report, indent=2, default=float))
    print(f"results: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
