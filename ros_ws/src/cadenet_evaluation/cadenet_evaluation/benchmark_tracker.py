"""
benchmark_tracker: the KTT measured on MOT ground truth, on a two-stream MOT17 set-up, and for speed.

Subcommands (``all`` runs the three in turn):

``mot15``  SORT's own Faster R-CNN detections of TUD-Campus and TUD-Stadtmitte (``$CADENET_SHARED/mot/
           MOT15/<seq>/det/det.txt``) at 25 fps stamps, scored with motmetrics (IoU >= 0.5) per sequence
           and combined, for the tuned, paper and SORT-equivalent presets, next to SORT's published numbers.
``mot17``  A two-stream input built from MOT17 ground truth (see :func:`perturb`): a safety stream with
           missed boxes, jitter and false positives, and a higher-recall quality stream delivered k frames
           late, stamped with its source frame; MOTA/IDF1 per late-fusion method for each k, a PNG of
           IDF1 vs k and a JSON of every number under ``results/benchmark_tracker/``.
``speed``  Tracker updates per second with 20 live tracks, pinned to one CPU core.
"""
from __future__ import annotations

import argparse
import configparser
from dataclasses import asdict, dataclass, replace
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

from cadenet_common.detections import Detections
from cadenet_evaluation.results import write_json_and_figure
from cadenet_tracker.tracker import make_config, PRESETS, TemporalTracker, TrackerConfig

MOT15_SEQUENCES = ("TUD-Campus", "TUD-Stadtmitte")
MOT15_FPS = 25.0  # both TUD sequences (MOTChallenge seqinfo)
MOT17_SEQUENCES = ("MOT17-02", "MOT17-04", "MOT17-05", "MOT17-09")
METRICS = ("mota", "idf1", "num_switches", "num_false_positives", "num_misses", "recall", "precision")
METRIC_NAMES = {"mota": "MOTA", "idf1": "IDF1", "num_switches": "IDsw", "num_false_positives": "FP",
                "num_misses": "FN", "recall": "recall", "precision": "precision"}
PUBLISHED = {  # SORT's README / paper with these very detections (MOT devkit)
    "SORT, TUD-Campus (published)": {"mota": 0.627, "num_switches": 6, "num_false_positives": 15,
                                     "num_misses": 113, "recall": 0.685, "precision": 0.943},
    "SORT defaults, both (published)": {"mota": 0.696, "idf1": 0.705, "num_switches": 16},
}
GOAL_MOT15 = {"mota": 0.74, "idf1": 0.78, "num_switches": 8}
GOAL_K4_IDF1_LOSS = 0.01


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


def read_mot_rows(path: Path) -> np.ndarray:
    rows = np.loadtxt(path, delimiter=",", ndmin=2)
    return rows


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
                    int(seq["imHeight"]), ground_truth)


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

def run_tracker(sequence: Sequence, config: TrackerConfig, safety: dict, quality: dict | None = None,
                delay: int = 0) -> dict:
    """
    Tracks per frame (frame -> (ids, xyxy boxes)).

    Frame f is stamped (f - 1) / fps; the quality detections of frame f are handed to the tracker just before the safety
    update of frame f + delay.
    """
    tracker = TemporalTracker(config)
    empty = Detections.empty()
    out = {}
    for frame in range(1, sequence.frames + 1):
        if quality is not None and frame - delay >= 1:
            source = frame - delay
            tracker.add_late((source - 1) / sequence.fps, quality.get(source, empty))
        tracks = tracker.update((frame - 1) / sequence.fps, safety.get(frame, empty))
        out[frame] = (tracks.ids.copy(), tracks.boxes.copy())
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
    print("\nMOT15, SORT's Faster R-CNN detections, 25 fps stamps, motmetrics IoU >= 0.5")
    print(header_row())
    for label, values in PUBLISHED.items():
        print(format_row(label, values))
    for preset, table in results.items():
        for row, values in table.items():
            print(format_row(f"{preset}: {'both' if row == 'OVERALL' else row}", values))
    if len(sequences) == len(MOT15_SEQUENCES):
        for preset in presets:
            overall = results[preset]["OVERALL"]
            met = (overall["mota"] >= GOAL_MOT15["mota"] and overall["idf1"] >= GOAL_MOT15["idf1"]
                   and overall["num_switches"] <= GOAL_MOT15["num_switches"])
            print(f"goal (both: MOTA >= 74, IDF1 >= 78, IDsw <= 8), {preset:>6}: MOTA {100 * overall['mota']:.1f}, "
                  f"IDF1 {100 * overall['idf1']:.1f}, IDsw {int(overall['num_switches'])}: "
                  f"{'MET' if met else 'MISSED'}")
    return {"sequences": [s.name for s in sequences], "results": results, "published": PUBLISHED,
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


def perturb(sequence: Sequence, model: StreamModel, rng: np.random.Generator) -> dict:
    """
    Return a simulated detector stream.

    Each GT box is missed with probability ``miss + miss_occluded * (1 - visibility)``, the kept ones jittered, and
    Poisson(false_positives) boxes per frame added at uniform positions with sizes drawn from that frame's GT boxes.
    frame -> Detections (person).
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
                                class_ids=np.zeros(len(b) + n_false, np.int32))
    return out


def benchmark_mot17(args) -> dict:
    mm = import_motmetrics()
    root = shared_root() / "mot"
    names = [s for s in (args.sequences or MOT17_SEQUENCES) if s.startswith("MOT17")]
    sequences = load_sequences(root, names, load_mot17, "gt/gt.txt + seqinfo.ini")
    if not sequences:
        print(f"[mot17] skipped: no MOT17 ground truth under {root}")
        return {}
    ks = args.k or [1, 2, 3, 4, 5, 6]
    base = make_config(args.mot17_preset)
    seeds = [args.seed + i for i in range(args.seeds)]

    def quality_frames(k: int):
        # Every frame (a pipelined quality stream), or, with --quality-period 0, one frame in k: the
        # paper's Thread Q, busy k frame periods per frame, always taking the newest one.
        period = args.quality_period or max(k, 1)
        return lambda frame: frame % period == 0

    # (label, method, k, quality delay, which quality frames); on time = delay 0, same frames as for k.
    on_time_keys = sorted({args.quality_period or k for k in ks})
    runs = [("safety only", "ignore", 0, None, None)]
    runs += [(f"ignore k={max(ks)}", "ignore", max(ks), max(ks), quality_frames(max(ks)))]
    runs += [(on_time_label(args.quality_period, k), "history", k, 0, quality_frames(k))
             for k in (on_time_keys if args.quality_period else ks)]
    for k in ks:
        runs += [(f"projection k={k}", "projection", k, k, quality_frames(k)),
                 (f"history k={k}", "history", k, k, quality_frames(k))]
    from tqdm import tqdm
    per_seed = {label: [] for label, *_ in runs}
    progress = tqdm(total=len(runs) * len(seeds) * len(sequences), desc="mot17 tracker runs", disable=args.quiet)
    for seed in seeds:
        streams = {}
        for i, seq in enumerate(sequences):
            # One generator per seed, sequence and stream, so a subset of sequences gives the same streams.
            streams[seq.name] = (perturb(seq, SAFETY_STREAM, np.random.default_rng([seed, i, 1])),
                                 perturb(seq, QUALITY_STREAM, np.random.default_rng([seed, i, 2])))
        for label, mode, k, delay, keep in runs:
            config = replace(base, late_fusion=mode)
            accs = []
            for seq in sequences:
                safety, quality = streams[seq.name]
                if delay is not None:
                    quality = {f: d for f, d in quality.items() if keep(f)}
                hyp = run_tracker(seq, config, safety, None if delay is None else quality, delay=delay or 0)
                accs.append(accumulate(mm, seq, hyp))
                progress.update()
            per_seed[label].append(score(mm, accs, [s.name for s in sequences])["OVERALL"])
    progress.close()
    results = {label: {m: float(np.mean([r[m] for r in rows])) for m in METRICS} for label, rows in per_seed.items()}
    print(f"\nMOT17 two-stream ({', '.join(s.name for s in sequences)}; seeds {seeds}, mean; preset "
          f"{args.mot17_preset}; quality stream: {quality_frames_text(args.quality_period)})")
    print(f"  safety  {SAFETY_STREAM}\n  quality {QUALITY_STREAM}")
    print(header_row())
    for label, values in results.items():
        print(format_row(label, values))
    verdict = {}
    for k in ks:
        on_time = results[on_time_label(args.quality_period, k)]["idf1"]
        best = max(("projection", "history"), key=lambda m: results[f"{m} k={k}"]["idf1"])
        losses = [a["idf1"] - b["idf1"] for a, b in zip(per_seed[on_time_label(args.quality_period, k)],
                                                        per_seed[f"{best} k={k}"])]
        verdict[k] = {"best": best, "idf1_loss": on_time - results[f"{best} k={k}"]["idf1"],
                      "idf1_loss_per_seed": losses}
        per_seed_text = ", ".join(f"{100 * v:.2f}" for v in losses)
        print(f"k={k}: best {best}, IDF1 {100 * results[f'{best} k={k}']['idf1']:.1f} vs on time {100 * on_time:.1f}: "
              f"loss {100 * verdict[k]['idf1_loss']:.2f} points (per seed {per_seed_text})")
    if 4 in verdict:
        met = verdict[4]["idf1_loss"] <= GOAL_K4_IDF1_LOSS
        print(f"goal: with k = 4 the best method loses <= 1 IDF1 point vs on time -> "
              f"{100 * verdict[4]['idf1_loss']:.2f}: {'MET' if met else 'MISSED'}")
    report = {"sequences": [s.name for s in sequences], "seeds": seeds, "k": ks, "quality_period": args.quality_period,
              "results": results, "per_seed": per_seed, "verdict": verdict, "preset": args.mot17_preset,
              "config": asdict(base), "safety_stream": asdict(SAFETY_STREAM), "quality_stream": asdict(QUALITY_STREAM)}
    name = f"mot17_idf1_vs_k{quality_suffix(args.quality_period)}"
    _, png = write_json_and_figure(Path(args.output), name, report, plot_mot17(results, ks, args.quality_period))
    print(f"plot: {png} (its numbers: {name}.json)")
    return report


def on_time_label(quality_period: int, k: int) -> str:
    return "on time (k=0)" if quality_period else f"on time, one in {k} (k=0)"


def quality_frames_text(quality_period: int) -> str:
    return {0: "one frame in k", 1: "every frame"}.get(quality_period, f"one frame in {quality_period}")


def quality_suffix(quality_period: int) -> str:
    return "" if quality_period == 1 else "_one_in_k" if quality_period == 0 else f"_one_in_{quality_period}"


def plot_mot17(results: dict, ks: list, quality_period: int):
    """IDF1 and MOTA vs k per method, with the on-time, ignored and safety-only references."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for axis, metric in zip(axes, ("idf1", "mota")):
        for method, style in (("history", "o-"), ("projection", "s-")):
            axis.plot(ks, [100 * results[f"{method} k={k}"][metric] for k in ks], style, label=method)
        on_time = [100 * results[on_time_label(quality_period, k)][metric] for k in ks]
        axis.plot(ks, on_time, "k--", label="same stream on time (k=0)")
        axis.axhline(100 * results[f"ignore k={max(ks)}"][metric], color="tab:red", ls="-.", label="ignored")
        axis.axhline(100 * results["safety only"][metric], color="gray", ls=":", label="safety only")
        axis.set_xlabel("quality stream delay k (frames)")
        axis.set_ylabel(METRIC_NAMES[metric] + " (%)")
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    figure.suptitle("KTT late-fusion methods, two-stream MOT17 simulated from ground truth (quality stream: "
                    f"{quality_frames_text(quality_period)})")
    figure.tight_layout()
    return figure


# --------------------------------------------------------------------------- (c) speed

def synthetic_scene(n_objects: int, frames: int, rng: np.random.Generator, fps: float = 30.0) -> np.ndarray:
    """Return the true xyxy boxes (frames, n, 4) of n boxes moving at constant velocity, bouncing in 1920x1080."""
    size = np.c_[rng.uniform(30, 80, n_objects), rng.uniform(60, 200, n_objects)]
    position = rng.uniform([0, 0], [1920 - 80, 1080 - 200], (n_objects, 2))
    velocity = rng.uniform(-150, 150, (n_objects, 2))
    out = np.zeros((frames, n_objects, 4))
    for i in range(frames):
        position += velocity / fps
        bounce = (position < 0) | (position + size > [1920, 1080])
        velocity[bounce] *= -1
        out[i] = np.c_[position, position + size]
    return out


def jittered(boxes: np.ndarray, jitter_px: float, rng: np.random.Generator) -> list:
    """Return detections of every box of every frame, with Gaussian corner jitter."""
    return [Detections(boxes=b + rng.normal(0, jitter_px, b.shape), scores=rng.uniform(0.6, 1.0, len(b)),
                       class_ids=np.zeros(len(b), np.int32)) for b in boxes]


def benchmark_speed(args) -> dict:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
        pinned = True
    except (AttributeError, OSError):
        pinned = False
    rng = np.random.default_rng(args.seed)
    fps = 30.0
    frames = args.speed_frames
    truth = synthetic_scene(20, frames, rng, fps)
    scene, quality = jittered(truth, 1.5, rng), jittered(truth, 0.75, rng)
    results = {}
    cases = [("safety only (tuned)", "tuned", None), ("quality k=4, history", "tuned", "history"),
             ("quality k=4, projection", "tuned", "projection"), ("paper preset, safety only", "paper", None)]
    from tqdm import tqdm
    for label, preset, mode in tqdm(cases, desc="speed", disable=args.quiet):
        rates = []
        for _ in range(args.repeats):
            config = make_config(preset, **({"late_fusion": mode} if mode else {}))
            tracker = TemporalTracker(config)
            live = []
            start = time.perf_counter()
            for i, detections in enumerate(scene):
                if mode and i >= 4:
                    tracker.add_late((i - 4) / fps, quality[i - 4])
                live.append(len(tracker.update(i / fps, detections)))
            rates.append(frames / (time.perf_counter() - start))
        results[label] = {"updates_per_s_median": float(np.median(rates)), "rates": rates,
                          "mean_live_tracks": float(np.mean(live[10:]))}
    print(f"\nspeed: {frames} frames x {args.repeats} repeats, 20 objects, "
          f"{'one core (sched_setaffinity)' if pinned else 'unpinned'}")
    for label, values in results.items():
        print(f"  {label:<28} {values['updates_per_s_median']:8.0f} updates/s "
              f"(median; {values['mean_live_tracks']:.1f} live tracks reported)")
    rate = results["safety only (tuned)"]["updates_per_s_median"]
    print(f"goal: >= 1,000 updates/s with 20 live tracks -> {rate:.0f}: {'MET' if rate >= 1000 else 'MISSED'}")
    return {"pinned_one_core": pinned, "frames": frames, "results": results}


# --------------------------------------------------------------------------- main

def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog="benchmark_tracker", description=__doc__.split("\n\n")[0])
    parser.add_argument("command", nargs="?", default="all", choices=("all", "mot15", "mot17", "speed"))
    parser.add_argument("--sequences", nargs="*", help="sequence names (MOT15 and/or MOT17-xx)")
    parser.add_argument("--presets", nargs="*", choices=sorted(PRESETS), help="MOT15 presets (default all)")
    parser.add_argument("--mot17-preset", default="tuned", choices=sorted(PRESETS),
                        help="tracker preset of the MOT17 runs (late_fusion set per method)")
    parser.add_argument("--seed", type=int, default=0, help="first seed of the MOT17 perturbation; speed scene seed")
    parser.add_argument("--seeds", type=int, default=3, help="MOT17: number of seeds (seed, seed+1, ...), averaged")
    parser.add_argument("--quality-period", type=int, default=1,
                        help="MOT17: the quality stream covers one frame in this many; 0 = one in k (the paper's "
                             "Thread Q, busy k frames per frame)")
    parser.add_argument("--k", type=int, nargs="*", help="quality delays in frames (default 1..6)")
    parser.add_argument("--speed-frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", default="results/benchmark_tracker", help="folder of the JSON and PNG")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    report = {}
    if args.command in ("all", "mot15"):
        report["mot15"] = benchmark_mot15(args)
    if args.command in ("all", "mot17"):
        report["mot17"] = benchmark_mot17(args)
    if args.command in ("all", "speed"):
        report["speed"] = benchmark_speed(args)
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{args.command}{quality_suffix(args.quality_period) if args.command != 'speed' else ''}.json"
    path.write_text(json.dumps(report, indent=2, default=float))
    print(f"results: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
