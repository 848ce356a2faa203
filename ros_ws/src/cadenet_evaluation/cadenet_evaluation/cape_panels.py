"""
Before/after panels of each CAPE filter on a few DAWN images (Kenk and Hassaballah, 2020).

    python -m cadenet_evaluation.cape_panels [--dawn DIR] [--out results/cape_panels] [--per-condition 3]

Writes one PNG per condition (rows: images; columns: original, then each filter variant) and
``cape_panels.json`` with every call's parameters, diagnostics and stage times. Fog also shows
the paper's plain DCP (no guided filter, no brightness gate) beside this project's default, and
always includes the paper's examples foggy-058 / foggy-060 and the darkest (night) fog frame;
rain includes rain_storm-736, whose streak fraction takes the inpainting stage.
Exits 0 with a visible reason if the DAWN folder is absent.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import cv2
import numpy as np

from cadenet_quality.cape import DEFAULT_ROUTING, enhance

# (column title, filter name, parameter overrides) per condition
VARIANTS = {
    "fog": [("DCP paper (no guided, no gate)", "dark_channel_dehaze", {"guided_filter": 0, "brightness_gate": 0}),
            ("DCP + guided + gate (default)", "dark_channel_dehaze", {})],
    "rain": [("morphological derain", "morphological_derain", {})],
    "sand": [("CLAHE 2.0 on L", "clahe_lab", {})],
    "snow": [("CLAHE 2.0 on L", "clahe_lab", {})],
}
ALWAYS = {"fog": ("foggy-058", "foggy-060"), "rain": ("rain_storm-736",)}  # 736: streaks get inpainted


def wem_fog_severity(bgr: np.ndarray) -> float:
    """Return the paper's fog severity 1 - sigma_L / 35, clamped (WEM's rule, for the panels only)."""
    lightness = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB)[:, :, 0]
    return float(np.clip(1.0 - lightness.std() / 35.0, 0.0, 1.0))


def pick_samples(samples: list, count: int, condition: str) -> list:
    """Evenly spaced samples of one condition, plus the named examples (and, for fog, the darkest)."""
    chosen = [samples[i] for i in np.linspace(0, len(samples) - 1, count).round().astype(int)] if count else []
    named = [s for s in samples if s.name in ALWAYS.get(condition, ())]
    return list({s.name: s for s in named + chosen}.values())


def main(argv=None) -> int:
    from cadenet_datasets.dawn import default_dawn_root, iter_samples, load_image

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/cape_panels"))
    parser.add_argument("--per-condition", type=int, default=3, help="evenly spaced images per condition")
    parser.add_argument("--severity", type=float, default=0.5, help="severity for rain/sand/snow (fog: WEM's rule)")
    parser.add_argument("--width", type=int, default=480, help="panel column width, px")
    args = parser.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    root = args.dawn or default_dawn_root()
    if not root.is_dir():
        print(f"cape_panels: DAWN not found at {root}; nothing to do (set $CADENET_SHARED or --dawn)")
        return 0
    by_condition: dict[str, list] = {}
    for sample in iter_samples(root):
        by_condition.setdefault(sample.condition, []).append(sample)
    args.out.mkdir(parents=True, exist_ok=True)
    records = []
    for condition, variants in VARIANTS.items():
        samples = by_condition.get(condition, [])
        if not samples:
            continue
        chosen = pick_samples(samples, args.per_condition, condition)
        if condition == "fog":
            darkest = min(samples, key=lambda s: float(cv2.cvtColor(
                cv2.resize(load_image(s.image_path), (160, 90)), cv2.COLOR_BGR2LAB)[:, :, 0].mean()))
            chosen = list({s.name: s for s in chosen + [darkest]}.values())
        figure, axes = plt.subplots(len(chosen), len(variants) + 1, squeeze=False,
                                    figsize=(3.2 * (len(variants) + 1), 2.1 * len(chosen)))
        for row, sample in enumerate(tqdm(chosen, desc=f"cape_panels {condition}")):
            bgr = load_image(sample.image_path)
            severity = wem_fog_severity(bgr) if condition == "fog" else args.severity
            scale = args.width / bgr.shape[1]
            columns = [("original", bgr, "")]
            for title, name, params in variants:
                result = enhance(bgr, condition, severity, filter_name=name, params=params)
                note = f"s={severity:.2f}" + (" gated" if result.info.get("gate_taken") else "")
                if "rain_fraction" in result.info:
                    note += f" rho={result.info['rain_fraction']:.4f}"
                columns.append((title, result.image, note))
                records.append({"image": sample.name, "condition": condition, "variant": title,
                                "filter": result.filter_name, "severity": severity,
                                "parameters": result.parameters, "info": result.info,
                                "stage_times_ms": {k: v * 1e3 for k, v in result.stage_times.items()}})
            for col, (title, image, note) in enumerate(columns):
                axis = axes[row][col]
                small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                axis.imshow(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
                axis.set_xticks([])
                axis.set_yticks([])
                if row == 0:
                    axis.set_title(title, fontsize=8)
                if col == 0:
                    axis.set_ylabel(sample.name, fontsize=7)
                if note:
                    axis.set_xlabel(note, fontsize=7)
        figure.suptitle(f"CAPE on DAWN {condition} (routing: {DEFAULT_ROUTING[condition]})", fontsize=9)
        figure.tight_layout()
        path = args.out / f"cape_{condition}.png"
        figure.savefig(path, dpi=110)
        plt.close(figure)
        print(f"cape_panels: wrote {path}")
    (args.out / "cape_panels.json").write_text(json.dumps(records, indent=1))
    print(f"cape_panels: wrote {args.out / 'cape_panels.json'} ({len(records)} calls)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
