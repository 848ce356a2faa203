"""The report of ``evaluate_graph``: report.md beside the figures (precision-recall and gains per condition)."""
from __future__ import annotations

import pathlib

from cadenet_evaluation.dawn import streams


def _fmt(value, digits=3, signed=False) -> str:
    if value is None or value != value:
        return "-"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def summary_rows(runs: dict, table_key: str = "tables") -> list[str]:
    """One Markdown row per run: safety and fused micro P / R, gains, macro and worst-condition F1, tracks."""
    rows = ["| run | safety P / R | fused P / R | ΔR | ΔP | macro F1 safety → fused (Δ) | worst ΔF1 | "
            "tracks P / R / F1 |", "|---|---|---|---|---|---|---|---|"]
    for name, run in runs.items():
        t = run[table_key]
        s, f, k = t["safety"]["all"], t["fused"]["all"], t["tracks"]["all"]
        gain = streams.gains(t["safety"], t["fused"])
        rows.append(f"| {name} | {_fmt(s['precision'])} / {_fmt(s['recall'])} | {_fmt(f['precision'])} / "
                    f"{_fmt(f['recall'])} | {_fmt(gain['all']['recall'], 4, True)} | "
                    f"{_fmt(gain['all']['precision'], 4, True)} | {_fmt(t['safety']['macro_f1'])} → "
                    f"{_fmt(t['fused']['macro_f1'])} ({_fmt(gain['macro_f1'], 4, True)}) | "
                    f"{_fmt(gain['worst_condition_f1'], 4, True)} ({gain['worst_condition']}) | "
                    f"{_fmt(k['precision'])} / {_fmt(k['recall'])} / {_fmt(k['f1'])} |")
    return rows


def condition_rows(run: dict, table_key: str = "tables") -> list[str]:
    t = run[table_key]
    conditions = [c for c in streams.CONDITION_ORDER if c in t["safety"]]
    rows = ["| condition | images | safety P / R / F1 | fused P / R / F1 | ΔR | ΔF1 | tracks P / R / F1 |",
            "|---|---|---|---|---|---|---|"]
    for c in conditions + ["all"]:
        s, f, k = t["safety"][c], t["fused"][c], t["tracks"][c]
        rows.append(f"| {c} | {s['images']} | {_fmt(s['precision'])} / {_fmt(s['recall'])} / {_fmt(s['f1'])} | "
                    f"{_fmt(f['precision'])} / {_fmt(f['recall'])} / {_fmt(f['f1'])} | "
                    f"{_fmt(f['recall'] - s['recall'], 4, True)} | {_fmt(f['f1'] - s['f1'], 4, True)} | "
                    f"{_fmt(k['precision'])} / {_fmt(k['recall'])} / {_fmt(k['f1'])} |")
    return rows


def goal_rows(runs: dict, fused: str = "defaults", table_key: str = "tables") -> tuple[list[str], dict]:
    """Return the issue's goals for ``fused`` against the safety stream and the baselines' fused streams."""
    tables = {"safety": runs[fused][table_key]["safety"], fused: runs[fused][table_key]["fused"]}
    for baseline in ("clahe", "union"):
        if baseline in runs:
            tables[baseline] = runs[baseline][table_key]["fused"]
    goals = streams.goal_check(tables, fused)
    rows = ["| goal | value | target | met |", "|---|---|---|---|"]
    for name, row in goals.items():
        rows.append(f"| {name} | {row['value']:+.4f} | {row['comparison']} {row['target']:+.2f} | "
                    f"{'yes' if row['met'] else '**no**'} |")
    return rows, goals


def plot_pr(output: pathlib.Path, runs: dict) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paced = {n: r for n, r in runs.items() if r["paced"]}
    conditions = [c for c in streams.CONDITION_ORDER if any(c in r["pr"]["fused"] for r in paced.values())]
    figure, axes = plt.subplots(1, max(1, len(conditions)), figsize=(4.2 * max(1, len(conditions)), 4), squeeze=False)
    for axis, condition in zip(axes[0], conditions):
        first = next(iter(paced.values()))
        points = first["pr"]["safety"].get(condition, [])
        axis.plot([p["recall"] for p in points], [p["precision"] for p in points], "k--", label="safety")
        for name, run in paced.items():
            points = run["pr"]["fused"].get(condition, [])
            line, = axis.plot([p["recall"] for p in points], [p["precision"] for p in points], label=name)
            point = run["tables"]["fused"][condition]
            axis.plot(point["recall"], point["precision"], "o", color=line.get_color())
        s = first["tables"]["safety"][condition]
        axis.plot(s["recall"], s["precision"], "ks")
        axis.set_title(f"{condition} (held-out, real nodes)")
        axis.set_xlabel("recall")
        axis.set_ylabel("precision")
        axis.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    figure.tight_layout()
    path = output / "pr_per_condition.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def plot_gains(output: pathlib.Path, runs: dict) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    paced = {n: r for n, r in runs.items() if r["paced"]}
    conditions = [c for c in streams.CONDITION_ORDER if c in next(iter(paced.values()))["tables"]["safety"]] + ["all"]
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / max(1, len(paced))
    for metric, axis in zip(("recall", "f1"), axes):
        for i, (name, run) in enumerate(paced.items()):
            t = run["tables"]
            values = [t["fused"][c][metric] - t["safety"][c][metric] for c in conditions]
            axis.bar(np.arange(len(conditions)) + i * width, values, width, label=name)
        axis.axhline(0, color="k", lw=0.8)
        axis.set_xticks(np.arange(len(conditions)) + width * (len(paced) - 1) / 2, conditions)
        axis.set_title(f"fused - safety {metric} per condition (held-out, real nodes)")
        axis.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    path = output / "gains_per_condition.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def write_report(output: pathlib.Path, metrics: dict) -> dict:
    """Write report.md and the figures; return their paths and a console summary."""
    runs = metrics["runs"]
    paced = {n: r for n, r in runs.items() if r["paced"]}
    lines = ["# The CADENet graph on DAWN's held-out half", "",
             f"`{metrics['command']}`: {metrics['frames']} held-out frames (the odd-index images of each condition, "
             f"sorted by name) replayed by `bag_player` through the real nodes (`cadenet_launch`'s graph, every node's "
             f"parameter file), the scene database seeded from the even (tuning) half only. Scored from the output "
             f"topics against `/dawn/ground_truth`: class-aware greedy matching at IoU 0.5, the safety stream at "
             f"conf 0.25, every other stream with every box it published. F1 per condition is pooled (micro); "
             f"macro F1 is their mean over the four conditions.", ""]
    figures = []
    if paced:
        lines += ["## Held-out half, real nodes, paced (the quality stream sees every frame)", ""]
        lines += summary_rows(paced) + [""]
        if "defaults" in paced:
            goal_table, goals = goal_rows(paced)
            lines += ["### Goals (shipped defaults against the safety stream and the baselines)", ""]
            lines += goal_table + [""]
            lines += ["### Per condition, shipped defaults", ""] + condition_rows(paced["defaults"]) + [""]
        for name, run in paced.items():
            if name != "defaults":
                lines += [f"### Per condition, {name}", ""] + condition_rows(run) + [""]
        unique = metrics["frames"] - metrics["near_duplicates"]
        lines += [f"## Without near-duplicates of the tuning half ({metrics['near_duplicates']} of {metrics['frames']} "
                  f"frames left out: {metrics['near_duplicate_basis']}; {unique} remain)", ""]
        lines += summary_rows(paced, "tables_without_near_duplicates") + [""]
        if "defaults" in paced:
            lines += goal_rows(paced, table_key="tables_without_near_duplicates")[0] + [""]
        figures = [plot_pr(output, runs), plot_gains(output, runs)]
        lines += [f"![precision-recall]({figures[0].name})", "", f"![gains]({figures[1].name})", ""]
    lines += ["## Speed and coverage", "",
              f"The quality detector alone (one thread, this machine, during the command): "
              f"{metrics['detector_alone_ms']:.1f} ms a frame; load average at the end "
              f"{', '.join(f'{x:.1f}' for x in metrics['load_average'])} on {metrics['cpu_count']} CPUs (the stage "
              f"times below over that are contention).", "",
              "| run | quality arrays / frames | quality latency p50 / p95 | "
              "pace timeouts | wall | per-stage p50 (ms) |", "|---|---|---|---|---|---|"]
    for name, run in runs.items():
        speed = run["speed"]
        stages = ", ".join(f"{k} {v:.0f}" for k, v in speed["stage_p50_ms"].items())
        lines.append(f"| {name} | {speed['quality_arrays']} / {speed['frames']} ({speed['coverage']:.0%}) | "
                     f"{_fmt(speed['latency_p50_ms'], 0)} / {_fmt(speed['latency_p95_ms'], 0)} ms | "
                     f"{speed['pace_timeouts']} | {speed['wall_s']:.0f} s | {stages} |")
    lines.append("")
    for name, run in runs.items():
        if not run["paced"]:
            lines += [f"### {name}: the camera's rate, 10 fps (fused = the quality array where one came, else the "
                      f"safety detections of the frame)", ""] + summary_rows({name: run}) + [""]
            if "tables_covered_frames" in run:
                lines += [f"On the {run['speed']['quality_arrays']} frames the quality stream covered:", ""]
                lines += summary_rows({name: run}, "tables_covered_frames") + [""]
    lines += ["## Weather", "", "Accuracy over the frames answered (a frame the stream skipped is not scored).", "",
              "| run | source | " + " | ".join(c for c in streams.CONDITION_ORDER) + " | all | answered |",
              "|---|---|" + "---|" * 6]
    for name, run in runs.items():
        for kind, label in (("weather", "`/cadenet/weather` (estimate of the frame)"),
                            ("routed", "condition the quality node routed by")):
            rows = run["weather"][kind]
            cells = " | ".join(_fmt(rows.get(c, {}).get("accuracy_answered")) for c in streams.CONDITION_ORDER)
            lines.append(f"| {name} | {label} | {cells} | {_fmt(rows['all']['accuracy_answered'])} | "
                         f"{rows['all']['answered']} / {rows['all']['frames']} |")
    lines.append("")
    agreement = metrics.get("offline_agreement")
    if agreement:
        lines += ["## The offline evaluator against the node", "",
                  f"The shipped defaults' recorded inputs of each frame (its safety detections, the weather the node "
                  f"held) through `cadenet_evaluation.dawn.node_pipeline`: identical published detections on "
                  f"{agreement['identical']} of {agreement['compared']} frames (largest box difference "
                  f"{agreement['max_box_difference_px']:.4f} px where the counts agree).", ""]
    lines += [f"Seeding: `{metrics['seeding'].splitlines()[0]}`", "", f"Wall time: {metrics['wall_s'] / 60:.1f} min "
              f"on {metrics['cpu_count']} CPUs.", ""]
    (output / "report.md").write_text("\n".join(lines))
    summary = "\n".join(summary_rows(paced)) if paced else "\n".join(summary_rows(runs))
    return {"report": output / "report.md", "figures": figures, "summary": summary}
