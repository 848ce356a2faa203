"""
Writing results the way every benchmark and evaluation of the project does.

A JSON of the numbers next to a figure of them, under ``results/<name>/``.
"""
from __future__ import annotations

import json
import pathlib


def write_json_and_figure(output: pathlib.Path, name: str, report: dict, figure, figure_name: str | None = None):
    """``<output>/<name>.json`` and the matplotlib ``figure`` as ``<output>/<figure_name or name>.png``."""
    output = pathlib.Path(output)
    output.mkdir(parents=True, exist_ok=True)
    json_path = output / f"{name}.json"
    json_path.write_text(json.dumps(report, indent=1, default=str))
    png_path = output / f"{figure_name or name}.png"
    figure.savefig(png_path, dpi=120)
    import matplotlib.pyplot as plt

    plt.close(figure)
    return json_path, png_path
