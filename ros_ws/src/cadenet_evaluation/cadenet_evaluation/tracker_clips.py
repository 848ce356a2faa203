"""
tracker_clips: the KTT and the peer trackers on YOLO11n's real detections of the moving DAWN clips.

``benchmark_tracker clips`` scores identities, not only boxes, on a graph run's recording of the clips
(``evaluate_clips --split odd --rates 10 --save-events``): the safety stream only (each tracker gets the safety
topic's detections; the KTT also its candidates and the camera motion, as tracker_node gets them, replayed by
:func:`cadenet_evaluation.tracker_replay.replay` with the quality arrays left out). The ground truth's identities
are exact (:func:`cadenet_evaluation.detector_noise.clip_identities`). The peers start afresh at every clip (an
oracle scene cut; the KTT finds the cut itself from the camera motion), which can only favour them.

Scoring: motmetrics MOTA / IDF1 / ID switches per condition (the clips of a condition one after another) and over
all, class-aware (a box of another class is no match; IoU >= 0.5), as the DAWN tables match.
"""
from __future__ import annotations


import numpy as np

from cadenet_common.detections import Detections
from cadenet_evaluation.dawn import streams as dawn_streams

DEFAULT_CLIP_EVENTS = "results/clip_odd_events/events_10fps.pkl"
CLIP_FPS = 10.0  # the recording's rate (evaluate_clips --rates 10)


def clip_sequences(frames: list) -> dict:
    """Return {condition: [frame, ...] in index order}, in the DAWN tables' order of conditions."""
    by_condition = {}
    for frame in sorted(frames, key=lambda f: f.index):
        by_condition.setdefault(frame.condition, []).append(frame)
    return {c: by_condition[c] for c in dawn_streams.CONDITION_ORDER if c in by_condition}


def accumulate_class_aware(mm, truth: list, hypotheses: list):
    """Return a motmetrics accumulator of frames (gt ids, boxes, classes) against (hyp ids, boxes, classes)."""
    from cadenet_evaluation.benchmark_tracker import xyxy_to_xywh

    acc = mm.MOTAccumulator(auto_id=True)
    for (gt_ids, gt_boxes, gt_classes), (hyp_ids, hyp_boxes, hyp_classes) in zip(truth, hypotheses):
        distances = mm.distances.iou_matrix(xyxy_to_xywh(np.asarray(gt_boxes, np.float64).reshape(-1, 4)),
                                            xyxy_to_xywh(np.asarray(hyp_boxes, np.float64).reshape(-1, 4)),
                                            max_iou=0.5)
        if distances.size:
            distances[np.asarray(gt_classes)[:, None] != np.asarray(hyp_classes)[None, :]] = np.nan
        acc.update(list(gt_ids), list(hyp_ids), distances)
    return acc


def ktt_hypotheses(events: list, frames: list, config) -> dict:
    """Return frame index -> (ids, boxes, classes) of the KTT on the safety stream only, as tracker_node runs it."""
    from cadenet_evaluation.tracker_replay import replay

    ids: dict = {}
    tracks = replay([e for e in events if e[0] != "quality"], config, ids)
    empty = Detections.empty()
    out = {}
    for frame in frames:
        reported = tracks.get(frame.stamp, empty)
        out[frame.index] = (ids.get(frame.stamp, np.zeros(0, np.int64)), reported.boxes, reported.class_ids)
    return out


def peer_hypotheses(name: str, frames: list, safety: dict) -> dict:
    """Return frame index -> (ids, boxes, classes) of peer ``name``, a new tracker per clip (ids unique overall)."""
    from cadenet_evaluation.peer_trackers import confirmed_detections, make_peer, to_supervision

    clips = {}
    for frame in frames:
        clips.setdefault(frame.name.split("#")[0], []).append(frame)
    out, offset = {}, 0
    empty = Detections.empty()
    for clip in clips.values():
        tracker = make_peer(name, CLIP_FPS)
        largest = -1
        for frame in clip:
            ids, boxes, classes = confirmed_detections(tracker.update(to_supervision(safety.get(frame.stamp, empty))))
            out[frame.index] = (ids + offset, boxes, classes)
            largest = max(largest, int(ids.max()) if len(ids) else -1)
        offset += largest + 1
    return out


def load_recording(path) -> tuple:
    """Return (frames, events, safety detections by stamp) of an evaluate_clips --save-events pickle."""
    from cadenet_evaluation.evaluate_clips import read_recording

    recorded = read_recording(path)
    safety = {stamp: value for kind, stamp, value in recorded["events"] if kind == "safety"}
    return recorded["frames"], recorded["events"], safety


def score_trackers(mm, frames: list, identities: dict, hypotheses: dict) -> dict:
    """Return {tracker: {condition or OVERALL: metrics}} (motmetrics' compute_many over the conditions)."""
    from cadenet_evaluation.benchmark_tracker import METRICS

    conditions = clip_sequences(frames)
    handler = mm.metrics.create()
    out = {}
    for tracker, by_frame in hypotheses.items():
        accs = []
        for condition_frames in conditions.values():
            truth = [(identities[f.index], f.ground_truth.boxes, f.ground_truth.class_ids) for f in condition_frames]
            accs.append(accumulate_class_aware(mm, truth, [by_frame[f.index] for f in condition_frames]))
        table = handler.compute_many(accs, metrics=list(METRICS), names=list(conditions), generate_overall=True)
        out[tracker] = {row: {m: float(table.loc[row, m]) for m in METRICS} for row in table.index}
    return out
