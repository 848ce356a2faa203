"""EG-NMS of C1 and C2 as the quality node fuses them, and the score floor chosen on the even half."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from cadenet_common.detections import Detections, STREAM_QUALITY, STREAM_SAFETY
from cadenet_datasets import scoring
from cadenet_evaluation.dawn.evaluator import ImageResult
from cadenet_evaluation.dawn.modes import GOALS
from cadenet_quality.egnms import entropy_guided_nms, NMS_IOU

# --------------------------------------------------------------------------- fusion

FLOOR_GRID = tuple(round(0.01 * i, 2) for i in range(26))  # EG-NMS score floors tried, 0 .. 0.25
FLOOR_PRECISION_MARGIN = GOALS["fused_precision_drop"] / 2  # the floor is chosen with half the allowed drop


def fuse(result: "ImageResult", mode: str, score_floor: float = 0.0) -> Detections:
    """Return the quality node's EG-NMS (IoU 0.45) of C1 (safety) and the mode's C2 (quality), PEE of the original."""
    return entropy_guided_nms(result.detections["c1"].with_stream(STREAM_SAFETY),
                              result.detections[mode].with_stream(STREAM_QUALITY), result.reliability, NMS_IOU,
                              score_floor)


FUSIONS = ("egnms", "egnms_floor")  # the paper's EG-NMS (floor 0), and with the score floor chosen per mode


def add_fusions(results: Sequence["ImageResult"], modes: Sequence[str], floors: Mapping[str, float]) -> None:
    """``detections[f"{mode}/egnms"]`` (floor 0) and ``[f"{mode}/egnms_floor"]`` (``floors[mode]``)."""
    for result in results:
        for mode in modes:
            result.detections[f"{mode}/egnms"] = fuse(result, mode, 0.0)
            result.detections[f"{mode}/egnms_floor"] = fuse(result, mode, floors[mode])


def floor_curve(results: Sequence["ImageResult"], mode: str, floors: Sequence[float] = FLOOR_GRID) -> dict:
    """Micro precision / recall of the fused output per score floor, on the even half, the odd half and all."""
    gt = [r.sample.ground_truth for r in results]
    odd = np.array([r.index % 2 == 1 for r in results])
    halves = {"even": ~odd, "odd": odd, "all": np.ones(len(results), bool)}
    c1 = scoring.StreamCounts.from_matches([scoring.match_image(g, r.detections["c1"]) for g, r in zip(gt, results)])
    c2 = scoring.StreamCounts.from_matches([scoring.match_image(g, r.detections[mode]) for g, r in zip(gt, results)])
    curve = {half: {"c1": c1.select(mask).summary(), "c2": c2.select(mask).summary(), "fused": []}
             for half, mask in halves.items()}
    for floor in floors:
        fused = scoring.StreamCounts.from_matches(
            [scoring.match_image(g, fuse(r, mode, floor), confidence=0.0) for g, r in zip(gt, results)])
        for half, mask in halves.items():
            curve[half]["fused"].append({"floor": floor, **fused.select(mask).summary()})
    return curve


def choose_floor(curve: dict, margin: float = FLOOR_PRECISION_MARGIN) -> float:
    """
    On the even half.

    The floor with the highest fused recall whose precision is at least C1's minus ``margin``; the highest floor if none
    is.
    """
    even = curve["even"]
    allowed = [p for p in even["fused"] if p["precision"] >= even["c1"]["precision"] - margin]
    if not allowed:
        return float(even["fused"][-1]["floor"])
    return float(max(allowed, key=lambda p: (p["recall"], -p["floor"]))["floor"])
