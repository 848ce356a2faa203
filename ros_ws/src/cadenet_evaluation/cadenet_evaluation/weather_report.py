"""
Scoring of weather classifications on DAWN, shared by evaluate_weather and evaluate_descriptors.

Confusion matrices, per-condition accuracy against the goal, their figure and report, calibration
(expected calibration error, negative log-likelihood) and the k-NN leave-one-out reference of the
scene descriptors (``knn_predictions``, also used by evaluate_dawn's experience routing modes).
"""
from __future__ import annotations

import pathlib

import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_experience.knn import DEFAULT_K, knn_query, vote_matrix

PAPER_HEURISTIC_ACCURACY = 0.404   # Table I, 415 / 1027
# Issue 10: >= 0.90 on DAWN's held-out (odd-index) half, reported per condition; the per-condition bar
# is the same 0.90 (the earlier all-images goal was 0.95 overall).
GOAL_OVERALL, GOAL_PER_CONDITION = 0.90, 0.90
GRID_K = (1, 3, 5, 10, 20, 40)
GRID_TEMPERATURE = (0.01, 0.02, 0.05, 0.1, 1.0)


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
    figure.suptitle(f"Weather on DAWN (paper heuristic: {100 * PAPER_HEURISTIC_ACCURACY:.1f}%, goal "
                    f"{100 * GOAL_OVERALL:.0f}%)", fontsize=11)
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


def calibration(probabilities, truth_codes, bins: int = 10) -> dict:
    """Return the expected calibration error (``bins`` equal-width confidence bins), NLL and mean confidence."""
    probabilities = np.asarray(probabilities, np.float64)
    truth_codes = np.asarray(truth_codes, np.int64)
    if len(truth_codes) == 0:
        return {"ece": float("nan"), "nll": float("nan"), "mean_confidence": float("nan"), "bins": []}
    confidence = probabilities.max(axis=1)
    correct = probabilities.argmax(axis=1) == truth_codes
    edges = np.linspace(0.0, 1.0, bins + 1)
    ece, table = 0.0, []
    for low, high in zip(edges[:-1], edges[1:]):
        inside = (confidence > low) & (confidence <= high)
        if inside.any():
            gap = abs(float(correct[inside].mean()) - float(confidence[inside].mean()))
            ece += inside.mean() * gap
            table.append({"low": float(low), "high": float(high), "n": int(inside.sum()),
                          "accuracy": float(correct[inside].mean()), "confidence": float(confidence[inside].mean())})
    true_p = probabilities[np.arange(len(truth_codes)), truth_codes]
    return {"ece": float(ece), "nll": float(-np.mean(np.log(np.maximum(true_p, 1e-12)))),
            "mean_confidence": float(confidence.mean()), "accuracy": float(correct.mean()), "bins": table}
