"""
evaluate_weather: weather classification accuracy on DAWN for each available classifier.

    evaluate_weather [--dawn PATH] [--limit N] [--backbone NAME] [--descriptor NAME] [--weather-k K]
                     [--temperature T] [--duplicate-threshold S] [--clip-weights PATH | --clip-pretrained TAG]
                     [--output DIR] [--cache-dir DIR]

Classifiers (labels: DAWN's folder, fog / rain / sand / snow):
- ``knn``: the experience node's k-NN weather vote (cadenet_experience.knn.knn_query, on an
  in-memory SED holding every DAWN image's ``--descriptor``, default ``weather``) with
  leave-one-out: no image is its own neighbour.
- ``knn_no_duplicates``: the same, but every image at cosine similarity >= the duplicate
  threshold (0.95) to the query is left out too, the similarity of the backbone's penultimate
  embedding whatever the descriptor (so the rows of different descriptors leave out the same
  images; the ``physics`` descriptor, which has no network, uses its own). DAWN holds
  near-identical frames of the same scenes; they make plain leave-one-out optimistic, this row
  shows by how much. ``evaluate_descriptors`` compares the descriptors.
- ``ridge probe``: reference only, not a classifier of the node: a supervised linear classifier on
  the same embeddings (exact leave-one-out); it shows how much of the gap is the features'.
- ``clip``: CLIP zero-shot with the node's default prompts, when weights are given (none exist
  on the offline machines; the reason is printed). Its "clear" answers count as errors.

Prints per-condition accuracy, the overall accuracy against the paper's heuristic (40.4 %) and
the project's goal (>= 95 % overall, >= 90 % every condition), each confusion matrix, and an
accuracy grid over weather_k x temperature (the node's defaults come from it). Writes
``evaluate_weather.json`` (with the k-NN label of every image under "predictions") and
``confusion.png`` to ``--output`` (results/evaluate_weather).
Embeddings are cached (results/cache), so a rerun takes seconds. DAWN: Kenk and Hassaballah,
2020, arXiv:2008.05402.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_experience.dawn_embeddings import add_dawn_arguments, embed_dawn, root_and_embedder
from cadenet_experience.knn import DEFAULT_K, DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K, knn_query, vote_matrix

PAPER_HEURISTIC_ACCURACY = 0.404   # Table I, 415 / 1027
GOAL_OVERALL, GOAL_PER_CONDITION = 0.95, 0.90
GRID_K = (1, 3, 5, 10, 20, 40)
GRID_TEMPERATURE = (0.01, 0.02, 0.05, 0.1, 1.0)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_dawn_arguments(parser)
    parser.add_argument("--weather-k", type=int, default=DEFAULT_WEATHER_K, help="neighbours voting on the weather")
    parser.add_argument("--temperature", type=float, default=DEFAULT_TEMPERATURE, help="vote softmax temperature")
    parser.add_argument("--duplicate-threshold", type=float, default=0.95,
                        help="cosine similarity at or above which two DAWN images count as the same scene")
    parser.add_argument("--clip-weights", default="", help="CLIP checkpoint file")
    parser.add_argument("--clip-pretrained", default="", help="open_clip pretrained tag, e.g. openai")
    parser.add_argument("--clip-model", default="ViT-B-32")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/evaluate_weather"))
    return parser.parse_args(argv)


def confusion_counts(truth, predicted, rows, columns) -> np.ndarray:
    matrix = np.zeros((len(rows), len(columns)), np.int64)
    row_index = {c: i for i, c in enumerate(rows)}
    column_index = {c: i for i, c in enumerate(columns)}
    for t, p in zip(truth, predicted):
        matrix[row_index[t], column_index[p]] += 1
    return matrix


def summarise(name: str, truth, predicted, rows, columns) -> dict:
    matrix = confusion_counts(truth, predicted, rows, columns)
    per_condition = {}
    for i, condition in enumerate(rows):
        n = int(matrix[i].sum())
        correct = int(matrix[i, columns.index(condition)]) if condition in columns else 0
        per_condition[condition] = {"n": n, "correct": correct, "accuracy": correct / n if n else float("nan")}
    n = int(matrix.sum())
    correct = sum(v["correct"] for v in per_condition.values())
    overall = correct / n if n else float("nan")
    goal_met = bool(overall >= GOAL_OVERALL and all(v["accuracy"] >= GOAL_PER_CONDITION
                                                    for v in per_condition.values() if v["n"]))
    return {"name": name, "rows": list(rows), "columns": list(columns), "confusion": matrix.tolist(),
            "per_condition": per_condition, "n": n, "correct": correct, "accuracy": overall, "goal_met": goal_met}


def print_summary(summary: dict) -> None:
    print(f"\n{summary['name']}: {100 * summary['accuracy']:.1f}% overall ({summary['correct']}/{summary['n']}); "
          f"paper heuristic {100 * PAPER_HEURISTIC_ACCURACY:.1f}%; goal >= {100 * GOAL_OVERALL:.0f}% overall and "
          f">= {100 * GOAL_PER_CONDITION:.0f}% each: {'MET' if summary['goal_met'] else 'MISSED'}")
    for condition, row in summary["per_condition"].items():
        mark = "" if row["accuracy"] >= GOAL_PER_CONDITION else "  (< 90%)"
        print(f"  {condition:<6}{row['n']:>5}{row['correct']:>6}{100 * row['accuracy']:>7.1f}%{mark}")
    columns = summary["columns"]
    print("  confusion (rows: DAWN label, columns: predicted)")
    print("  " + " " * 7 + "".join(f"{c:>7}" for c in columns))
    for condition, counts in zip(summary["rows"], summary["confusion"]):
        print(f"  {condition:<7}" + "".join(f"{v:>7}" for v in counts))


def in_memory_sed(embeddings, conditions):
    """Every DAWN embedding in a RAM-only SED (the evaluation never touches the user's file)."""
    from cadenet_common.conditions import SOURCE_GROUND_TRUTH
    from cadenet_experience.sed import SceneEmbeddingDatabase, SceneEntry

    database = SceneEmbeddingDatabase(":memory:", "evaluation", embeddings.shape[1],
                                      max_entries=max(1, len(embeddings)))
    ids = database.append_many([SceneEntry(vector, str(condition), SOURCE_GROUND_TRUTH)
                                for vector, condition in zip(embeddings, conditions)])
    return database, ids


def knn_predictions(embeddings, conditions, weather_k, temperature, duplicate_threshold=None,
                    duplicate_embeddings=None):
    """
    Leave-one-out k-NN labels through the node's own query; and the near-duplicate counts.

    With ``duplicate_threshold``, the images at cosine >= it to the query are left out too, the
    cosine of ``duplicate_embeddings`` (e.g. ``DawnEmbeddings.scene_embeddings``) if given, else
    of ``embeddings``.
    """
    database, ids = in_memory_sed(embeddings, conditions)
    basis = embeddings if duplicate_embeddings is None else np.asarray(duplicate_embeddings, np.float32)
    similarities = basis @ basis.T
    predictions, duplicates = [], []
    from tqdm import tqdm

    label = "k-NN leave-one-out" + (" without near-duplicates" if duplicate_threshold else "")
    for i in tqdm(range(len(embeddings)), desc=label, unit="img", leave=False):
        exclude = [ids[i]]
        if duplicate_threshold is not None:
            same_scene = np.flatnonzero(similarities[i] >= duplicate_threshold)
            duplicates.append(int(len(same_scene) - 1))
            exclude = [ids[j] for j in same_scene] + exclude
        result = knn_query(database, embeddings[i], k=DEFAULT_K, weather_k=weather_k, temperature=temperature,
                           candidates=CONDITIONS, exclude_ids=exclude)
        predictions.append(result.estimate.condition)
    database.close()
    return predictions, duplicates


def ridge_probe_predictions(embeddings, conditions, rows, regularisation: float = 0.1) -> list[str]:
    """
    Predict by leave-one-out with a reference, not the stream's classifier.

    A SUPERVISED linear classifier (ridge regression on one-hot labels) on the same embeddings, exact leave-one-out in
    closed form (residual / (1 - hat diagonal)). Where it is not much better than the k-NN, the features, not the k-NN,
    limit the accuracy.
    """
    features = embeddings - embeddings.mean(axis=0)
    targets = np.eye(len(rows))[[rows.index(c) for c in conditions]]
    targets -= targets.mean(axis=0)
    gram = features @ features.T
    hat = gram @ np.linalg.inv(gram + regularisation * np.eye(len(gram)))
    leverage = np.diag(hat)[:, None]
    held_out = (hat @ targets - leverage * targets) / (1.0 - leverage)
    return [rows[i] for i in held_out.argmax(axis=1)]


def vote_grid(embeddings, conditions) -> dict:
    """LOO accuracy for each (weather_k, temperature), with the same vote the node uses."""
    similarities = (embeddings @ embeddings.T).astype(np.float64)
    np.fill_diagonal(similarities, -np.inf)
    codes = np.array([CONDITIONS.index(c) for c in conditions])
    grid = {}
    for k in GRID_K:
        for temperature in GRID_TEMPERATURE:
            predicted = vote_matrix(similarities, codes, len(CONDITIONS), k, temperature).argmax(axis=1)
            grid[f"k={k},T={temperature}"] = float(np.mean(predicted == codes))
    return grid


def print_grid(grid: dict) -> None:
    print("\nk-NN leave-one-out accuracy (%) by weather_k (rows) and temperature T (columns):")
    print("       " + "".join(f"{t:>8}" for t in GRID_TEMPERATURE))
    for k in GRID_K:
        print(f"  {k:<5}" + "".join(f"{100 * grid[f'k={k},T={t}']:>8.1f}" for t in GRID_TEMPERATURE))


def clip_predictions(args, samples_root, names):
    from tqdm import tqdm

    from cadenet_common.dawn import load_image
    from cadenet_experience.clip_weather import DEFAULT_PROMPTS, load_clip

    classifier = load_clip(DEFAULT_PROMPTS, args.clip_model, args.clip_pretrained, args.clip_weights)
    predictions = []
    for name in tqdm(names, desc="CLIP zero-shot", unit="img"):
        predictions.append(classifier.classify(load_image(samples_root / name)).condition)
    return predictions, list(classifier.conditions), classifier.description


def confusion_figure(summaries: list[dict]):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(summaries), figsize=(4.6 * len(summaries), 4.4), squeeze=False)
    for axis, summary in zip(axes[0], summaries):
        counts = np.array(summary["confusion"], float)
        shares = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
        axis.imshow(shares, cmap="Greens", vmin=0, vmax=1)
        for (i, j), value in np.ndenumerate(counts):
            axis.text(j, i, f"{int(value)}\n{100 * shares[i, j]:.0f}%", ha="center", va="center", fontsize=8,
                      color="white" if shares[i, j] > 0.5 else "black")
        axis.set_xticks(range(len(summary["columns"])), summary["columns"])
        axis.set_yticks(range(len(summary["rows"])), summary["rows"])
        axis.set_xlabel("predicted")
        axis.set_ylabel("DAWN label")
        axis.set_title(f"{summary['name']}: {100 * summary['accuracy']:.1f}%", fontsize=10)
    figure.suptitle("Weather on DAWN (paper heuristic: 40.4%, goal 95%)", fontsize=11)
    figure.tight_layout()
    return figure


def write_report(output: pathlib.Path, name: str, report: dict, figure, figure_name: str) -> None:
    """
    Write ``report`` as ``<output>/<name>.json`` with the figure next to it, and say where.

    The JSON also carries the references every DAWN weather report has: the paper's heuristic, the
    goal and the citation.
    """
    from cadenet_evaluation.results import write_json_and_figure

    report = dict(report, paper_heuristic_accuracy=PAPER_HEURISTIC_ACCURACY,
                  goal={"overall": GOAL_OVERALL, "per_condition": GOAL_PER_CONDITION},
                  citation="DAWN: Kenk and Hassaballah, 2020, arXiv:2008.05402")
    json_path, png_path = write_json_and_figure(output, name, report, figure, figure_name)
    print(f"wrote {json_path} and {png_path}")


def main(argv=None) -> int:
    args = parse_args(argv)
    root, embedder = root_and_embedder(args, "evaluate_weather")
    if root is None:
        return 2
    start = time.perf_counter()
    data = embed_dawn(root, embedder, args.limit, args.cache_dir)
    print(f"{len(data)} DAWN images described with {embedder.descriptor_id} ({embedder.dimension}-d, input "
          f"{embedder.input_size} px){' from the cache' if data.cached else ''} in {time.perf_counter() - start:.1f} s"
          + (f"; left out (undecodable): {', '.join(data.unreadable)}" if data.unreadable else ""))
    if len(data) < 2:
        print("evaluate_weather: need at least two images", file=sys.stderr)
        return 2
    truth = [str(c) for c in data.conditions]
    rows = [c for c in CONDITIONS if c in truth]
    summaries = []

    file_names = [pathlib.Path(str(n)).name for n in data.names]
    knn_labels, _ = knn_predictions(data.embeddings, truth, args.weather_k, args.temperature)
    summaries.append(summarise(f"knn (k={args.weather_k}, T={args.temperature}, leave-one-out)", truth,
                               knn_labels, rows, rows))
    unique_labels, duplicates = knn_predictions(data.embeddings, truth, args.weather_k, args.temperature,
                                                args.duplicate_threshold, data.scene_embeddings)
    duplicate_basis = "penultimate embedding" if data.scene_embeddings is not None else "descriptor"
    with_duplicates = int(np.count_nonzero(duplicates))
    summaries.append(summarise(f"knn without near-duplicates ({duplicate_basis} cos >= {args.duplicate_threshold})",
                               truth, unique_labels, rows, rows))
    summaries.append(summarise("ridge probe (supervised reference, leave-one-out)", truth,
                               ridge_probe_predictions(data.embeddings.astype(np.float64), truth, rows), rows, rows))
    clip_status = "not evaluated: no CLIP weights given (--clip-weights PATH or --clip-pretrained TAG)"
    if args.clip_weights or args.clip_pretrained:
        from cadenet_experience.clip_weather import ClipUnavailableError

        try:
            predictions, columns, description = clip_predictions(args, root, [str(n) for n in data.names])
            summaries.append(summarise(f"clip {description}", truth, predictions, rows, columns))
            clip_status = f"evaluated: {description}"
        except ClipUnavailableError as error:
            clip_status = f"unavailable: {error}"

    for summary in summaries:
        print_summary(summary)
    print(f"\nnear-duplicates: {with_duplicates} of {len(data)} images have at least one other DAWN image at "
          f"{duplicate_basis} cosine >= {args.duplicate_threshold} (mean {np.mean(duplicates):.2f} each); the "
          f"second k-NN row leaves them out")
    print(f"CLIP: {clip_status}")
    grid = vote_grid(data.embeddings, truth)
    print_grid(grid)

    report = {"dawn": str(root), "images": len(data), "unreadable": data.unreadable,
              "backbone": embedder.backbone, "descriptor": embedder.descriptor,
              "descriptor_id": embedder.descriptor_id, "dimension": embedder.dimension,
              "input_size": embedder.input_size, "duplicate_basis": duplicate_basis,
              "weather_k": args.weather_k, "temperature": args.temperature,
              "duplicate_threshold": args.duplicate_threshold, "images_with_near_duplicates": with_duplicates,
              "classifiers": summaries, "clip": clip_status, "grid": grid,
              # per image (file name -> label), for cadenet_quality evaluate_dawn --experience-predictions
              "predictions": dict(zip(file_names, knn_labels)),
              "predictions_no_duplicates": dict(zip(file_names, unique_labels))}
    write_report(args.output, "evaluate_weather", report, confusion_figure(summaries), "confusion")
    return 0


if __name__ == "__main__":
    sys.exit(main())
