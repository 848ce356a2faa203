"""
Fusing the safety detections of a frame with the quality stream's views of it (ROS-free).

The quality stream may look at one frame several times: the enhanced frame, overlapping tiles of it
(small objects at a larger scale, :mod:`cadenet_quality.tiles`), the original frame again. Each look is
a :class:`View`: its detections in frame pixels, its weight, the region it saw and its scale (detector
pixels per frame pixel). ``fuse`` merges them with the safety detections by one of ``FUSIONS``:

- ``wbf`` (ours, the default): weighted box fusion over views. Tile boxes cut by an inner tile edge are
  dropped first (the object lies whole in a neighbouring tile or in the full frame). The remaining boxes,
  highest score first, join the same-class cluster whose fused box they overlap most (IoU >= ``wbf_iou``),
  at most one box per view and cluster. A cluster's score is the weighted mean confidence over every view
  that could have seen it, a view that saw nothing counting 0: ``sum_members w_v f_v c_v / sum_covering
  w_v f_v``. A view covers a box if the box lies inside its region; ``f_v`` is its per-scale factor,
  ``min(1, h * scale_v / small_object_px)`` for a box of height ``h`` px (1 with ``small_object_px`` 0),
  so a view that saw an object at too few pixels is not held against it. Agreement between views raises
  the score, a lone look lowers it: that, not the detector's confidence alone, decides a box. A tile-only
  cluster lying mostly (intersection over its own area >= ``containment``) inside a larger cluster seen
  in a full frame is a part of that object and dropped. A cluster with a safety box is kept if its score is
  >= ``safety_min_score`` (0: every safety box is kept), one without if >= ``quality_min_score``. Its box
  is the score-weighted mean of its members'.
- ``egnms``: the paper's EG-NMS (:mod:`cadenet_quality.egnms`) of the safety detections and the pooled
  quality views (class-aware NMS over the views first, so a view never suppresses a box of another view
  more than EG-NMS would).
- ``nms``: the union of safety and quality detections under class-aware NMS at ``nms_iou``, by confidence:
  the plain two-detector union baseline.
- ``none``: the quality detections alone (the enhance-every-frame baseline); no safety box is published.

With ``egnms``, ``nms`` and ``none`` a quality box that stands for a safety box of the same class (IoU above
``nms_iou``: it suppressed it, or replaces it) is labelled ``STREAM_FUSED``, a surviving safety box
``STREAM_SAFETY`` with its own confidence.

Streams (``Detection.stream``, the contract the tracker relies on): ``STREAM_SAFETY`` = a safety box
republished unchanged (box, class and score exactly as the safety stream published it);
``STREAM_QUALITY`` = found by the quality stream only; ``STREAM_FUSED`` = a safety box combined with
quality evidence (its box and score are the fusion's). Scores of the other two are the fusion's (the
EG-NMS weighted score, the fused confidence, or the detector's confidence for ``nms``/``none``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cadenet_common.detections import Detections, iou_matrix, STREAM_FUSED, STREAM_QUALITY, STREAM_SAFETY
from cadenet_common.parameters import check_fields, parameter
from cadenet_quality.egnms import class_aware_nms, entropy_guided_nms
from cadenet_quality.tiles import inside

FUSIONS = ("wbf", "egnms", "nms", "none")


@dataclass(frozen=True)
class FusionConfig:
    """How the safety detections and the quality views of a frame become one detection array."""

    fusion: str = parameter("wbf", "wbf: weighted box fusion of the safety detections and every quality view "
                                   "(ours); egnms: the paper's EG-NMS; nms: class-aware NMS union at nms_iou; "
                                   "none: the quality detections alone", choices=FUSIONS, dynamic=True)
    wbf_iou: float = parameter(0.5, "wbf: IoU joining a box to a cluster of the same class", (0.0, 1.0),
                               dynamic=True)
    view_min_score: float = parameter(0.1, "quality-view boxes below this confidence are ignored (every fusion)",
                                      (0.0, 1.0), dynamic=True)
    weight_safety: float = parameter(0.5, "wbf: weight of the safety detections (below the quality views': the "
                                          "safety stream reports only boxes of conf >= 0.25, so its silence is "
                                          "weaker evidence)", (0.0, 100.0), dynamic=True)
    weight_enhanced: float = parameter(1.0, "wbf: weight of the enhanced full frame's detections", (0.0, 100.0),
                                       dynamic=True)
    weight_tiles: float = parameter(1.0, "wbf: weight of each tile's detections", (0.0, 100.0), dynamic=True)
    weight_original: float = parameter(1.0, "wbf: weight of the original frame re-detected (redetect_original)",
                                       (0.0, 100.0), dynamic=True)
    small_object_px: float = parameter(48.0, "wbf: a view counts against a box only in proportion to the box's "
                                             "height at that view's scale up to this many detector px (0 = always "
                                             "fully)", (0.0, 10000.0), dynamic=True)
    tile_edge_margin: float = parameter(2.0, "wbf: tile boxes within this many px of an inner tile edge are cut "
                                             "off and dropped", (0.0, 1000.0), dynamic=True)
    containment: float = parameter(0.7, "wbf: a tile-only box this much inside a larger full-frame box is a part "
                                        "of it and dropped (intersection over its own area; 1 = off)", (0.0, 1.0),
                                   dynamic=True)
    quality_min_score: float = parameter(0.21, "wbf: fused score a box without a safety detection needs",
                                         (0.0, 1.0), dynamic=True)
    safety_min_score: float = parameter(0.2, "wbf: fused score a safety detection needs to be kept (0 = every "
                                             "safety detection is kept; an unconfirmed one scores its confidence "
                                             "times weight_safety over every view's weight)", (0.0, 1.0),
                                        dynamic=True)

    def __post_init__(self):
        check_fields(self)


@dataclass
class View:
    """One look of the quality stream at a frame (see the module doc)."""

    name: str
    detections: Detections            # in frame pixels
    weight: float = 1.0
    region: np.ndarray | None = None  # (x0, y0, x1, y1) the view saw; None = the whole frame
    scale: float = 1.0                # detector px per frame px
    cut: np.ndarray | None = None     # per box: cut off by an inner tile edge (dropped)
    full_frame: bool = field(init=False)

    def __post_init__(self):
        self.full_frame = self.region is None


def _weighted_boxes(boxes: np.ndarray, weights: np.ndarray) -> np.ndarray:
    return (boxes * weights[:, None]).sum(axis=0) / max(float(weights.sum()), 1e-12)


def _coverage(views, box: np.ndarray, small_object_px: float) -> np.ndarray:
    """Per view: its weight times its per-scale factor if ``box`` lies inside its region, else 0."""
    height = float(box[3] - box[1])
    out = np.zeros(len(views))
    for v, view in enumerate(views):
        if view.region is not None and not inside(box[None], view.region)[0]:
            continue
        factor = min(1.0, height * view.scale / small_object_px) if small_object_px > 0 else 1.0
        out[v] = view.weight * factor
    return out


def weighted_box_fusion(safety: Detections, views, config: FusionConfig = FusionConfig(),
                        safety_scale: float = 1.0) -> Detections:
    """
    Return the ``wbf`` fusion of the module doc.

    ``views`` are the quality views; the safety detections are a full-frame view of weight ``weight_safety`` at
    ``safety_scale`` detector px per frame px.
    """
    all_views = [View("safety", safety, config.weight_safety, scale=safety_scale)] + list(views)
    parts, owners = [], []
    for v, view in enumerate(all_views):
        keep = np.ones(len(view.detections), bool) if v == 0 else view.detections.scores >= config.view_min_score
        if view.cut is not None:
            keep &= ~view.cut
        parts.append(view.detections.select(keep))
        owners.append(np.full(int(keep.sum()), v, np.int32))
    pooled = Detections.concatenate(parts)
    owner = np.concatenate(owners) if owners else np.zeros(0, np.int32)
    if len(pooled) == 0:
        return Detections.empty(names=safety.names)
    order = np.argsort(-pooled.scores, kind="stable")
    members: list[list[int]] = []
    cluster_boxes = np.zeros((0, 4), np.float64)
    cluster_class = np.zeros(0, np.int32)
    used = np.zeros((0, len(all_views)), bool)
    for i in order:  # a loop over boxes (tens), not pixels; IoU against every cluster at once
        box = pooled.boxes[i].astype(np.float64)
        overlap = iou_matrix(box[None], cluster_boxes)[0] if len(cluster_boxes) else np.zeros(0)
        overlap[(cluster_class != pooled.class_ids[i]) | used[:, owner[i]]] = -1.0
        best = int(np.argmax(overlap)) if len(overlap) else -1
        if best >= 0 and overlap[best] >= config.wbf_iou:
            members[best].append(i)
            index = np.array(members[best])
            weights = pooled.scores[index].astype(np.float64) * \
                np.array([all_views[o].weight for o in owner[index]])
            cluster_boxes[best] = _weighted_boxes(pooled.boxes[index].astype(np.float64), weights + 1e-12)
            used[best, owner[i]] = True
        else:
            members.append([i])
            cluster_boxes = np.vstack([cluster_boxes, box])
            cluster_class = np.append(cluster_class, pooled.class_ids[i])
            row = np.zeros((1, len(all_views)), bool)
            row[0, owner[i]] = True
            used = np.vstack([used, row])
    n = len(members)
    scores = np.zeros(n)
    has_safety = used[:, 0]
    seen_full = np.zeros(n, bool)
    for c, index in enumerate(members):
        coverage = _coverage(all_views, cluster_boxes[c], config.small_object_px)
        coverage[owner[index]] = np.maximum(coverage[owner[index]], 1e-12)  # a member always covers its box
        support = sum(coverage[owner[i]] * pooled.scores[i] for i in index)
        scores[c] = min(1.0, support / max(coverage.sum(), 1e-12))
        seen_full[c] = any(all_views[owner[i]].full_frame for i in index)
    keep = np.where(has_safety, scores >= config.safety_min_score, scores >= config.quality_min_score)
    if config.containment < 1.0:
        keep &= ~_contained(cluster_boxes, keep & seen_full, ~seen_full, config.containment)
    kept = np.flatnonzero(keep)
    kept = kept[class_aware_nms(cluster_boxes[kept], scores[kept], cluster_class[kept], config.wbf_iou)]
    out_boxes, out_scores, out_streams = [], [], []
    for c in kept:
        index = members[c]
        safety_member = [i for i in index if owner[i] == 0]
        if safety_member and len(index) == 1:  # a safety box without quality evidence: republished unchanged
            out_boxes.append(pooled.boxes[index[0]])
            out_scores.append(pooled.scores[index[0]])
            out_streams.append(STREAM_SAFETY)
        else:
            out_boxes.append(cluster_boxes[c])
            out_scores.append(scores[c])
            out_streams.append(STREAM_FUSED if safety_member else STREAM_QUALITY)
    return Detections(np.array(out_boxes, np.float32).reshape(-1, 4), np.array(out_scores, np.float32),
                      cluster_class[kept], streams=np.array(out_streams, np.uint8), names=safety.names)


def _contained(boxes: np.ndarray, anchors: np.ndarray, candidates: np.ndarray, threshold: float) -> np.ndarray:
    """Per box: a candidate lying ``threshold`` inside (of its own area) a larger anchor box."""
    out = np.zeros(len(boxes), bool)
    if not anchors.any() or not candidates.any():
        return out
    a, b = boxes[candidates], boxes[anchors]
    ix = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    iy = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    inner = (ix * iy) / np.maximum(area_a[:, None], 1e-12)
    out[np.flatnonzero(candidates)] = ((inner >= threshold) & (area_b[None, :] > area_a[:, None])).any(axis=1)
    return out


def pool_views(views, iou_threshold: float, min_score: float = 0.0) -> Detections:
    """Return every view's boxes of at least ``min_score`` (tile cuts dropped) under class-aware NMS: one set."""
    parts = []
    for view in views:
        keep = view.detections.scores >= min_score
        if view.cut is not None:
            keep &= ~view.cut
        parts.append(view.detections.select(keep))
    pooled = Detections.concatenate(parts)
    if len(pooled) == 0:
        return pooled
    return pooled.select(class_aware_nms(pooled.boxes, pooled.scores, pooled.class_ids, iou_threshold))


def nms_union(safety: Detections, quality: Detections, iou_threshold: float) -> Detections:
    """Return safety + quality under class-aware NMS by confidence; safety boxes unchanged, streams by origin."""
    pooled = Detections.concatenate([safety.with_stream(STREAM_SAFETY), quality.with_stream(STREAM_QUALITY)])
    if len(pooled) == 0:
        return pooled
    return pooled.select(class_aware_nms(pooled.boxes, pooled.scores, pooled.class_ids, iou_threshold))


def fuse(safety: Detections | None, views, reliability, config: FusionConfig, nms_iou: float,
         score_floor: float, safety_scale: float = 1.0) -> Detections:
    """
    Return the frame's published detections (``config.fusion``, see the module doc).

    ``safety`` None (never came) fuses the quality views alone; ``reliability`` is the frame's PEE map
    (for ``egnms``, and the ``reliability`` of every box).
    """
    from cadenet_quality.pee import reliability_at

    safety = Detections.empty() if safety is None else safety.with_stream(STREAM_SAFETY)
    if config.fusion == "wbf":
        fused = weighted_box_fusion(safety, views, config, safety_scale)
    else:
        quality = pool_views(views, nms_iou, config.view_min_score).with_stream(STREAM_QUALITY)
        if config.fusion == "egnms":
            fused = entropy_guided_nms(safety, quality, reliability, nms_iou, score_floor, keep_safety_scores=True)
        elif config.fusion == "nms":
            fused = nms_union(safety, quality, nms_iou)
        else:
            fused = quality
        fused = _mark_replacements(fused, safety, nms_iou)
    if config.fusion != "egnms":
        fused.reliability = reliability_at(reliability, fused.boxes) if len(fused) else fused.reliability
    return fused


def _mark_replacements(fused: Detections, safety: Detections, iou_threshold: float) -> Detections:
    """Relabel STREAM_FUSED the quality boxes that stand for a safety box of the same class (IoU > threshold)."""
    quality = np.flatnonzero(fused.streams == STREAM_QUALITY)
    if len(quality) and len(safety):
        overlap = iou_matrix(fused.boxes[quality], safety.boxes)
        same = fused.class_ids[quality][:, None] == safety.class_ids[None, :]
        fused.streams[quality[((overlap > iou_threshold) & same).any(axis=1)]] = STREAM_FUSED
    return fused
