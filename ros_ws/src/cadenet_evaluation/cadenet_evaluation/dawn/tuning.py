"""``evaluate_dawn --tune``: every CAPE candidate on the even-index half, and the per-condition choice."""
from __future__ import annotations

import json
import pathlib
from typing import Sequence

import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_datasets import scoring
from cadenet_evaluation.dawn.cache import EvaluationCache
from cadenet_evaluation.dawn.evaluator import ImageResult, run_evaluation, select_samples
from cadenet_evaluation.dawn.modes import (CapeVariant, RoutingMode, TABLE_ORDER, TUNING_CANDIDATES, TUNING_MIN_GAIN,
                                           VARIANTS)
from cadenet_evaluation.dawn.tables import json_default, score_results

# --------------------------------------------------------------------------- CAPE tuning (--tune)


def tuning_modes() -> list[RoutingMode]:
    """One GT-routed mode per tuning candidate, the candidate applied to every condition."""
    modes = []
    for name, (filter_name, params) in TUNING_CANDIDATES.items():
        variant = CapeVariant(f"tune:{name}", f"every condition -> {filter_name} {params}",
                              {c: (filter_name, params) for c in CONDITIONS})
        VARIANTS[variant.name] = variant
        modes.append(RoutingMode(variant.name, "gt", variant.name, variant.description))
    return modes


def tune_cape(results: Sequence[ImageResult], modes: Sequence[RoutingMode]) -> dict:
    """
    Per condition.

    Every candidate's dF1 / dRecall / dPrecision / flags, the choice (the rule of ``TUNING_CANDIDATES``) and the
    alternative (the best candidate of another filter).
    """
    conditions = np.array([r.sample.condition for r in results])
    counts = score_results(results, [m.name for m in modes])
    table = {}
    for condition in TABLE_ORDER:
        mask = conditions == condition
        if not mask.any():
            continue
        rows = {}
        for mode in modes:
            row = scoring.compare(counts["c1"].select(mask), counts[mode.name].select(mask))
            rows[mode.name.split(":", 1)[1]] = {k: row[k] for k in ("delta_macro_f1", "delta_recall",
                                                                    "delta_precision", "delta_tp", "flags")}
        ranked = sorted(rows, key=lambda n: rows[n]["delta_macro_f1"], reverse=True)
        choice = ranked[0] if rows[ranked[0]]["delta_macro_f1"] > TUNING_MIN_GAIN else "identity"
        chosen_filter = TUNING_CANDIDATES[choice][0] if choice != "identity" else "identity"
        alternative = next((n for n in ranked if TUNING_CANDIDATES[n][0] != chosen_filter), None)
        table[condition] = {"images": int(mask.sum()), "candidates": rows, "choice": choice,
                            "choice_route": TUNING_CANDIDATES.get(choice, ("identity", {})),
                            "alternative": alternative, "alternative_route": TUNING_CANDIDATES.get(alternative)}
    return table


def run_tuning(args, root: pathlib.Path, detector, detector_id: str) -> int:
    """``--tune``: every candidate on the even-index half, GT routing; prints and writes tuning.json."""
    samples = select_samples(root, args.limit, "even")
    modes = tuning_modes()
    cache = EvaluationCache(None if args.no_cache else args.cache)
    try:
        results, _, _ = run_evaluation(samples, detector, detector_id, cache, modes, None, not args.no_progress,
                                       "tuning (even half)")
    finally:
        cache.close()
    table = tune_cape(results, modes)
    print(f"\nCAPE tuning on the even-index half ({len(results)} images), GT routing: macro dF1 / micro dRecall / "
          f"micro dPrecision per candidate")
    for condition, row in table.items():
        print(f"{condition} ({row['images']} images): choice {row['choice']}, alternative {row['alternative']}")
        for name, values in sorted(row["candidates"].items(), key=lambda kv: -kv[1]["delta_macro_f1"]):
            print(f"  {name:<12}{values['delta_macro_f1']:+.4f}  {values['delta_recall']:+.4f}  "
                  f"{values['delta_precision']:+.4f}  flags {'/'.join(map(str, values['flags'].values()))}")
    output = args.output / args.run
    output.mkdir(parents=True, exist_ok=True)
    (output / "tuning.json").write_text(json.dumps({"rule": f"per condition the candidate with the largest "
                                                            f"macro dF1 if > {TUNING_MIN_GAIN}, else identity",
                                                    "split": "even", "detector": detector_id,
                                                    "candidates": TUNING_CANDIDATES, "conditions": table},
                                                   indent=1, default=json_default))
    print(f"wrote {output / 'tuning.json'}")
    return 0
