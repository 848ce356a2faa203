"""
evaluate_weather: the experience node's weather on DAWN's held-out half, through the node's own code path.

    evaluate_weather --sed PATH [--dawn PATH] [--split odd] [--params FILE] [-p NAME:=VALUE ...] [--limit N]
                     [--duplicate-threshold 0.95] [--output DIR] [--cache-dir DIR] [--loo]

What runs is what the node runs: the experience node's parameters are read from its parameter file
(``--params``, default the installed ``cadenet_experience/config/experience.yaml``) with
``sed_path`` = ``--sed`` and any ``-p name:=value``, and ``cadenet_experience.stream_setup.make_stream``
builds from them the same :class:`ExperienceStream` (scene embedder, SED, weather classifier beside
the SED, k-NN settings) that ``experience_node`` builds; torch gets the node's ``torch_threads``.
Every image of ``--split`` (default ``odd``: the held-out half; seed the SED and train the classifier
on the even half with ``seed_sed --split even``) goes through ``remember_frame`` and ``process`` as a
camera frame through the node, and the estimate the node would publish is scored against DAWN's
folder label. A test runs the real node process on a few frames and checks it publishes the same.

Printed and written (``--output``, results/evaluate_weather: ``evaluate_weather.json``,
``confusion.png``):

- ``published``: what the node publishes (``weather_source`` auto: the classifier where loaded, else
  CLIP, else the k-NN vote), per condition, with its confusion matrix;
- ``published, no near-duplicates``: the same without the evaluated images that have a
  near-duplicate among the training images (cosine >= ``--duplicate-threshold`` of the ImageNet
  penultimate embedding: the same scene a frame apart, which makes a split optimistic);
- the classifier's and the k-NN vote's own rows (both computed on the same pass; the published estimate is
  their mixture at the classifier's cross-validated ``knn_weight``);
- the classifier's cross-validated accuracy on its training images (from its metadata: the number
  its stopping epoch was chosen on), the calibration of the published probabilities on the
  evaluated images (ECE, NLL), the DAWN frames filed under two conditions among the errors, the
  per-frame cost of each stage on the node's threads;
- a warning, and ``held_out: false`` in the JSON, if an evaluated image is among the training images
  of the SED or the classifier (then the number is not a held-out measure).

``--loo`` adds the earlier reference: the k-NN leave-one-out over every DAWN image of the descriptor
(with and without near-duplicates) and a supervised ridge probe. DAWN: Kenk and Hassaballah, 2020,
arXiv:2008.05402.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

from cadenet_common.conditions import CONDITIONS, SOURCE_NAMES
from cadenet_evaluation.weather_report import (calibration, confusion_counts, confusion_figure,  # noqa: F401
                                               GOAL_OVERALL, GOAL_PER_CONDITION, in_memory_sed, knn_predictions,
                                               PAPER_HEURISTIC_ACCURACY, print_grid, print_summary,
                                               ridge_probe_predictions, summarise, vote_grid, write_report)

NODE_NAME = "experience_node"
DUPLICATE_THRESHOLD = 0.95
CROSS_LISTED_THRESHOLD = 0.99   # the same frame filed under two conditions


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sed", type=pathlib.Path, required=True,
                        help="the scene database the node runs with (its classifier beside it)")
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--split", choices=("odd", "even", "all"), default="odd",
                        help="images to score: odd (held-out, default), even or all")
    parser.add_argument("--limit", type=int, default=0, help="first N images of each condition, before the split")
    parser.add_argument("--params", type=pathlib.Path, default=None,
                        help="experience_node parameter file (default: the installed config/experience.yaml)")
    parser.add_argument("-p", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="a node parameter, as on the node's command line (YAML value)")
    parser.add_argument("--duplicate-threshold", type=float, default=DUPLICATE_THRESHOLD,
                        help="cosine at or above which an evaluated image duplicates a training image")
    parser.add_argument("--cache-dir", type=pathlib.Path, default=None, help="descriptor cache (results/cache)")
    parser.add_argument("--loo", action="store_true",
                        help="also the k-NN leave-one-out over every DAWN image (the earlier reference)")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results/evaluate_weather"))
    return parser.parse_args(argv)


def default_parameter_file() -> pathlib.Path:
    """Return the experience node's YAML: the installed share directory's, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = pathlib.Path(get_package_share_directory("cadenet_experience")) / "config" / "experience.yaml"
        if installed.is_file():
            return installed
    except Exception:  # PackageNotFoundError, ament_index missing: use the source tree
        pass
    import cadenet_experience

    return pathlib.Path(cadenet_experience.__file__).resolve().parents[1] / "config" / "experience.yaml"


def node_values(params: pathlib.Path | None, sed: pathlib.Path, overrides=()) -> tuple[dict, pathlib.Path]:
    """Return the experience node's parameter values from its file, with ``sed_path`` and ``name:=value`` overrides."""
    import yaml

    from cadenet_common.parameters import values_from_parameter_file
    from cadenet_experience.node_parameters import PARAMETERS

    path = params or default_parameter_file()
    changes = {"sed_path": str(sed)}
    for item in overrides:
        name, separator, value = item.partition(":=")
        if not separator:
            raise ValueError(f"-p {item!r}: expected NAME:=VALUE")
        changes[name.strip()] = yaml.safe_load(value)
    return values_from_parameter_file(path, NODE_NAME, PARAMETERS, changes), path


class NodePath:
    """The experience stream configured as the node configures it, fed frames as the node feeds them."""

    def __init__(self, values: dict):
        import torch

        from cadenet_experience.stream_setup import make_stream, StreamConfig

        torch.set_num_threads(int(values["torch_threads"]))
        self.values = values
        self.setup = make_stream(StreamConfig.from_values(values))
        self.stream = self.setup.stream
        if self.stream is not None and values["clip_enabled"]:
            self._load_clip()

    def _load_clip(self) -> None:
        from cadenet_experience.clip_weather import ClipUnavailableError, load_clip

        v = self.values
        try:
            self.stream.clip = load_clip(v["clip_prompts"], v["clip_model"], v["clip_pretrained"], v["clip_weights"])
            self.setup.status["clip"] = self.stream.clip.description
        except (ClipUnavailableError, ValueError) as error:
            self.setup.status["clip"] = f"unavailable: {error}"

    def process(self, stamp: int, bgr: np.ndarray):
        """Do what the node's camera callback and worker do with one frame: remember it, then process it."""
        small = self.stream.remember_frame(stamp, bgr)
        return self.stream.process(stamp, bgr, small)

    def close(self) -> None:
        if self.stream is not None:
            self.stream.database.close()


def training_names(node: NodePath) -> tuple[set, set]:
    """(names of the SED's DAWN rows, names the classifier was trained on), as ``Cond/file.jpg``."""
    from cadenet_training.seed import ORIGIN_PREFIX

    sed = {o[len(ORIGIN_PREFIX):] for o in node.stream.database.origins() if o.startswith(ORIGIN_PREFIX)}
    classifier = node.setup.classifier
    trained = set(classifier.metadata.cross_validation.get("predictions", {})) if classifier is not None else set()
    return sed, trained


def near_duplicates(root, evaluated: list[str], reference: set, threshold: float, cache_dir,
                    limit: int = 0) -> tuple[dict, dict]:
    """
    For each evaluated image: its best cosine to a reference image, and its cross-listed twin if any.

    Cosines of the ImageNet penultimate embedding (cached with the SED descriptor of the DAWN images: all of them, or
    the first ``limit`` of each condition).
    Returns ({name: max cosine}, {name: the other-condition image at cosine >= 0.99 anywhere in DAWN}).
    """
    from cadenet_training.dawn_embeddings import embed_dawn
    from cadenet_experience.embedding import SceneEmbedder

    data = embed_dawn(root, SceneEmbedder(), limit, cache_dir)
    names = [str(n) for n in data.names]
    position = {n: i for i, n in enumerate(names)}
    scene = np.asarray(data.scene_embeddings, np.float32)
    conditions = np.asarray([str(c) for c in data.conditions])
    reference_rows = np.array(sorted(position[n] for n in reference if n in position), np.int64)
    best, twins = {}, {}
    for name in evaluated:
        if name not in position:
            continue
        row = scene[position[name]]
        cosines = scene @ row
        others = reference_rows[reference_rows != position[name]]
        best[name] = float(cosines[others].max()) if len(others) else float("nan")
        other_condition = np.flatnonzero((cosines >= CROSS_LISTED_THRESHOLD)
                                         & (conditions != conditions[position[name]]))
        if len(other_condition):
            twins[name] = names[int(other_condition[0])]
    return best, twins


def main(argv=None) -> int:
    args = parse_args(argv)
    from tqdm import tqdm

    from cadenet_datasets.dawn import load_image, split_samples
    from cadenet_training.dawn_embeddings import dawn_root, relative_name, select_samples

    root = dawn_root(args.dawn, "evaluate_weather")
    if root is None:
        return 2
    try:
        values, params_path = node_values(args.params, args.sed, args.overrides)
    except (ValueError, OSError) as error:
        print(f"evaluate_weather: {error}", file=sys.stderr)
        return 2
    node = NodePath(values)
    for kind, message in node.setup.errors:
        print(f"evaluate_weather: [{kind}] {message}", file=sys.stderr)
    for line in node.setup.warnings:
        print(f"evaluate_weather: warning: {line}", file=sys.stderr)
    if node.stream is None:
        print("evaluate_weather: the node would run without a scene embedder; nothing to evaluate", file=sys.stderr)
        return 2
    print(f"evaluate_weather: experience_node as configured by {params_path} (sed_path {args.sed}"
          + "".join(f", {o}" for o in args.overrides) + ")")
    for key, state in node.setup.status.items():
        print(f"  {key}: {state}")
    samples = [s for s in split_samples(select_samples(root, args.limit), args.split) if s.condition in CONDITIONS]
    names = [relative_name(s, root) for s in samples]
    sed_names, trained_names = training_names(node)
    overlap = sorted(set(names) & (sed_names | trained_names))
    held_out = not overlap
    if overlap:
        print(f"evaluate_weather: WARNING: {len(overlap)} of the {len(names)} evaluated images are training images "
              f"of the SED or the classifier (e.g. {overlap[0]}): this is NOT a held-out measure", file=sys.stderr)

    records, times = [], {}
    for stamp, (sample, name) in enumerate(tqdm(list(zip(samples, names)), desc=f"weather, {args.split} half",
                                                unit="img"), start=1):
        try:
            bgr = load_image(sample.image_path)
        except ValueError as error:
            print(f"left out {name}: {error}", file=sys.stderr)
            continue
        start = time.perf_counter()
        result = node.process(stamp, bgr)
        times.setdefault("total", []).append(time.perf_counter() - start)
        for stage, seconds in result.times.items():
            times.setdefault(stage, []).append(seconds)
        estimate = result.estimate
        records.append({
            "image": name, "truth": sample.condition,
            "published": estimate.condition if estimate is not None else "",
            "source": SOURCE_NAMES.get(estimate.source, str(estimate.source)) if estimate is not None else "",
            "probabilities": estimate.as_dict() if estimate is not None else {},
            "classifier": result.classifier.condition if result.classifier is not None else "",
            "knn": result.knn.estimate.condition if result.knn is not None and result.knn.estimate else ""})
    node.close()
    if not records:
        print("evaluate_weather: no image could be evaluated", file=sys.stderr)
        return 2

    reference = trained_names or sed_names
    best, twins = near_duplicates(root, [r["image"] for r in records], reference, args.duplicate_threshold,
                                  args.cache_dir, args.limit)
    for record in records:
        record["nearest_training_cosine"] = best.get(record["image"], float("nan"))
        record["cross_listed_with"] = twins.get(record["image"], "")
    truth = [r["truth"] for r in records]
    rows = [c for c in CONDITIONS if c in truth]
    unique = [r for r in records if not r["nearest_training_cosine"] >= args.duplicate_threshold]
    summaries = []

    def add(name: str, chosen: list, key: str) -> None:
        predicted = [r[key] or "none" for r in chosen]
        columns = rows + sorted(set(predicted) - set(rows))
        summaries.append(summarise(name, [r["truth"] for r in chosen], predicted, rows, columns))

    source = ", ".join(sorted({r["source"] for r in records if r["source"]})) or "nothing"
    add(f"published ({source}), {args.split} half", records, "published")
    add(f"published, {args.split} half without near-duplicates of training images (cos >= "
        f"{args.duplicate_threshold}): {len(unique)} of {len(records)}", unique, "published")
    if any(r["classifier"] for r in records):
        add(f"classifier, {args.split} half", records, "classifier")
    if any(r["knn"] for r in records):
        add(f"k-NN vote (weather_k={values['weather_k']}, T={values['weather_temperature']}), {args.split} half",
            records, "knn")
        add("k-NN vote without near-duplicates", unique, "knn")
    for summary in summaries:
        print_summary(summary)

    classifier = node.setup.classifier
    cross_validation = dict(classifier.metadata.cross_validation) if classifier is not None else {}
    for bulky in ("predictions", "probabilities", "fold_of"):
        cross_validation.pop(bulky, None)
    if cross_validation:
        print(f"\nclassifier cross-validation on its {classifier.metadata.training_images} "
              f"{classifier.metadata.training_split} training images ({cross_validation['folds']} folds; chose "
              + (f"L2 penalty {classifier.metadata.l2:g}" if classifier.metadata.kind == "probe"
                 else f"epoch {classifier.metadata.epochs}")
              + f" and temperature {classifier.temperature:.3f}): "
              f"{100 * cross_validation['accuracy']:.1f}% ("
              + ", ".join(f"{c} {100 * a:.1f}%" for c, a in cross_validation["per_condition"].items()) + ")")
        if "combined_accuracy" in cross_validation:
            print(f"  k-NN vote over the other fold {100 * cross_validation['knn_accuracy']:.1f}%; the published "
                  f"mixture (k-NN weight {classifier.knn_weight:.2f}, chosen there) "
                  f"{100 * cross_validation['combined_accuracy']:.1f}%")
    classes = [c for c in CONDITIONS if any(c in r["probabilities"] for r in records)] or rows
    with_probabilities = [r for r in records if r["probabilities"] and r["truth"] in classes]
    calibrated = calibration([[r["probabilities"].get(c, 0.0) for c in classes] for r in with_probabilities],
                             [classes.index(r["truth"]) for r in with_probabilities])
    print(f"calibration of the published probabilities on the {args.split} half: ECE {calibrated['ece']:.3f}, NLL "
          f"{calibrated['nll']:.3f}, mean confidence {calibrated['mean_confidence']:.3f} vs accuracy "
          f"{calibrated['accuracy']:.3f}")
    errors = [r for r in records if r["published"] != r["truth"]]
    cross_listed_errors = [r for r in errors if r["cross_listed_with"]]
    print(f"errors: {len(errors)}; of them {len(cross_listed_errors)} are DAWN frames filed under two conditions"
          + (f" ({', '.join(r['image'] + ' = ' + r['cross_listed_with'] for r in cross_listed_errors)})"
             if cross_listed_errors else ""))
    print(f"near-duplicates: {len(records) - len(unique)} of {len(records)} evaluated images have a training image at "
          f"cosine >= {args.duplicate_threshold}")
    cost = {stage: round(1e3 * float(np.median(values_)), 2) for stage, values_ in times.items()}
    print(f"per-frame cost, median ms on {values['torch_threads']} torch thread(s): "
          + ", ".join(f"{stage} {ms}" for stage, ms in cost.items()))

    report = {"dawn": str(root), "split": args.split, "parameter_file": str(params_path),
              "overrides": list(args.overrides), "sed": str(args.sed), "status": node.setup.status,
              "held_out": held_out, "overlap_with_training": overlap, "images": len(records),
              "images_without_near_duplicates": len(unique), "duplicate_threshold": args.duplicate_threshold,
              "classifiers": summaries, "classifier_cross_validation": cross_validation,
              "classifier_metadata": ({k: v for k, v in vars(classifier.metadata).items() if k != "cross_validation"}
                                      if classifier is not None else None),
              "calibration": calibrated, "cross_listed_errors": [r["image"] for r in cross_listed_errors],
              "per_frame_ms_median": cost, "records": records,
              "predictions": {pathlib.Path(r["image"]).name: r["published"] for r in records}}
    if args.loo:
        report["leave_one_out"] = leave_one_out(root, args)
    figure_summaries = summaries[:2] + ([s for s in summaries if s["name"].startswith("k-NN vote (")][:1])
    write_report(args.output, "evaluate_weather", report, confusion_figure(figure_summaries), "confusion")
    return 0


def leave_one_out(root, args) -> dict:
    """Print and return the earlier reference: k-NN leave-one-out over every DAWN image, and a ridge probe."""
    from cadenet_training.dawn_embeddings import embed_dawn
    from cadenet_experience.embedding import SceneEmbedder
    from cadenet_experience.knn import DEFAULT_TEMPERATURE, DEFAULT_WEATHER_K

    data = embed_dawn(root, SceneEmbedder(), args.limit, args.cache_dir)
    truth = [str(c) for c in data.conditions]
    rows = [c for c in CONDITIONS if c in truth]
    plain, _ = knn_predictions(data.embeddings, truth, DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE)
    unique, _ = knn_predictions(data.embeddings, truth, DEFAULT_WEATHER_K, DEFAULT_TEMPERATURE,
                                args.duplicate_threshold, data.scene_embeddings)
    summaries = [summarise("knn leave-one-out, all images (includes tuning data)", truth, plain, rows, rows),
                 summarise("knn leave-one-out without near-duplicates", truth, unique, rows, rows),
                 summarise("ridge probe leave-one-out (supervised reference)", truth,
                           ridge_probe_predictions(data.embeddings.astype(np.float64), truth, rows), rows, rows)]
    for summary in summaries:
        print_summary(summary)
    grid = vote_grid(data.embeddings, truth)
    print_grid(grid)
    return {"classifiers": summaries, "grid": grid}


if __name__ == "__main__":
    sys.exit(main())
