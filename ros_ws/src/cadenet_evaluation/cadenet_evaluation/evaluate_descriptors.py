"""
evaluate_descriptors: DAWN weather accuracy of scene-descriptor variants, and how the default was chosen.

    python -m cadenet_evaluation.evaluate_descriptors [--dawn PATH] [--limit N] [--cache-dir DIR]
        [--output DIR] [--duplicate-threshold S] [--no-timing] [--print-physics-reference]

Every variant is a weighted concatenation of L2-normalised blocks, L2-normalised again
(:func:`cadenet_experience.descriptor.assemble`, what the node stores in the SED), built from one
cached forward pass per image (:func:`cadenet_training.dawn_embeddings.dawn_blocks`): stage
means and stds, the penultimate embedding, its 2 x 2 grid and sky/road halves, the physical
features. Classifier: the node's k-NN weather vote (:func:`cadenet_experience.knn.vote_matrix`,
the same formula as ``weather_vote``) over an SED holding the other DAWN images.

Protocol (no test labels are looked at when choosing):
- ``LOO``: leave-one-out over all images; ``noDup``: the query's near-duplicates are left out
  too, pairs at cosine >= 0.95 of the *penultimate embedding* (one definition for every
  variant, the same as evaluate_weather's; DAWN holds near-identical frames, some of them filed
  under two conditions).
- Tuning, on the even-index images only (queries and database both even): objective = mean of
  their LOO and noDup accuracy, over stage sets (first stage 1-4 to the last, with and without
  the penultimate embedding) x physics weight {0, 0.5, 0.75, 1, 1.5} x weather_k {5, 10, 20,
  40} x T {0.02, 0.05, 0.1, 0.2}. Rule: the highest objective; among those within 1 point of it
  (half the split's standard error, ~1.8 points at 80 % of 513 images) the smallest descriptor.
- The choice is then reported on the odd-index images (queries and database odd) and on all.
  It is checked against what the package ships (descriptor ``weather``, DEFAULT_WEATHER_K,
  DEFAULT_TEMPERATURE); a mismatch is printed.
- Each fixed variant of the table runs at the shipped weather_k and T.
- Timing: median ms per descriptor of one 1280 x 720 frame, one torch thread.

Writes ``evaluate_descriptors.json`` and ``accuracy.png`` to ``--output``
(results/evaluate_descriptors). The blocks are cached (results/cache): a rerun takes seconds.
``--print-physics-reference`` prints the physical features' reference statistics
(``PHYSICS_REFERENCE``) recomputed from DAWN instead. DAWN: Kenk and Hassaballah, 2020,
arXiv:2008.05402.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_evaluation.weather_report import (GOAL_OVERALL, GOAL_PER_CONDITION, PAPER_HEURISTIC_ACCURACY, summarise,
                                               write_report)
from cadenet_experience.descriptor import (assemble, DEFAULT_DESCRIPTOR, DESCRIPTORS, EMBEDDING_BLOCK, PHYSICS_BLOCK,
                                           PHYSICS_WEIGHT, STAGES)
from cadenet_experience.knn import DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K, vote_matrix
from cadenet_training.dawn_embeddings import dawn_blocks, dawn_root, default_cache_dir, select_samples

BACKBONE = "efficientnet_lite0"
GRID_FIRST_STAGE = (1, 2, 3, 4)
GRID_PHYSICS_WEIGHT = (0.0, 0.5, 0.75, 1.0, 1.5)
GRID_K = (5, 10, 20, 40)
GRID_TEMPERATURE = (0.02, 0.05, 0.1, 0.2)
TIE_POINTS = 1.0   # objective points within which the smaller descriptor wins
LAST_STAGE = 6


def stage_names(first: int, last: int = LAST_STAGE) -> list[str]:
    return [f"stage{i}" for i in range(first, last + 1)]


def fixed_variants() -> list[tuple[str, dict[str, float]]]:
    """Return the table's variants: (name, block -> weight)."""
    variants = [("embedding (penultimate; old default)", {EMBEDDING_BLOCK: 1.0}),
                ("embedding 2x2 grid (tiled)", {"embedding_grid": 1.0}),
                ("embedding + sky/road halves", {EMBEDDING_BLOCK: 1.0, "embedding_top": 1.0, "embedding_bottom": 1.0}),
                ("embedding spatial std", {"embedding_std": 1.0})]
    variants += [(f"stage{i} mean", {f"stage{i}": 1.0}) for i in range(1, LAST_STAGE + 1)]
    variants += [(f"stage{i} std", {f"stage{i}_std": 1.0}) for i in (2, 4, 6)]
    variants += [("style: mean + std of stages 2, 4, 6",
                  {name: 1.0 for i in (2, 4, 6) for name in (f"stage{i}", f"stage{i}_std")}),
                 ("physics (37 physical features)", {PHYSICS_BLOCK: 1.0}),
                 ("embedding + physics x0.5", {EMBEDDING_BLOCK: 1.0, PHYSICS_BLOCK: 0.5}),
                 ("stages 2-6 + embedding", dict.fromkeys(stage_names(2) + [EMBEDDING_BLOCK], 1.0)),
                 ("stages 3-6 + embedding + physics x0.5",
                  dict(dict.fromkeys(stage_names(3) + [EMBEDDING_BLOCK], 1.0), **{PHYSICS_BLOCK: 0.5}))]
    for name in ("multiblock", "weather"):
        variants.append((f"{name} (shipped)", DESCRIPTORS[name].weights_for(BACKBONE)))
    variants.append(("weather + embedding",
                     dict(DESCRIPTORS["weather"].weights_for(BACKBONE), **{EMBEDDING_BLOCK: 1.0})))
    return variants


class Evaluation:
    """Accuracy of descriptors on the DAWN blocks; masks fixed once (self, near-duplicates, splits)."""

    def __init__(self, blocks: dict[str, np.ndarray], conditions, duplicate_threshold: float):
        self.blocks = blocks
        self.truth = [str(c) for c in conditions]
        self.rows = [c for c in CONDITIONS if c in self.truth]
        self.codes = np.array([self.rows.index(c) for c in self.truth])
        count = len(self.codes)
        scene = assemble({EMBEDDING_BLOCK: blocks[EMBEDDING_BLOCK]}, {EMBEDDING_BLOCK: 1.0})
        self.self_mask = np.eye(count, dtype=bool)
        self.duplicate_mask = (scene @ scene.T >= duplicate_threshold) | self.self_mask
        self.duplicate_threshold = duplicate_threshold
        self.images_with_duplicates = int(np.count_nonzero(self.duplicate_mask.sum(axis=1) > 1))
        self.even = np.arange(count) % 2 == 0

    def descriptor(self, weights: dict[str, float]) -> np.ndarray:
        return assemble(self.blocks, weights)

    def predictions(self, descriptors, k: int, temperature: float, duplicates: bool,
                    subset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """
        (query indices, predicted class codes).

        Each query votes among the other images of ``subset`` (all by default), its near-duplicates excluded too when
        ``duplicates``.
        """
        index = np.arange(len(self.codes)) if subset is None else np.flatnonzero(subset)
        vectors = descriptors[index]
        similarities = (vectors @ vectors.T).astype(np.float64)
        mask = (self.duplicate_mask if duplicates else self.self_mask)[np.ix_(index, index)]
        similarities[mask] = -np.inf
        votes = vote_matrix(similarities, self.codes[index], len(self.rows), k, temperature)
        return index, votes.argmax(axis=1)

    def accuracy(self, descriptors, k, temperature, duplicates, subset=None) -> float:
        index, predicted = self.predictions(descriptors, k, temperature, duplicates, subset)
        return float(np.mean(predicted == self.codes[index]))

    def summary(self, name, descriptors, k, temperature, duplicates) -> dict:
        index, predicted = self.predictions(descriptors, k, temperature, duplicates)
        return summarise(name, [self.truth[i] for i in index], [self.rows[p] for p in predicted], self.rows, self.rows)

    def split_objective(self, descriptors, k, temperature, subset) -> float:
        return 0.5 * (self.accuracy(descriptors, k, temperature, False, subset)
                      + self.accuracy(descriptors, k, temperature, True, subset))

    def row(self, name: str, weights: dict[str, float], k: int, temperature: float) -> dict:
        descriptors = self.descriptor(weights)
        loo = self.summary(f"{name}: LOO", descriptors, k, temperature, False)
        no_duplicates = self.summary(f"{name}: noDup", descriptors, k, temperature, True)
        return {"name": name, "blocks": weights, "dimension": int(descriptors.shape[1]), "weather_k": k,
                "temperature": temperature, "loo": loo, "no_duplicates": no_duplicates,
                "even": self.split_objective(descriptors, k, temperature, self.even),
                "odd": self.split_objective(descriptors, k, temperature, ~self.even)}


def tune(evaluation: Evaluation, progress: bool = True) -> dict:
    """Search the grid of the module doc on the even-index images; the rule picks one."""
    from tqdm import tqdm

    candidates = []
    recipes = [(first, with_embedding, physics) for first in GRID_FIRST_STAGE for with_embedding in (False, True)
               for physics in GRID_PHYSICS_WEIGHT]
    for first, with_embedding, physics in tqdm(recipes, desc="tuning on even-index images", unit="recipe",
                                               disable=not progress):
        weights = dict.fromkeys(stage_names(first) + ([EMBEDDING_BLOCK] if with_embedding else []), 1.0)
        if physics > 0:
            weights[PHYSICS_BLOCK] = physics
        descriptors = evaluation.descriptor(weights)
        for k in GRID_K:
            for temperature in GRID_TEMPERATURE:
                candidates.append({"first_stage": first, "embedding": with_embedding, "physics_weight": physics,
                                   "weather_k": k, "temperature": temperature, "blocks": weights,
                                   "dimension": int(descriptors.shape[1]),
                                   "objective": evaluation.split_objective(descriptors, k, temperature,
                                                                           evaluation.even)})
    best = max(c["objective"] for c in candidates)
    close = [c for c in candidates if c["objective"] >= best - TIE_POINTS / 100]
    chosen = min(close, key=lambda c: (c["dimension"], -c["objective"]))
    descriptors = evaluation.descriptor(chosen["blocks"])
    k, temperature = chosen["weather_k"], chosen["temperature"]
    shipped = DESCRIPTORS[DEFAULT_DESCRIPTOR].weights_for(BACKBONE)
    matches = (chosen["blocks"] == shipped and k == DEFAULT_WEATHER_K and temperature == DEFAULT_TEMPERATURE)
    return {"best_objective": best, "chosen": chosen,
            "top": sorted(candidates, key=lambda c: -c["objective"])[:15],
            "odd": {"loo": evaluation.accuracy(descriptors, k, temperature, False, ~evaluation.even),
                    "no_duplicates": evaluation.accuracy(descriptors, k, temperature, True, ~evaluation.even)},
            "all": {"loo": evaluation.summary("tuned choice: LOO", descriptors, k, temperature, False),
                    "no_duplicates": evaluation.summary("tuned choice: noDup", descriptors, k, temperature, True)},
            "matches_shipped": bool(matches),
            "shipped": {"descriptor": DEFAULT_DESCRIPTOR, "blocks": shipped, "weather_k": DEFAULT_WEATHER_K,
                        "temperature": DEFAULT_TEMPERATURE}}


def time_descriptors(frame: np.ndarray, repeats: int = 15) -> dict:
    """Median ms per descriptor of ``frame`` (1280 x 720) on one torch thread, for each shipped one."""
    import torch

    from cadenet_experience.embedding import SceneEmbedder

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        times = {}
        for name in DESCRIPTORS:
            embedder = SceneEmbedder(BACKBONE, descriptor=name)
            embedder.embed(frame)  # warm-up
            times[name] = 1e3 * embedder.time_one(frame, repeats)
        return times
    finally:
        torch.set_num_threads(threads)


def _per_condition(summary: dict) -> str:
    return " ".join(f"{100 * v['accuracy']:5.1f}" for v in summary["per_condition"].values())


def print_table(rows: list[dict], conditions) -> None:
    heads = " ".join(f"{c:>5}" for c in conditions)
    print(f"\n{'variant':<42}{'dim':>6}  {'LOO':>5} [{heads}]  {'noDup':>5} [{heads}]  {'even':>5} {'odd':>5}")
    for row in rows:
        print(f"{row['name']:<42}{row['dimension']:>6}  "
              f"{100 * row['loo']['accuracy']:5.1f} [{_per_condition(row['loo'])}]"
              f"  {100 * row['no_duplicates']['accuracy']:5.1f} [{_per_condition(row['no_duplicates'])}]"
              f"  {100 * row['even']:5.1f} {100 * row['odd']:5.1f}")


def accuracy_figure(rows: list[dict]):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(8.5, 0.32 * len(rows) + 2.2))
    positions = np.arange(len(rows))
    axis.barh(positions - 0.2, [100 * r["loo"]["accuracy"] for r in rows], height=0.4, label="leave-one-out")
    axis.barh(positions + 0.2, [100 * r["no_duplicates"]["accuracy"] for r in rows], height=0.4,
              label="near-duplicates left out too")
    axis.axvline(100 * GOAL_OVERALL, color="red", linestyle="--", label=f"goal {100 * GOAL_OVERALL:.0f}%")
    axis.axvline(100 * PAPER_HEURISTIC_ACCURACY, color="grey", linestyle=":",
                 label=f"paper heuristic {100 * PAPER_HEURISTIC_ACCURACY:.1f}%")
    axis.set_yticks(positions, [f"{r['name']} ({r['dimension']}-d)" for r in rows], fontsize=7)
    axis.invert_yaxis()
    axis.set_xlim(30, 100)
    axis.set_xlabel("k-NN weather accuracy on DAWN (%)")
    axis.set_title("Scene descriptors: k-NN weather vote on DAWN (1,027 images)", fontsize=10)
    axis.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.07 * 24 / max(len(rows), 1)), ncol=2)
    figure.tight_layout()
    return figure


def print_physics_reference(root: pathlib.Path, limit: int) -> int:
    import cv2
    from tqdm import tqdm

    from cadenet_datasets.dawn import load_image
    from cadenet_experience.descriptor import physical_features, reference_statistics
    from cadenet_experience.embedding import DEFAULT_INPUT_SIZE

    rows = []
    for sample in tqdm(select_samples(root, limit), desc="physical features", unit="img"):
        try:
            image = load_image(sample.image_path)
        except ValueError:
            continue
        size = (DEFAULT_INPUT_SIZE, DEFAULT_INPUT_SIZE)
        rows.append(physical_features(cv2.resize(image, size, interpolation=cv2.INTER_AREA)))
    print("PHYSICS_REFERENCE: dict[str, tuple[float, float]] = {")
    for name, (mean, std) in reference_statistics(np.array(rows)).items():
        print(f'    "{name}": ({mean:.6g}, {std:.6g}),')
    print("}")
    return 0


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition (0 = all)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads for the blocks")
    parser.add_argument("--cache-dir", type=pathlib.Path, default=None, help="block cache (results/cache)")
    parser.add_argument("--duplicate-threshold", type=float, default=0.95,
                        help="penultimate-embedding cosine at or above which two images count as the same scene")
    parser.add_argument("--no-timing", action="store_true", help="skip the per-frame timing")
    parser.add_argument("--print-physics-reference", action="store_true",
                        help="print PHYSICS_REFERENCE recomputed from DAWN and exit")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/evaluate_descriptors"))
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    root = dawn_root(args.dawn, "evaluate_descriptors")
    if root is None:
        return 2
    if args.print_physics_reference:
        return print_physics_reference(root, args.limit)
    import torch

    from cadenet_experience.embedding import SceneEmbedder

    torch.set_num_threads(max(1, args.threads))
    start = time.perf_counter()
    # Every block comes from this one embedder's pass (its own descriptor does not matter here).
    names, conditions, blocks = dawn_blocks(root, SceneEmbedder(BACKBONE), args.limit,
                                            args.cache_dir if args.cache_dir is not None else default_cache_dir())
    if len(names) < 4:
        print("evaluate_descriptors: need at least four images", file=sys.stderr)
        return 2
    evaluation = Evaluation(blocks, conditions, args.duplicate_threshold)
    print(f"{len(names)} DAWN images, {len(blocks)} feature blocks in {time.perf_counter() - start:.1f} s; "
          f"{evaluation.images_with_duplicates} images have a near-duplicate (penultimate cosine >= "
          f"{args.duplicate_threshold}); stages of {BACKBONE}: {STAGES[BACKBONE]}")
    rows = [evaluation.row("embedding @ old k=10, T=0.05", {EMBEDDING_BLOCK: 1.0}, 10, 0.05)]
    rows += [evaluation.row(name, weights, DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE)
             for name, weights in fixed_variants()]
    print(f"\nAll variants at the shipped weather_k={DEFAULT_WEATHER_K}, T={DEFAULT_TEMPERATURE} (first row: the old "
          f"defaults); LOO / noDup: all images, per condition {', '.join(evaluation.rows)}; even / odd: mean of "
          f"LOO and noDup with queries and database both from that half")
    print_table(rows, evaluation.rows)

    tuning = tune(evaluation)
    chosen = tuning["chosen"]
    print(f"\nTuning on the even-index images ({int(evaluation.even.sum())}): best objective "
          f"{100 * tuning['best_objective']:.2f}; rule: within {TIE_POINTS} point the smallest descriptor. Top:")
    for c in tuning["top"][:8]:
        print(f"  {100 * c['objective']:6.2f}  stages {c['first_stage']}-{LAST_STAGE}"
              f"{' + embedding' if c['embedding'] else ''}, physics x{c['physics_weight']}, k={c['weather_k']}, "
              f"T={c['temperature']}  ({c['dimension']}-d)")
    print(f"chosen: stages {chosen['first_stage']}-{LAST_STAGE}{' + embedding' if chosen['embedding'] else ''}, "
          f"physics x{chosen['physics_weight']}, weather_k={chosen['weather_k']}, T={chosen['temperature']} "
          f"({chosen['dimension']}-d), even objective {100 * chosen['objective']:.2f}")
    print(f"  on the odd-index images: LOO {100 * tuning['odd']['loo']:.1f}%, noDup "
          f"{100 * tuning['odd']['no_duplicates']:.1f}%")
    for key in ("loo", "no_duplicates"):
        summary = tuning["all"][key]
        print(f"  on all images, {key}: {100 * summary['accuracy']:.1f}% [{_per_condition(summary)}]; goal >= "
              f"{100 * GOAL_OVERALL:.0f}% overall and >= {100 * GOAL_PER_CONDITION:.0f}% each: "
              f"{'MET' if summary['goal_met'] else 'MISSED'}")
    print("the shipped default (descriptor 'weather', DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE) "
          + ("matches this choice" if tuning["matches_shipped"] else
             f"DIFFERS from this choice: shipped {tuning['shipped']}"))

    timing = {}
    if not args.no_timing:
        import cv2

        from cadenet_datasets.dawn import load_image

        frame = cv2.resize(load_image(root / str(names[0])), (1280, 720), interpolation=cv2.INTER_AREA)
        timing = time_descriptors(frame)
        print("\nper 1280x720 frame, one torch thread, median ms: "
              + ", ".join(f"{name} {ms:.1f}" for name, ms in timing.items()))

    report = {"dawn": str(root), "images": len(names), "backbone": BACKBONE,
              "duplicate_threshold": args.duplicate_threshold,
              "images_with_near_duplicates": evaluation.images_with_duplicates,
              "shipped": {"descriptor": DEFAULT_DESCRIPTOR, "weather_k": DEFAULT_WEATHER_K,
                          "temperature": DEFAULT_TEMPERATURE, "physics_weight": PHYSICS_WEIGHT},
              "variants": rows, "tuning": tuning, "timing_ms_1280x720_one_thread": timing}
    write_report(args.output, "evaluate_descriptors", report, accuracy_figure(rows), "accuracy")
    return 0


if __name__ == "__main__":
    sys.exit(main())
