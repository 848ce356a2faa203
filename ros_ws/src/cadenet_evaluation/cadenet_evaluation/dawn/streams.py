"""
Scoring named detection streams on DAWN per condition, and the issue's goals for the quality stream.

A stream is one detection array per image (the safety topic, the fused quality topic, the tracks, a baseline's
output). Each is matched against the ground truth with ``cadenet_datasets.scoring`` (class-aware greedy matching,
IoU 0.5, DAWN's classes): the safety stream at the detector's confidence 0.25 (what its node publishes), every
other stream with every box it published (it decides itself what it publishes; its scores are the fusion's).

Per condition: micro (pooled) precision, recall and F1, and the per-image mean F1 (the paper's Table II "macro"
per condition). Across conditions: ``all`` pools every image; ``macro_f1`` is the unweighted mean over the
conditions of their pooled F1 (each weather counts once, whatever its image count), ``worst`` the smallest.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from cadenet_common.conditions import CONDITIONS
from cadenet_datasets import scoring

CONDITION_ORDER = CONDITIONS
# The goals of issue 10 for the fused quality stream, on the held-out half, through the real nodes.
GOALS = {
    "recall_gain_vs_safety": (0.05, ">="),
    "recall_gain_vs_clahe": (0.02, ">="),
    "recall_gain_vs_union": (0.0, ">"),
    "precision_vs_union": (0.0, ">="),
    "macro_f1_gain": (0.03, ">="),
    "worst_condition_f1_gain": (0.0, ">="),
    "precision_vs_safety": (-0.01, ">="),
}


def counts_of(ground_truth: Sequence, detections: Sequence, confidence: float) -> scoring.StreamCounts:
    """Per-image TP/FP/FN of one stream."""
    return scoring.StreamCounts.from_matches([scoring.match_image(g, d, confidence=confidence)
                                              for g, d in zip(ground_truth, detections)])


def score_streams(outputs: Mapping[str, Sequence], ground_truth: Sequence, conditions: Sequence[str]) -> dict:
    """
    Return the per-condition table of each named stream (one detection array per image, in image order).

    The stream named ``safety`` is scored at the safety detector's confidence (what its node publishes), every
    other stream with every box it published: the module doc's rule, in one place.
    """
    return {name: stream_table(conditions, counts_of(ground_truth, detections,
                                                     scoring.CONFIDENCE if name == "safety" else 0.0))
            for name, detections in outputs.items()}


def stream_table(conditions: Sequence[str], counts: scoring.StreamCounts) -> dict:
    """Per condition and over all images: images, TP/FP/FN, precision, recall, F1, per-image mean F1."""
    conditions = np.asarray(conditions)
    table = {}
    for condition in [c for c in CONDITION_ORDER if c in set(conditions.tolist())] + ["all"]:
        mask = np.ones(len(conditions), bool) if condition == "all" else conditions == condition
        summary = counts.select(mask).summary()
        table[condition] = {k: summary[k] for k in ("images", "tp", "fp", "fn", "precision", "recall", "f1",
                                                    "macro_f1")}
    present = [c for c in CONDITION_ORDER if c in table]
    table["macro_f1"] = float(np.mean([table[c]["f1"] for c in present])) if present else float("nan")
    return table


def gains(base: Mapping, other: Mapping) -> dict:
    """Return ``other`` minus ``base`` per condition (precision, recall, F1) and in macro / worst-condition F1."""
    present = [c for c in CONDITION_ORDER if c in base and c in other]
    out = {c: {k: other[c][k] - base[c][k] for k in ("precision", "recall", "f1")} for c in present + ["all"]}
    out["macro_f1"] = other["macro_f1"] - base["macro_f1"]
    out["worst_condition_f1"] = min(out[c]["f1"] for c in present) if present else float("nan")
    out["worst_condition"] = min(present, key=lambda c: out[c]["f1"]) if present else None
    return out


def goal_check(tables: Mapping[str, Mapping], fused: str, safety: str = "safety", clahe: str | None = "clahe",
               union: str | None = "union") -> dict:
    """Return each goal of ``GOALS`` for stream ``fused``: value, target, met (missing baselines are left out)."""
    f, s = tables[fused], tables[safety]
    gain = gains(s, f)
    values = {"recall_gain_vs_safety": gain["all"]["recall"], "macro_f1_gain": gain["macro_f1"],
              "worst_condition_f1_gain": gain["worst_condition_f1"],
              "precision_vs_safety": gain["all"]["precision"]}
    if clahe in tables:
        values["recall_gain_vs_clahe"] = f["all"]["recall"] - tables[clahe]["all"]["recall"]
    if union in tables:
        values["recall_gain_vs_union"] = f["all"]["recall"] - tables[union]["all"]["recall"]
        values["precision_vs_union"] = f["all"]["precision"] - tables[union]["all"]["precision"]
    out = {}
    for name, value in values.items():
        target, comparison = GOALS[name]
        met = value > target if comparison == ">" else value >= target
        out[name] = {"value": float(value), "target": target, "comparison": comparison, "met": bool(met),
                     "margin": float(value - target)}
    return out


def format_table(tables: Mapping[str, Mapping], base: str = "safety") -> str:
    """Return a Markdown table: per stream, P / R / F1 per condition and overall, gains over ``base``."""
    conditions = [c for c in CONDITION_ORDER if c in tables[base]]
    header = "| stream | " + " | ".join(f"{c} P / R / F1" for c in conditions + ["all"]) + \
        " | macro F1 | ΔR | ΔP | ΔmacroF1 | worst ΔF1 |"
    lines = [header, "|" + "---|" * (len(conditions) + 7)]
    for name, table in tables.items():
        cells = [f"{table[c]['precision']:.3f} / {table[c]['recall']:.3f} / {table[c]['f1']:.3f}"
                 for c in conditions + ["all"]]
        gain = gains(tables[base], table)
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {table['macro_f1']:.3f} | "
                     f"{gain['all']['recall']:+.4f} | {gain['all']['precision']:+.4f} | {gain['macro_f1']:+.4f} | "
                     f"{gain['worst_condition_f1']:+.4f} ({gain['worst_condition']}) |")
    return "\n".join(lines)
