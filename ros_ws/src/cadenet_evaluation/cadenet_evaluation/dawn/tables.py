"""Scoring a DAWN run: per-condition tables, goal checks, per-image records, the classifier tables, metrics.json."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_common.detections import Detections
from cadenet_datasets import scoring
from cadenet_evaluation.dawn.evaluator import ImageResult
from cadenet_evaluation.dawn.fusion import FLOOR_PRECISION_MARGIN, FUSIONS
from cadenet_evaluation.dawn.modes import GOALS, MODES, PAPER_MICRO, PAPER_TABLE_II, TABLE_ORDER, VARIANTS

# --------------------------------------------------------------------------- scoring of a run


def score_results(results: Sequence[ImageResult], modes: Sequence[str], fusions: Sequence[str] = (),
                  class_map=None) -> dict:
    """Per-image matches of C1, each mode's C2 and each mode's fused outputs, as StreamCounts."""
    gt = [r.sample.ground_truth for r in results]

    def counts(streams, confidence=scoring.CONFIDENCE):
        return scoring.StreamCounts.from_matches(
            [scoring.match_image(g, d, confidence=confidence, class_map=class_map) for g, d in zip(gt, streams)])

    out = {"c1": counts([r.detections["c1"] for r in results])}
    for mode in modes:
        out[mode] = counts([r.detections[mode] for r in results])
        for fusion in fusions:
            # fused scores are re-weighted (R conf); every box came in at conf >= 0.25, so all are scored
            out[f"{mode}/{fusion}"] = counts([r.detections[f"{mode}/{fusion}"] for r in results], confidence=0.0)
    return out


def mode_tables(conditions, counts: dict, modes: Sequence[str], fusions: Sequence[str] = ()) -> dict:
    tables = {}
    for mode in modes:
        entry = {"c2": scoring.condition_table(conditions, counts["c1"], counts[mode], TABLE_ORDER)}
        for fusion in fusions:
            entry[fusion] = scoring.condition_table(conditions, counts["c1"], counts[f"{mode}/{fusion}"], TABLE_ORDER)
        tables[mode] = entry
    return tables


def goal_check(tables: dict, fusion: str) -> dict:
    """Return the issue's goals on one end-to-end mode's tables (fused: ``fusion``): value, target, margin."""
    c2, fused = tables["c2"], tables[fusion]
    rows = {
        "micro_delta_recall": (c2["all"]["delta_recall"], GOALS["micro_delta_recall"], ">="),
        "macro_delta_f1": (c2["all"]["delta_macro_f1"], GOALS["macro_delta_f1"], ">="),
        "min_condition_delta_f1": (min(c2[c]["delta_macro_f1"] for c in TABLE_ORDER if c in c2),
                                   GOALS["min_condition_delta_f1"], ">="),
    }
    if "fog" in c2:
        rows["fog_delta_f1"] = (c2["fog"]["delta_macro_f1"], GOALS["fog_delta_f1"], ">=")
    fused_all, c1_all, c2_all = fused["all"]["other"], fused["all"]["base"], c2["all"]["other"]
    rows["fused_recall_over_c1"] = (fused_all["recall"] - c1_all["recall"], 0.0, ">")
    rows["fused_recall_over_c2"] = (fused_all["recall"] - c2_all["recall"], 0.0, ">")
    rows["fused_precision_vs_c1"] = (fused_all["precision"] - c1_all["precision"], -GOALS["fused_precision_drop"],
                                     ">=")
    return {name: {"value": float(value), "target": target, "comparison": comparison, "margin": float(value - target),
                   "met": bool(value > target if comparison == ">" else value >= target)}
            for name, (value, target, comparison) in rows.items()}


def image_records(results: Sequence[ImageResult], counts: dict, modes: Sequence[str],
                  fusions: Sequence[str]) -> list[dict]:
    records = []
    for i, r in enumerate(results):
        c1 = counts["c1"]
        record = {"image": r.sample.image_path.name, "condition": r.sample.condition, "index": r.index,
                  "gt_boxes": len(r.sample.ground_truth),
                  "wem": {"condition": r.wem.condition, "severity": r.wem.severity, "rule": r.wem.rule,
                          "top2_spread": r.wem.top2_spread},
                  "experience": r.experience,
                  "c1": {"tp": int(c1.tp[i]), "fp": int(c1.fp[i]), "fn": int(c1.fn[i]), "f1": float(c1.f1[i])},
                  "modes": {}}
        for mode in modes:
            route, c2 = r.routes[mode], counts[mode]
            entry = {"condition": route.condition, "source": route.source, "severity": route.severity,
                     "filter": route.filter_name, "unchanged": r.route_info[mode]["unchanged"],
                     "gate_taken": r.route_info[mode].get("gate_taken"),
                     "c2": {"tp": int(c2.tp[i]), "fp": int(c2.fp[i]), "fn": int(c2.fn[i]), "f1": float(c2.f1[i])},
                     "delta_f1": float(c2.f1[i] - c1.f1[i])}
            for fusion in fusions:
                f = counts[f"{mode}/{fusion}"]
                entry[fusion] = {"tp": int(f.tp[i]), "fp": int(f.fp[i]), "fn": int(f.fn[i]), "f1": float(f.f1[i])}
            record["modes"][mode] = entry
        records.append(record)
    return records


def wem_table(results: Sequence[ImageResult]) -> dict:
    """Return the paper's Table I from this run's WEM labels (formatted with the quality package's evaluate_wem)."""
    from cadenet_evaluation.evaluate_wem import PAPER_OVERALL, PAPER_TABLE_I, primary_error

    labels = list(results[0].wem.probabilities) if results else list(CONDITIONS)
    confusion = {truth: dict.fromkeys(labels, 0) for truth in CONDITIONS}
    for r in results:
        confusion[r.sample.condition][r.wem.condition] += 1
    return _classifier_table(confusion, PAPER_TABLE_I, PAPER_OVERALL, primary_error)


def experience_tables(results: Sequence[ImageResult]) -> dict:
    """Accuracy and confusion of each experience label variant that labelled this run's images."""
    from cadenet_evaluation.evaluate_wem import primary_error

    out = {}
    variants = sorted({v for r in results for v, label in r.experience.items() if label})
    for variant in variants:
        labelled = [r for r in results if r.experience.get(variant)]
        labels = sorted({r.experience[variant] for r in labelled} | set(CONDITIONS))
        confusion = {truth: dict.fromkeys(labels, 0) for truth in CONDITIONS}
        for r in labelled:
            confusion[r.sample.condition][r.experience[variant]] += 1
        out[variant] = _classifier_table(confusion, None, None, primary_error)
    return out


def _classifier_table(confusion, paper_rows, paper_overall, primary_error) -> dict:
    rows, total, correct_total = {}, 0, 0
    for truth in TABLE_ORDER:
        row = confusion[truth]
        n, correct = sum(row.values()), row.get(truth, 0)
        total, correct_total = total + n, correct_total + correct
        rows[truth] = {"n": n, "correct": correct, "accuracy": correct / n if n else float("nan"),
                       "primary_error": primary_error(row, truth, n) if n else "---", "predicted": row}
        if paper_rows:
            paper_n, paper_correct, paper_error = paper_rows[truth]
            rows[truth]["paper"] = {"n": paper_n, "correct": paper_correct, "accuracy": paper_correct / paper_n,
                                    "primary_error": paper_error}
    overall = {"n": total, "correct": correct_total, "accuracy": correct_total / total if total else float("nan")}
    if paper_overall:
        overall["paper"] = {"n": paper_overall[0], "correct": paper_overall[1],
                            "accuracy": paper_overall[1] / paper_overall[0]}
    return {"rows": rows, "overall": overall, "confusion": confusion}


def build_metrics(results, evaluator, failures, modes: Sequence[str], floors: Mapping[str, float], args_summary: dict,
                  wall_s: float, experience_note: str, headline: str | None, curves: Mapping[str, dict]) -> dict:
    fusions = FUSIONS
    conditions = [r.sample.condition for r in results]
    counts = score_results(results, modes, list(fusions))
    vehicle_counts = score_results(results, modes, list(fusions), class_map=scoring.VEHICLE_MERGE)
    tables = mode_tables(conditions, counts, modes, list(fusions))
    vehicle_tables = mode_tables(conditions, vehicle_counts, modes, list(fusions))
    held_out = np.array([r.index % 2 == 1 for r in results]) if results else np.zeros(0, bool)
    odd_tables = {}
    if held_out.any():
        odd_counts = {k: v.select(held_out) for k, v in counts.items()}
        odd_tables = mode_tables(np.asarray(conditions)[held_out], odd_counts, modes, list(fusions))
    goal_fusion = "egnms_floor"
    end_to_end = [m for m in modes if MODES[m].end_to_end]
    return {
        "config": args_summary,
        "protocol": {
            "matching": "class-aware greedy by score, IoU >= 0.5, detections with conf >= 0.25",
            "class_mapping": "DAWN VOC names are COCO names -> COCO ids (cadenet_common.detections.COCO_ID); "
                             "only detections of DAWN's classes are scored: " +
                             ", ".join(Detections().class_name(c) for c in scoring.EVALUATED_CLASSES),
            "vehicle_view": "optional extra: car, truck, bus, train merged into one class",
            "macro": "mean of per-image values; the paper's Table II F1 columns are macro F1",
            "micro": "pooled TP/FP/FN",
            "flags": "F0 |dF1| < 0.01, F1 dF1 >= +0.01, F2 dF1 <= -0.01 (per image)",
            "fused": "EG-NMS(C1 as safety, C2 as quality, PEE map of the original, IoU 0.45); all kept boxes scored",
            "held_out": "odd-index images (index in DAWN order): the half not used for tuning",
        },
        "images": len(results), "failures": failures,
        "experience": experience_note,
        "modes": {m: {"label_source": MODES[m].label_source, "variant": MODES[m].variant,
                      "alternatives": list(MODES[m].alternatives), "choice": MODES[m].choice,
                      "description": MODES[m].description, "end_to_end": MODES[m].end_to_end,
                      "cape_variant": VARIANTS[MODES[m].variant].description,
                      "routes": {c: list(VARIANTS[MODES[m].variant].route(c)) for c in CONDITIONS}} for m in modes},
        "fusion": {"score_floors": dict(floors), "goal_fusion": goal_fusion, "curves": dict(curves),
                   "floor_rule": f"per goal mode, the highest fused recall on the even half with precision >= "
                                 f"C1's - {FLOOR_PRECISION_MARGIN}; other modes take the headline's floor"},
        "tables": tables, "vehicle_tables": vehicle_tables, "held_out_tables": odd_tables,
        "wem": wem_table(results), "experience_accuracy": experience_tables(results),
        "paper": {"table_ii": PAPER_TABLE_II, "micro": PAPER_MICRO},
        "headline": headline,
        "goals": {m: goal_check(tables[m], goal_fusion) for m in end_to_end},
        "goals_paper_fusion": {m: goal_check(tables[m], "egnms") for m in end_to_end},
        "goals_held_out": {m: goal_check(odd_tables[m], goal_fusion) for m in end_to_end if odd_tables},
        "speed": {"wall_s": wall_s, "images_per_s": len(results) / wall_s if wall_s > 0 else float("nan"),
                  "stages": evaluator.clock.summary(),
                  "cache_hits": dict(evaluator.cache.hits), "cache_misses": dict(evaluator.cache.misses)},
        "per_image": image_records(results, counts, modes, list(fusions)),
    }


def json_default(value):
    """Convert numpy scalars and arrays to JSON numbers and lists, anything else to its string."""
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
