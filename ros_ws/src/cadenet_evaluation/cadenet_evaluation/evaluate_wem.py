"""
evaluate_wem: the WEM heuristic's accuracy on DAWN (labels from the folder), next to the paper's Table I.

    evaluate_wem [--dawn PATH] [--limit N] [--analysis-width PX] [--include-clear] [--output DIR]

Prints per condition N / correct / accuracy / primary error beside the paper's numbers (overall
40.4 % on the same 1,027 images), and how often each rule fired; writes the confusion matrix as
``confusion.png`` and everything as ``evaluate_wem.json`` in ``--output`` (results/evaluate_wem).
Images OpenCV cannot decode are counted and left out. DAWN: Kenk and Hassaballah, 2020,
arXiv:2008.05402.
"""
from __future__ import annotations

import argparse
import collections
import pathlib
import sys
import time

import numpy as np

from cadenet_common.conditions import CONDITIONS, CONDITIONS_WITH_CLEAR
from cadenet_datasets.dawn import default_dawn_root, iter_samples, load_image
from cadenet_evaluation.results import write_json_and_figure
from cadenet_quality.wem import estimate_weather, WemConfig

# The paper's Table I: condition -> (N, correct, primary error).
PAPER_TABLE_I = {
    "snow": (204, 198, "---"),
    "sand": (323, 150, "predicted snow"),
    "rain": (200, 41, "predicted snow (77%)"),
    "fog": (300, 26, "predicted snow (80%)"),
}
PAPER_OVERALL = (1027, 415)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (0 = all)")
    parser.add_argument("--analysis-width", type=int, default=WemConfig().analysis_width,
                        help="px the frame is downscaled to for the features (0 = full resolution)")
    parser.add_argument("--include-clear", action="store_true", help="let WEM answer 'clear' too")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/evaluate_wem"))
    return parser.parse_args(argv)


def primary_error(row: dict, truth: str, total: int) -> str:
    wrong = {label: n for label, n in row.items() if label != truth and n}
    if not wrong:
        return "---"
    label = max(wrong, key=wrong.get)
    return f"predicted {label} ({100.0 * wrong[label] / total:.0f}%)"


def evaluate(samples, config: WemConfig, progress=None):
    """Confusion counts {truth: {predicted: n}}, rule counts, per-image times, unreadable paths."""
    labels = CONDITIONS_WITH_CLEAR if config.include_clear else CONDITIONS
    confusion = {truth: dict.fromkeys(labels, 0) for truth in CONDITIONS}
    rules = {truth: collections.Counter() for truth in CONDITIONS}
    times, unreadable = [], []
    for sample in samples:
        if progress is not None:
            progress.update(1)
        try:
            image = load_image(sample.image_path)
        except ValueError:
            unreadable.append(str(sample.image_path))
            continue
        start = time.perf_counter()
        estimate = estimate_weather(image, config)
        times.append(time.perf_counter() - start)
        confusion[sample.condition][estimate.condition] += 1
        rules[sample.condition][estimate.rule] += 1
    return confusion, rules, times, unreadable


def confusion_figure(confusion: dict, labels, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    matrix = np.array([[confusion[t][p] for p in labels] for t in CONDITIONS], float)
    shares = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    figure, axes = plt.subplots(figsize=(1.3 * len(labels) + 2, 4.5))
    axes.imshow(shares, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(CONDITIONS)):
        for j in range(len(labels)):
            axes.text(j, i, f"{int(matrix[i, j])}\n{100 * shares[i, j]:.0f}%", ha="center", va="center",
                      color="white" if shares[i, j] > 0.5 else "black", fontsize=9)
    axes.set_xticks(range(len(labels)), labels)
    axes.set_yticks(range(len(CONDITIONS)), CONDITIONS)
    axes.set_xlabel("WEM prediction")
    axes.set_ylabel("DAWN folder label")
    axes.set_title(title, fontsize=10)
    figure.tight_layout()
    return figure


def main(argv=None) -> int:
    args = parse_args(argv)
    root = args.dawn or default_dawn_root()
    if not root.is_dir():
        print(f"evaluate_wem: DAWN not found at {root}; pass --dawn PATH or set $CADENET_SHARED", file=sys.stderr)
        return 2
    config = WemConfig(analysis_width=args.analysis_width, include_clear=args.include_clear)
    samples = [s for s in iter_samples(root) if s.condition in CONDITIONS]
    if args.limit > 0:
        per_condition = collections.defaultdict(list)
        for sample in samples:
            per_condition[sample.condition].append(sample)
        samples = [s for c in CONDITIONS for s in per_condition[c][: args.limit]]
    if not samples:
        print(f"evaluate_wem: no DAWN images under {root}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    with tqdm(total=len(samples), desc="WEM on DAWN", unit="img") as progress:
        confusion, rules, times, unreadable = evaluate(samples, config, progress)

    labels = list(next(iter(confusion.values())))
    rows, total_n, total_correct = [], 0, 0
    print(f"\nWEM heuristic accuracy on DAWN ({root}), analysis width {args.analysis_width or 'full'} px")
    print(f"{'cond':<6}{'N':>6}{'correct':>9}{'acc':>8}  {'primary error':<24}| paper: {'N':>4}{'correct':>9}"
          f"{'acc':>8}  primary error")
    for truth in ("snow", "sand", "rain", "fog"):
        row = confusion[truth]
        n = sum(row.values())
        correct = row[truth]
        total_n += n
        total_correct += correct
        paper_n, paper_correct, paper_error = PAPER_TABLE_I[truth]
        error = primary_error(row, truth, n)
        accuracy = correct / n if n else float("nan")
        rows.append({"condition": truth, "n": n, "correct": correct, "accuracy": accuracy,
                     "primary_error": error, "rules_fired": dict(rules[truth]), "predicted": row,
                     "paper": {"n": paper_n, "correct": paper_correct, "accuracy": paper_correct / paper_n,
                               "primary_error": paper_error}})
        print(f"{truth:<6}{n:>6}{correct:>9}{100 * accuracy:>7.1f}%  {error:<24}| {'':7}{paper_n:>4}"
              f"{paper_correct:>9}{100 * paper_correct / paper_n:>7.1f}%  {paper_error}")
    overall = total_correct / total_n if total_n else float("nan")
    print(f"{'all':<6}{total_n:>6}{total_correct:>9}{100 * overall:>7.1f}%  {'':<24}| {'':7}{PAPER_OVERALL[0]:>4}"
          f"{PAPER_OVERALL[1]:>9}{100 * PAPER_OVERALL[1] / PAPER_OVERALL[0]:>7.1f}%")
    print("rules fired (fog / haze -> fog, rain, fallback -> sand or snow):")
    for row in rows:
        print(f"  {row['condition']:<5} " + ", ".join(f"{k} {v}" for k, v in sorted(row["rules_fired"].items())))
    if unreadable:
        print(f"left out {len(unreadable)} image(s) OpenCV cannot decode: {', '.join(unreadable)}")
    median_ms = 1e3 * float(np.median(times)) if times else float("nan")
    print(f"WEM median time per image: {median_ms:.2f} ms")

    report = {"dawn": str(root), "analysis_width": args.analysis_width, "include_clear": args.include_clear,
              "limit_per_condition": args.limit, "labels": labels, "rows": rows,
              "overall": {"n": total_n, "correct": total_correct, "accuracy": overall},
              "paper_overall": {"n": PAPER_OVERALL[0], "correct": PAPER_OVERALL[1],
                                "accuracy": PAPER_OVERALL[1] / PAPER_OVERALL[0]},
              "unreadable": unreadable, "median_time_ms": median_ms,
              "citation": "DAWN: Kenk and Hassaballah, 2020, arXiv:2008.05402"}
    figure = confusion_figure(confusion, labels, f"WEM on DAWN: {100 * overall:.1f}% overall "
                                                 f"(paper Table I: 40.4%)")
    json_path, png_path = write_json_and_figure(args.output, "evaluate_wem", report, figure, "confusion")
    print(f"wrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
