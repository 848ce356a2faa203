"""
benchmark_quality: median time per quality-stream module for one 1280x720 frame on one core.

    benchmark_quality [--repeat N] [--warmup N] [--dawn PATH] [--output DIR]

Runs WEM, PEE, the three CAPE branches (DCP with the guided filter on and off, the 5-stage
derain, CLAHE) and EG-NMS on 100 boxes with ``cv2.setNumThreads(1)`` and one torch thread, and
prints each module's median (and p90) next to the paper's CPU figures (section 4.2: DCP 80 ms,
derain 64 ms, CLAHE 10-20 ms, EG-NMS 0.3 ms) and the project's goals (DCP <= 15, derain <= 15,
CLAHE <= 4, PEE <= 3, EG-NMS(100) <= 0.1 ms), PASS/MISS per row. Each branch runs on a real
DAWN frame of its condition (fog for WEM/PEE/DCP, rain for derain, snow for CLAHE) resized to
1280x720, or on a synthetic frame where DAWN is absent. Writes ``benchmark_quality.json`` and a
bar chart ``benchmark_quality.png`` to ``--output`` (results/benchmark_quality).
Other processes on the machine make times noisy: compare medians, rerun for ratios.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

import cv2
import numpy as np

from cadenet_common.detections import Detections
from cadenet_evaluation.results import write_json_and_figure

FRAME_SIZE = (1280, 720)  # (width, height)
EGNMS_BOXES = 100


def limit_threads(threads: int = 1) -> None:
    """One core for OpenCV and torch (imported only to set it, as the node does)."""
    cv2.setNumThreads(threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:
        pass


def benchmark_frames(dawn_root: pathlib.Path | None) -> tuple[dict, str]:
    """Return a 1280x720 frame per condition (DAWN's first readable image of it, else synthetic), and the source."""
    frames = {}
    if dawn_root is not None and dawn_root.is_dir():
        from cadenet_datasets.dawn import iter_samples, load_image

        for sample in iter_samples(dawn_root):
            if sample.condition in frames:
                continue
            try:
                frames[sample.condition] = cv2.resize(load_image(sample.image_path), FRAME_SIZE,
                                                      interpolation=cv2.INTER_AREA)
            except ValueError:
                continue
    if len(frames) == 4:
        return frames, f"DAWN ({dawn_root}), first image of each condition resized to 1280x720"
    return {condition: synthetic_frame(condition) for condition in ("fog", "rain", "sand", "snow")}, \
        "synthetic 1280x720 frames (DAWN not found)"


def synthetic_frame(condition: str, seed: int = 0) -> np.ndarray:
    """Return a textured scene, hazed for fog, streaked for rain, tinted for sand, brightened for snow."""
    rng = np.random.default_rng(seed)
    width, height = FRAME_SIZE
    scene = cv2.resize(rng.integers(0, 256, (45, 80, 3), np.uint8), FRAME_SIZE, interpolation=cv2.INTER_CUBIC)
    if condition == "fog":
        return cv2.addWeighted(scene, 0.35, np.full_like(scene, 210), 0.65, 0)
    if condition == "rain":
        frame = cv2.addWeighted(scene, 0.6, np.full_like(scene, 90), 0.4, 0)
        for x, y in zip(rng.integers(0, width, 3000), rng.integers(0, height - 40, 3000)):
            frame[y:y + 25, x] = 220
        return frame
    if condition == "sand":
        return cv2.addWeighted(scene, 0.4, np.full_like(scene, (60, 160, 200)), 0.6, 0)
    return cv2.addWeighted(scene, 0.4, np.full_like(scene, 230), 0.6, 0)


def random_detections(rng, count: int, width: int, height: int) -> Detections:
    """Boxes in clusters (so NMS has overlaps to resolve), 3 classes, scores in [0.25, 1]."""
    centres = rng.uniform((50, 50), (width - 50, height - 50), (max(1, count // 5), 2))
    xy = centres[rng.integers(0, len(centres), count)] + rng.normal(0, 8, (count, 2))
    size = rng.uniform(30, 160, (count, 2))
    boxes = np.concatenate([xy - size / 2, xy + size / 2], axis=1)
    return Detections(boxes=boxes, scores=rng.uniform(0.25, 1.0, count), class_ids=rng.integers(0, 3, count))


def time_call(function, repeat: int, warmup: int) -> np.ndarray:
    for _ in range(warmup):
        function()
    times = np.empty(repeat)
    for i in range(repeat):
        start = time.perf_counter()
        function()
        times[i] = time.perf_counter() - start
    return times


def module_cases(frames: dict):
    """(name, callable, paper figure text, paper ms for the chart or None, goal ms or None)."""
    from cadenet_quality.egnms import entropy_guided_nms
    from cadenet_quality.pee import reliability_map
    from cadenet_quality.wem import estimate_weather

    fog, rain, snow = frames["fog"], frames["rain"], frames["snow"]
    rmap = reliability_map(fog)
    rng = np.random.default_rng(0)
    safety = random_detections(rng, EGNMS_BOXES // 2, *FRAME_SIZE)
    quality = random_detections(rng, EGNMS_BOXES - EGNMS_BOXES // 2, *FRAME_SIZE)
    cases = [
        ("WEM", lambda: estimate_weather(fog), "-", None, None),
        ("PEE (grid + full-res upsample)", lambda: reliability_map(fog).full_resolution(), "-", None, 3.0),
    ]
    try:
        from cadenet_quality.cape import clahe_lab, dark_channel_dehaze, morphological_derain
    except ImportError as error:
        print(f"benchmark_quality: CAPE filters unavailable ({error}); their rows are skipped", file=sys.stderr)
    else:
        # The brightness gate is off so a dark frame cannot turn the DCP row into a CLAHE timing.
        cases += [
            ("DCP, guided filter on", lambda: dark_channel_dehaze(fog, 0.5, guided_filter=1, brightness_gate=0),
             "80 +- 21", 80.0, 15.0),
            ("DCP, guided filter off", lambda: dark_channel_dehaze(fog, 0.5, guided_filter=0, brightness_gate=0),
             "80 +- 21", 80.0, 15.0),
            ("derain (5 stages)", lambda: morphological_derain(rain, 0.5), "64 +- 29", 64.0, 15.0),
            ("CLAHE (sand/snow)", lambda: clahe_lab(snow, 0.5), "10-20", 15.0, 4.0),
        ]
    cases.append((f"EG-NMS ({EGNMS_BOXES} boxes)", lambda: entropy_guided_nms(safety, quality, rmap),
                  "0.3 +- 0.1", 0.3, 0.1))
    return cases


def bar_chart(rows: list[dict], title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [row["module"] for row in rows]
    y = np.arange(len(rows))
    figure, axes = plt.subplots(figsize=(9, 0.6 * len(rows) + 1.8))
    axes.barh(y - 0.2, [row["median_ms"] for row in rows], 0.4, label="ours (median, 1 core)", color="tab:blue")
    paper = [row["paper_ms"] if row["paper_ms"] is not None else 0.0 for row in rows]
    axes.barh(y + 0.2, paper, 0.4, label="paper (CPU)", color="tab:gray")
    for i, row in enumerate(rows):
        if row["goal_ms"] is not None:
            axes.plot([row["goal_ms"]] * 2, [i - 0.45, i + 0.45], color="tab:red", lw=2,
                      label="goal" if i == next(j for j, r in enumerate(rows) if r["goal_ms"]) else None)
    axes.set_yticks(y, names)
    axes.invert_yaxis()
    axes.set_xscale("log")
    axes.set_xlabel("ms per 1280x720 frame (log scale)")
    axes.set_title(title, fontsize=10)
    axes.legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    return figure


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=50, help="timed calls per module (default 50)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed calls first (default 5)")
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/benchmark_quality"))
    args = parser.parse_args(argv)
    if args.repeat < 1 or args.warmup < 0:
        parser.error("--repeat must be >= 1 and --warmup >= 0")
    limit_threads(1)
    from cadenet_datasets.dawn import default_dawn_root

    frames, source = benchmark_frames(args.dawn or default_dawn_root())
    print(f"frames: {source}; cv2 threads {cv2.getNumThreads()}; {args.repeat} timed calls after "
          f"{args.warmup} warm-up calls")
    from tqdm import tqdm

    rows = []
    for name, function, paper_text, paper_ms, goal_ms in tqdm(module_cases(frames), desc="modules", unit="module"):
        times = time_call(function, args.repeat, args.warmup) * 1e3
        median = float(np.median(times))
        verdict = "-" if goal_ms is None else ("PASS" if median <= goal_ms else "MISS")
        rows.append({"module": name, "median_ms": median, "p90_ms": float(np.percentile(times, 90)),
                     "paper_cpu_ms": paper_text, "paper_ms": paper_ms, "goal_ms": goal_ms, "verdict": verdict})
    print(f"\n{'module':<32}{'median ms':>11}{'p90 ms':>9}{'paper CPU ms':>14}{'goal ms':>9}  verdict")
    for row in rows:
        goal = "-" if row["goal_ms"] is None else f"<= {row['goal_ms']:g}"
        print(f"{row['module']:<32}{row['median_ms']:>11.3f}{row['p90_ms']:>9.3f}{row['paper_cpu_ms']:>14}"
              f"{goal:>9}  {row['verdict']}")
    report = {"frame_source": source, "frame_size": list(FRAME_SIZE), "repeat": args.repeat, "warmup": args.warmup,
              "cv2_threads": cv2.getNumThreads(), "rows": rows,
              "paper_reference": "CADENet section 4.2: i5-12450H CPU, 5 warm-up + 100 timed calls"}
    figure = bar_chart(rows, "Quality-stream modules, 1280x720, one core: ours vs the paper's CPU figures")
    json_path, png_path = write_json_and_figure(args.output, "benchmark_quality", report, figure)
    print(f"wrote {json_path} and {png_path}")
    misses = [row["module"] for row in rows if row["verdict"] == "MISS"]
    if misses:
        print(f"goals missed: {', '.join(misses)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
