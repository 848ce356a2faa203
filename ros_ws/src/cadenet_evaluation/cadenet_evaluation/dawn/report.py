"""
The DAWN evaluation's report: Markdown tables beside the paper's, figures, qualitative panels.

Written by ``evaluate_dawn`` into ``results/<run>/``:

- ``report.md``: the paper's Table II reproduced (GT routing, the paper's CAPE) beside the paper's
  numbers, the headline end-to-end mode per condition against the issue's goals, every routing
  mode and CAPE switch, the fusion, WEM's Table I, the experience stream's accuracy, the
  class-agnostic vehicle view, the held-out half, the panels and the speed;
- ``figures/``: per-condition F1 bars (C1 / C2 / fused), flag distributions, the WEM confusion
  matrix, delta per routing mode;
- ``panels/``: [GT | C1 | C2] PNGs for the paper's named images (foggy-058, haze-066, foggy-060)
  and, per condition, the images where C2 gains and loses most.

Matplotlib runs with the Agg backend; panels are drawn with OpenCV.
"""
from __future__ import annotations

import math
import pathlib
from typing import Sequence

import cv2
import numpy as np

from cadenet_datasets.scoring import FLAG_NAMES, match_image

TABLE_ORDER = ("snow", "rain", "sand", "fog")
NAMED_CASES = ("foggy-058", "haze-066", "foggy-060")  # the paper's Fig. 3 (a), (d), (f)
PANEL_WIDTH = 640
COLOURS = {"gt": (255, 255, 255), "tp": (60, 200, 60), "fp": (40, 40, 230), "fn": (0, 215, 255)}


# --------------------------------------------------------------------------- formatting

def _f(value, digits=3, signed=False) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def _flags(flags) -> str:
    return "/".join(str(flags[name]) for name in FLAG_NAMES) if isinstance(flags, dict) else "/".join(map(str, flags))


def _table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def table_ii_rows(c2_table: dict, paper: dict | None) -> list[list]:
    """Per condition + all: N, C1 F1, C2 F1, dF1, flags, micro dRecall [| paper N, C1, C2, dF1, flags]."""
    rows = []
    for name in (*TABLE_ORDER, "all"):
        if name not in c2_table:
            continue
        row = c2_table[name]
        label = "**all (macro)**" if name == "all" else name
        cells = [label, row["base"]["images"], _f(row["base"]["macro_f1"]), _f(row["other"]["macro_f1"]),
                 _f(row["delta_macro_f1"], signed=True), _flags(row["flags"]), _f(row["delta_recall"], 4, True),
                 f"{row['delta_tp']:+d}"]
        if paper is not None:
            p = paper[name]
            cells += [p["n"], _f(p["c1"]), _f(p["c2"]), _f(p["delta"], signed=True), _flags(p["flags"])]
        rows.append(cells)
    return rows


TABLE_II_HEADER = ["cond.", "N", "C1 F1", "C2 F1", "dF1", "F0/F1/F2", "dRecall (micro)", "dTP"]
PAPER_HEADER = ["paper N", "paper C1", "paper C2", "paper dF1", "paper F0/F1/F2"]


def _fused_pr(entry: dict, fusion: str) -> str:
    if fusion not in entry:
        return "n/a"
    row = entry[fusion]["all"]["other"]
    return f"{_f(row['precision'])} / {_f(row['recall'])}"


def mode_summary_rows(metrics: dict) -> list[list]:
    rows = []
    for mode, entry in metrics["tables"].items():
        c2 = entry["c2"]
        conditions = [c for c in TABLE_ORDER if c in c2]
        worst = min((c2[c]["delta_macro_f1"] for c in conditions), default=float("nan"))
        rows.append([f"`{mode}`", metrics["modes"][mode]["description"], _f(c2["all"]["base"]["macro_f1"]),
                     _f(c2["all"]["other"]["macro_f1"]), _f(c2["all"]["delta_macro_f1"], signed=True),
                     _f(c2["all"]["delta_recall"], 4, True), _f(c2["all"]["delta_precision"], 4, True),
                     _f(c2["fog"]["delta_macro_f1"], signed=True) if "fog" in c2 else "n/a",
                     _f(worst, signed=True), _flags(c2["all"]["flags"]), _fused_pr(entry, "egnms"),
                     f"{_fused_pr(entry, 'egnms_floor')} @{metrics['fusion']['score_floors'].get(mode, 0):.2f}"])
    return rows


MODE_HEADER = ["mode", "routing and CAPE", "C1 F1", "C2 F1", "dF1 (macro)", "dRecall (micro)", "dPrecision (micro)",
               "fog dF1", "worst cond. dF1", "F0/F1/F2", "EG-NMS P / R", "EG-NMS floor P / R"]


def fusion_rows(entry: dict, fusion: str) -> list[list]:
    rows = []
    c2, fused = entry["c2"], entry[fusion]
    for name in (*TABLE_ORDER, "all"):
        if name not in c2:
            continue
        b, q, f = c2[name]["base"], c2[name]["other"], fused[name]["other"]
        rows.append([name, *(f"{_f(s['precision'])} / {_f(s['recall'])} / {_f(s['f1'])}" for s in (b, q, f)),
                     *(f"{s['tp']}/{s['fp']}/{s['fn']}" for s in (b, q, f))])
    return rows


FUSION_HEADER = ["cond.", "C1 P / R / F1", "C2 P / R / F1", "fused P / R / F1", "C1 TP/FP/FN", "C2 TP/FP/FN",
                 "fused TP/FP/FN"]


def _params(params: dict) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in params.items())


def goal_rows(goals: dict) -> list[list]:
    names = {"micro_delta_recall": "micro dRecall (C2 - C1)", "macro_delta_f1": "macro dF1 (C2 - C1)",
             "min_condition_delta_f1": "worst condition dF1", "fog_delta_f1": "fog dF1",
             "fused_recall_over_c1": "fused recall - C1 recall", "fused_recall_over_c2": "fused recall - C2 recall",
             "fused_precision_vs_c1": "fused precision - C1 precision"}
    return [[names.get(k, k), _f(v["value"], 4, True), f"{v['comparison']} {_f(v['target'], 2, True)}",
             "met" if v["met"] else f"missed by {_f(abs(v['margin']), 4)}"] for k, v in goals.items()]


def classifier_rows(table: dict, with_paper: bool) -> list[list]:
    rows = []
    for name in TABLE_ORDER:
        row = table["rows"][name]
        cells = [name, row["n"], row["correct"], f"{100 * row['accuracy']:.1f}%", row["primary_error"]]
        if with_paper:
            p = row["paper"]
            cells += [p["n"], p["correct"], f"{100 * p['accuracy']:.1f}%", p["primary_error"]]
        rows.append(cells)
    o = table["overall"]
    cells = ["**overall**", o["n"], o["correct"], f"{100 * o['accuracy']:.1f}%", ""]
    if with_paper:
        cells += [o["paper"]["n"], o["paper"]["correct"], f"{100 * o['paper']['accuracy']:.1f}%", ""]
    rows.append(cells)
    return rows


def speed_rows(speed: dict) -> list[list]:
    return [[stage, s["calls"], s["computed_this_run"], _f(s["median_ms"], 1), _f(s["total_s_this_run"], 1),
             _f(s["total_s_cold"], 1)] for stage, s in speed["stages"].items()]


# --------------------------------------------------------------------------- markdown

def markdown(metrics: dict, figures: dict, panels: list) -> str:
    config, tables, headline = metrics["config"], metrics["tables"], metrics["headline"]
    speed = metrics["speed"]
    out = [f"# DAWN evaluation: C1 vs C2 ({metrics['images']} images)", "",
           f"Detector for C1 and C2: `{config['detector']}` (offline YOLO11n; the paper used YOLOv11m). "
           f"Matching: {metrics['protocol']['matching']}. Class mapping: {metrics['protocol']['class_mapping']}. "
           f"Class-aware throughout; the vehicle view below merges car/truck/bus/train. "
           f"F1 columns are macro (mean per image), as the paper's Table II; dRecall is micro (pooled). "
           f"Flags: {metrics['protocol']['flags']}.", "",
           f"DAWN: M. A. Kenk and M. Hassaballah, arXiv:2008.05402, 2020 (`{config['dawn']}`, "
           f"limit per condition: {config['limit_per_condition'] or 'none'}, split: {config['split']}). The paper "
           f"reports 1,327 images with 600 fog; the official release (this copy) has 1,027 with 300 fog.", ""]
    if metrics["failures"]:
        out += [f"Left out (undecodable): {', '.join(f['image'] for f in metrics['failures'])}", ""]
    if "gt_paper" in tables:
        c2 = tables["gt_paper"]["c2"]
        out += ["## Table II reproduced: GT routing, the paper's CAPE (`gt_paper`)", "",
                _table(TABLE_II_HEADER + PAPER_HEADER, table_ii_rows(c2, metrics["paper"]["table_ii"])), "",
                f"Micro: C1 F1 {_f(c2['all']['base']['f1'], 4)}, C2 F1 {_f(c2['all']['other']['f1'], 4)}, "
                f"dRecall {_f(c2['all']['delta_recall'], 4, True)} ({c2['all']['delta_tp']:+d} TP); paper: C1 "
                f"{metrics['paper']['micro']['c1_f1']:.4f}, C2 {metrics['paper']['micro']['c2_f1']:.4f}, dRecall "
                f"+{metrics['paper']['micro']['delta_recall']:.4f} (+{metrics['paper']['micro']['delta_tp']} TP).", ""]
    if headline:
        entry = tables[headline]
        out += [f"## Our system end to end: `{headline}`", "", metrics["modes"][headline]["description"] + ".", "",
                _table(TABLE_II_HEADER + PAPER_HEADER, table_ii_rows(entry["c2"], metrics["paper"]["table_ii"])), "",
                "### Goals (issue 4; end-to-end routing, offline YOLO11n)", "",
                _table(["goal", "value", "target", "result"], goal_rows(metrics["goals"][headline])), ""]
        if metrics.get("goals_held_out", {}).get(headline):
            out += ["Held-out half (odd-index images, not used for tuning):", "",
                    _table(["goal", "value", "target", "result"], goal_rows(metrics["goals_held_out"][headline])), ""]
    goal_modes = [m for m in metrics["fusion"].get("curves", {}) if m in metrics["goals"]]
    if len(goal_modes) > 1:
        rows = []
        for name, first in metrics["goals"][goal_modes[0]].items():
            label, _, target, _ = goal_rows({name: first})[0]
            rows.append([label, target, *(f"{_f(metrics['goals'][m][name]['value'], 4, True)} "
                                          f"{'met' if metrics['goals'][m][name]['met'] else 'missed'}"
                                          for m in goal_modes)])
        out += ["### Goals side by side (all 1,027 images; fused with each mode's own score floor)", "",
                _table(["goal", "target", *(f"`{m}`" for m in goal_modes)], rows), ""]
    out += ["## Routing modes and CAPE switches", "",
            "Each mode's C2 against the same C1; fused = EG-NMS(C1, C2, PEE).", "",
            _table(MODE_HEADER, mode_summary_rows(metrics)), ""]
    switch_modes = [m for m in ("gt_paper", "gt_no_guided", "gt_no_gate", "gt") if m in tables]
    if switch_modes:
        rows = []
        for mode in switch_modes:
            c2 = tables[mode]["c2"]
            variant = metrics["modes"][mode]["variant"]
            guided = "off" if variant in ("paper", "no_guided") else "on"
            gate = "off" if variant in ("paper", "no_gate") else "on"
            fog = c2.get("fog")
            rows.append([f"`{mode}`", guided, gate, _f(fog["delta_macro_f1"], signed=True) if fog else "n/a",
                         _flags(fog["flags"]) if fog else "n/a", _f(c2["all"]["delta_macro_f1"], signed=True),
                         _f(c2["all"]["delta_recall"], 4, True)])
        out += ["### CAPE switches under GT routing (they act on the fog branch only)", "",
                _table(["mode", "guided filter", "brightness gate", "fog dF1", "fog F0/F1/F2", "all dF1",
                        "dRecall"], rows), ""]
    fusion_mode = headline or next(iter(tables), None)
    fusion = metrics["fusion"]
    if fusion_mode:
        floor = fusion["score_floors"].get(fusion_mode)
        out += [f"## Fusion (EG-NMS of C1 and C2, `{fusion_mode}`): what the tracker gets", "",
                "Micro precision / recall / F1 per condition. EG-NMS as the paper (score floor 0):", "",
                _table(FUSION_HEADER, fusion_rows(tables[fusion_mode], "egnms")), ""]
        if floor is not None:
            out += [f"EG-NMS with the score floor {floor:.2f} (the quality node's `score_floor` parameter; "
                    f"{fusion['floor_rule']}):", "",
                    _table(FUSION_HEADER, fusion_rows(tables[fusion_mode], "egnms_floor")), ""]
            if "fusion_floor" in figures:
                out += [f"![fused precision/recall per score floor]({figures['fusion_floor']})", ""]
        if headline and metrics.get("goals_paper_fusion", {}).get(headline):
            out += ["Goals on the paper's EG-NMS (floor 0) instead:", "",
                    _table(["goal", "value", "target", "result"],
                           [r for r in goal_rows(metrics["goals_paper_fusion"][headline]) if "fused" in r[0]]), ""]
    variants = {metrics["modes"][m]["variant"]: metrics["modes"][m] for m in tables}
    rows = [[f"`{name}`", *(f"{m['routes'][c][0]} {_params(m['routes'][c][1])}".strip() for c in TABLE_ORDER)]
            for name, m in variants.items()]
    out += ["## CAPE variants (filter and parameter overrides per condition)", "",
            _table(["variant", *TABLE_ORDER], rows), ""]
    out += ["## WEM (paper's Table I)", "", _table(["cond.", "N", "correct", "acc.", "primary error", "paper N",
                                                   "paper correct", "paper acc.", "paper primary error"],
                                                   classifier_rows(metrics["wem"], True)), ""]
    if "wem_confusion" in figures:
        out += [f"![WEM confusion matrix]({figures['wem_confusion']})", ""]
    out += [f"Experience labels: {metrics['experience']}.", ""]
    for variant, table in (metrics.get("experience_accuracy") or {}).items():
        out += [f"`{variant}`: {100 * table['overall']['accuracy']:.1f}% overall", "",
                _table(["cond.", "N", "correct", "acc.", "primary error"], classifier_rows(table, False)), ""]
    vehicle_modes = [m for m in ("gt_paper", headline) if m and m in metrics["vehicle_tables"]]
    if vehicle_modes:
        rows = []
        for mode in dict.fromkeys(vehicle_modes):
            v = metrics["vehicle_tables"][mode]["c2"]["all"]
            rows.append([f"`{mode}`", _f(v["base"]["macro_f1"]), _f(v["other"]["macro_f1"]),
                         _f(v["delta_macro_f1"], signed=True), _f(v["delta_recall"], 4, True), _flags(v["flags"])])
        out += ["## Class-agnostic vehicle view (car, truck, bus, train merged)", "",
                _table(["mode", "C1 F1", "C2 F1", "dF1", "dRecall", "F0/F1/F2"], rows), ""]
    if headline and metrics.get("held_out_tables", {}).get(headline):
        out += [f"## Held-out half (odd-index images): `{headline}`", "",
                _table(TABLE_II_HEADER, table_ii_rows(metrics["held_out_tables"][headline]["c2"], None)), ""]
    out += ["## Figures", ""]
    out += [f"![{name}]({path})" for name, path in figures.items() if name not in ("wem_confusion", "fusion_floor")]
    out += ["", "## Qualitative panels [GT | C1 | C2]", "",
            "Boxes: white = ground truth, green = TP, red = FP, yellow = missed ground truth.", ""]
    out += [f"- {caption}: ![{pathlib.Path(path).stem}]({path})" for caption, path in panels]
    out += ["", "## Speed", "",
            f"{metrics['images']} images in {speed['wall_s']:.1f} s: {speed['images_per_s']:.2f} images/s "
            f"(whole evaluation, this run; {config['cpu_count']} CPU cores, shared). Cache hits "
            f"{sum(speed['cache_hits'].values())}, misses {sum(speed['cache_misses'].values())}: a warm cache "
            f"makes a rerun score only; 'cold' totals are what the cached work cost when it was computed. "
            f"The experience labels (embeddings + k-NN) took {speed.get('experience_labels_s', 0.0):.1f} s of it.", "",
            _table(["stage", "calls", "computed this run", "median ms", "total s this run", "total s cold"],
                   speed_rows(speed)), ""]
    return "\n".join(out)


def console_summary(metrics: dict) -> str:
    lines = []
    for mode in dict.fromkeys(m for m in ("gt_paper", metrics["headline"]) if m and m in metrics["tables"]):
        lines.append(f"\n{mode}: {metrics['modes'][mode]['description']}")
        lines.append(f"{'cond':<16}{'N':>5}{'C1 F1':>8}{'C2 F1':>8}{'dF1':>8}{'F0/F1/F2':>13}{'dRecall':>9}{'dTP':>6}"
                     f"   | paper {'N':>5}{'C1':>7}{'C2':>7}{'dF1':>8}{'F0/F1/F2':>13}")
        for row in table_ii_rows(metrics["tables"][mode]["c2"], metrics["paper"]["table_ii"]):
            lines.append(f"{str(row[0]).strip('*'):<16}{row[1]:>5}{row[2]:>8}{row[3]:>8}{row[4]:>8}{row[5]:>13}"
                         f"{row[6]:>9}{row[7]:>6}   |       {row[8]:>5}{row[9]:>7}{row[10]:>7}{row[11]:>8}"
                         f"{row[12]:>13}")
        c2 = metrics["tables"][mode]["c2"]["all"]
        lines.append(f"micro: C1 F1 {_f(c2['base']['f1'], 4)}  C2 F1 {_f(c2['other']['f1'], 4)}  dRecall "
                     f"{_f(c2['delta_recall'], 4, True)} (paper +0.0103)")
    lines.append("\nrouting modes:")
    lines.append(f"{'mode':<26}{'C2 F1':>7}{'dF1':>8}{'dRecall':>9}{'fog dF1':>9}{'worst':>8}{'F0/F1/F2':>14}"
                 f"{'EG-NMS P/R':>16}{'floor P/R @floor':>24}")
    for row in mode_summary_rows(metrics):
        lines.append(f"{row[0].strip('`'):<26}{row[3]:>7}{row[4]:>8}{row[5]:>9}{row[7]:>9}{row[8]:>8}{row[9]:>14}"
                     f"{row[10].replace(' ', ''):>16}{row[11].replace(' ', ''):>24}")
    curves = metrics["fusion"]["curves"]
    if curves:
        lines.append("EG-NMS score floors chosen on the even half: " + ", ".join(
            f"{m} {metrics['fusion']['score_floors'][m]:.2f}" for m in curves))
    if metrics["headline"]:
        lines.append(f"\ngoals ({metrics['headline']}):")
        for row in goal_rows(metrics["goals"][metrics["headline"]]):
            lines.append(f"  {row[0]:<34}{row[1]:>9}  {row[2]:<8} {row[3]}")
    wem = metrics["wem"]["overall"]
    lines.append(f"\nWEM accuracy {100 * wem['accuracy']:.1f}% ({wem['correct']}/{wem['n']}; paper 40.4%)")
    for variant, table in (metrics.get("experience_accuracy") or {}).items():
        e = table["overall"]
        lines.append(f"experience {variant} accuracy {100 * e['accuracy']:.1f}% ({e['correct']}/{e['n']})")
    speed = metrics["speed"]
    lines.append(f"speed: {metrics['images']} images in {speed['wall_s']:.1f} s = {speed['images_per_s']:.2f} img/s")
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def f1_figure(metrics: dict, mode: str):
    plt = _plt()
    fusion = metrics["fusion"]["goal_fusion"]
    c2, fused = metrics["tables"][mode]["c2"], metrics["tables"][mode][fusion]
    names = [c for c in (*TABLE_ORDER, "all") if c in c2]
    series = {"C1": [c2[n]["base"]["macro_f1"] for n in names],
              f"C2 ({mode})": [c2[n]["other"]["macro_f1"] for n in names],
              f"fused ({fusion})": [fused[n]["other"]["macro_f1"] for n in names]}
    if "gt_paper" in metrics["tables"] and mode != "gt_paper":
        series["C2 (gt_paper)"] = [metrics["tables"]["gt_paper"]["c2"][n]["other"]["macro_f1"] for n in names]
    paper = metrics["paper"]["table_ii"]
    figure, axes = plt.subplots(figsize=(9, 4.2))
    width = 0.8 / (len(series) + 1)
    x = np.arange(len(names))
    for i, (label, values) in enumerate(series.items()):
        axes.bar(x + i * width, values, width, label=label)
    axes.bar(x + len(series) * width, [paper[n]["c1"] for n in names], width, label="paper C1 (YOLOv11m)",
             color="lightgrey", edgecolor="grey")
    axes.set_xticks(x + width * len(series) / 2, names)
    axes.set_ylabel("macro F1 (IoU 0.5, conf 0.25)")
    axes.set_ylim(0, 1.15)
    axes.legend(fontsize=8, ncol=3, loc="upper center")
    axes.set_title(f"DAWN per-condition F1, C1 / C2 / fused ({metrics['images']} images)", fontsize=10)
    figure.tight_layout()
    return figure


def flags_figure(metrics: dict, modes: Sequence[str]):
    plt = _plt()
    figure, axes = plt.subplots(1, len(modes), figsize=(4.5 * len(modes), 3.8), squeeze=False)
    for axis, mode in zip(axes[0], modes):
        c2 = metrics["tables"][mode]["c2"]
        names = [c for c in TABLE_ORDER if c in c2]
        bottom = np.zeros(len(names))
        for flag, colour in zip(FLAG_NAMES, ("lightgrey", "tab:green", "tab:red")):
            values = np.array([c2[n]["flags"][flag] for n in names], float)
            axis.bar(names, values, bottom=bottom, color=colour, label={"F0": "F0 unchanged", "F1": "F1 improved",
                                                                        "F2": "F2 degraded"}[flag])
            bottom += values
        axis.set_title(f"flags, {mode}", fontsize=10)
        axis.set_ylabel("images")
    axes[0][0].legend(fontsize=8)
    figure.tight_layout()
    return figure


def modes_figure(metrics: dict):
    plt = _plt()
    modes = list(metrics["tables"])
    delta_f1 = [metrics["tables"][m]["c2"]["all"]["delta_macro_f1"] for m in modes]
    delta_recall = [metrics["tables"][m]["c2"]["all"]["delta_recall"] for m in modes]
    figure, axes = plt.subplots(figsize=(max(6, 1.1 * len(modes)), 4))
    x = np.arange(len(modes))
    axes.bar(x - 0.2, delta_f1, 0.4, label="macro dF1")
    axes.bar(x + 0.2, delta_recall, 0.4, label="micro dRecall")
    axes.axhline(0, color="black", linewidth=0.8)
    axes.axhline(0.05, color="tab:red", linestyle=":", linewidth=0.8, label="goal dRecall +0.05")
    axes.axhline(0.03, color="tab:purple", linestyle=":", linewidth=0.8, label="goal dF1 +0.03")
    axes.set_xticks(x, modes, rotation=30, ha="right", fontsize=8)
    axes.legend(fontsize=8)
    axes.set_title("C2 - C1 per routing mode", fontsize=10)
    figure.tight_layout()
    return figure


def floor_figure(metrics: dict):
    """Fused micro precision vs recall per EG-NMS score floor, with C1, C2 and the chosen floor."""
    plt = _plt()
    fusion = metrics["fusion"]
    mode = metrics["headline"]
    curve, chosen = fusion["curves"][mode], fusion["score_floors"][mode]
    figure, axes = plt.subplots(figsize=(6.5, 4.5))
    for half, style in (("even", "o-"), ("odd", "s--")):
        points = curve[half]["fused"]
        axes.plot([p["recall"] for p in points], [p["precision"] for p in points], style, markersize=3,
                  label=f"fused, {half} half")
        for p in points:
            if p["floor"] == chosen:
                axes.annotate(f"floor {chosen:.2f}", (p["recall"], p["precision"]), fontsize=8)
        axes.plot(curve[half]["c1"]["recall"], curve[half]["c1"]["precision"], "k" + style[0], label=f"C1, {half}")
        axes.plot(curve[half]["c2"]["recall"], curve[half]["c2"]["precision"], "r" + style[0], label=f"C2, {half}")
    axes.set_xlabel("micro recall")
    axes.set_ylabel("micro precision")
    axes.legend(fontsize=7)
    axes.set_title(f"EG-NMS score floor 0 .. 0.25 ({mode})", fontsize=10)
    figure.tight_layout()
    return figure


# --------------------------------------------------------------------------- panels

def _draw_boxes(image: np.ndarray, boxes: np.ndarray, colour, thickness: int) -> None:
    for x1, y1, x2, y2 in np.round(boxes).astype(int).tolist():
        cv2.rectangle(image, (x1, y1), (x2, y2), colour, thickness)


def _tile(image: np.ndarray, caption: str) -> np.ndarray:
    scale = PANEL_WIDTH / image.shape[1]
    tile = cv2.resize(image, (PANEL_WIDTH, max(1, int(round(image.shape[0] * scale)))), interpolation=cv2.INTER_AREA)
    bar = np.zeros((26, PANEL_WIDTH, 3), np.uint8)
    cv2.putText(bar, caption, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return np.vstack([bar, tile])


def panel_image(original: np.ndarray, enhanced: np.ndarray, ground_truth, c1, c2, c2_label: str) -> np.ndarray:
    """[GT | C1 | C2]: ground truth; C1's boxes on the original; C2's on the enhanced frame."""
    thickness = max(2, original.shape[1] // 400)
    gt_image = original.copy()
    _draw_boxes(gt_image, ground_truth.boxes, COLOURS["gt"], thickness)
    tiles = [_tile(gt_image, f"GT: {len(ground_truth)} boxes")]
    for name, image, detections in (("C1", original, c1), (c2_label, enhanced, c2)):
        match = match_image(ground_truth, detections)
        canvas = image.copy()
        _draw_boxes(canvas, ground_truth.boxes[~match.gt_matched], COLOURS["fn"], max(1, thickness - 1))
        scored = detections.boxes[match.scored]
        _draw_boxes(canvas, scored[match.is_tp], COLOURS["tp"], thickness)
        _draw_boxes(canvas, scored[~match.is_tp], COLOURS["fp"], thickness)
        tiles.append(_tile(canvas, f"{name}: TP {match.tp} FP {match.fp} FN {match.fn} F1 {match.f1:.3f}"))
    height = max(t.shape[0] for t in tiles)
    tiles = [np.vstack([t, np.zeros((height - t.shape[0], PANEL_WIDTH, 3), np.uint8)]) for t in tiles]
    return np.hstack(tiles)


def panel_choices(metrics: dict, results, mode: str) -> list[tuple[str, int]]:
    """(reason, result index): the paper's named images, then per condition the largest C2 gain and loss."""
    by_name = {r.sample.image_path.stem: i for i, r in enumerate(results)}
    chosen = [("the paper's named case", by_name[name]) for name in NAMED_CASES if name in by_name]
    records = metrics["per_image"]
    for condition in TABLE_ORDER:
        indices = [i for i, rec in enumerate(records) if rec["condition"] == condition and mode in rec["modes"]]
        if not indices:
            continue
        # largest |dF1|, ties broken by the change in TP
        key = [(records[i]["modes"][mode]["delta_f1"],
                records[i]["modes"][mode]["c2"]["tp"] - records[i]["c1"]["tp"]) for i in indices]
        best, worst = indices[int(np.argmax([k[0] + 1e-3 * k[1] for k in key]))], \
            indices[int(np.argmin([k[0] + 1e-3 * k[1] for k in key]))]
        if records[best]["modes"][mode]["delta_f1"] > 0:
            chosen.append((f"{condition}: largest gain", best))
        if records[worst]["modes"][mode]["delta_f1"] < 0:
            chosen.append((f"{condition}: largest loss", worst))
    return chosen


def write_panels(output: pathlib.Path, metrics: dict, results, modes: Sequence[str]) -> list[tuple[str, str]]:
    from cadenet_datasets.dawn import load_image
    from cadenet_quality.cape import enhance

    directory = output / "panels"
    directory.mkdir(parents=True, exist_ok=True)
    for stale in directory.glob("*.png"):  # panels of an earlier run of the same name
        stale.unlink()
    written = []
    for mode in modes:
        for reason, index in panel_choices(metrics, results, mode):
            result = results[index]
            route = result.routes[mode]
            original = load_image(result.sample.image_path)
            enhanced = enhance(original, route.condition, route.severity, filter_name=route.filter_name,
                               params=route.params).image
            delta = metrics["per_image"][index]["modes"][mode]["delta_f1"]
            label = f"C2 {route.filter_name} ({route.condition}, s={route.severity:.2f})"
            panel = panel_image(original, enhanced, result.sample.ground_truth, result.detections["c1"],
                                result.detections[mode], label)
            path = directory / f"{mode}_{result.sample.image_path.stem}.png"
            cv2.imwrite(str(path), panel)
            written.append((f"`{mode}`, {reason}, {result.sample.image_path.stem} (dF1 {delta:+.3f})",
                            str(path.relative_to(output))))
    return written


# --------------------------------------------------------------------------- all

def write_report(output: pathlib.Path, metrics: dict, results, panels: bool = True) -> dict:
    """Figures, panels and report.md under ``output``; returns their paths (relative to ``output``)."""
    from cadenet_evaluation.evaluate_wem import confusion_figure

    output = pathlib.Path(output)
    (output / "figures").mkdir(parents=True, exist_ok=True)
    plt = _plt()
    figures = {}
    tables = metrics["tables"]
    focus = [m for m in dict.fromkeys(("gt_paper", metrics["headline"])) if m and m in tables] or list(tables)[:1]
    made = {}
    if focus:
        made["f1_by_condition"] = f1_figure(metrics, focus[-1])
        made["flags"] = flags_figure(metrics, focus)
    if tables:
        made["modes"] = modes_figure(metrics)
    if metrics["headline"] in metrics["fusion"].get("curves", {}):
        made["fusion_floor"] = floor_figure(metrics)
    wem = metrics["wem"]
    made["wem_confusion"] = confusion_figure(
        wem["confusion"], list(next(iter(wem["confusion"].values()))),
        f"WEM on DAWN: {100 * wem['overall']['accuracy']:.1f}% overall (paper Table I: 40.4%)")
    for name, figure in made.items():
        path = output / "figures" / f"{name}.png"
        figure.savefig(path, dpi=110)
        plt.close(figure)
        figures[name] = str(path.relative_to(output))
    panel_list = write_panels(output, metrics, results, focus) if panels and results else []
    metrics["figures"], metrics["panels"] = figures, panel_list
    report_path = output / "report.md"
    report_path.write_text(markdown(metrics, figures, panel_list))
    return {"report": report_path, "figures": list(figures.values()) + [p for _, p in panel_list]}
