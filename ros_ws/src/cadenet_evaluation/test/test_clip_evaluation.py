"""evaluate_clips' goals and coverage, and tracker_replay driving the tracker as tracker_node does (numpy only)."""
from dataclasses import dataclass

import numpy as np
import pytest

from cadenet_common.detections import Detections, STREAM_FUSED, STREAM_QUALITY
from cadenet_evaluation.evaluate_clips import coverage_by_condition, goal_check
from cadenet_evaluation.tracker_replay import parse_sets, replay, score, typed
from cadenet_tracker.config import make_config

NS = 1_000_000_000
PERIOD_NS = NS // 10


@dataclass
class Frame:  # what evaluate_graph.read_frames gives
    index: int
    stamp: int
    name: str
    condition: str
    ground_truth: Detections


def boxes(*rows, score=0.9, stream=None):
    found = Detections(np.array(rows, np.float32).reshape(-1, 4), np.full(len(rows), score, np.float32),
                       np.full(len(rows), 2, np.int32))
    return found if stream is None else found.with_stream(stream)


def table(precision, recall, f1):
    return {"precision": precision, "recall": recall, "f1": f1}


def test_goal_check_reads_the_issue_goals_from_the_tables():
    tables = {"safety": {"fog": table(0.8, 0.5, 0.6), "rain": table(0.8, 0.5, 0.6), "all": table(0.8, 0.5, 0.6)},
              "tracks": {"fog": table(0.8, 0.58, 0.65), "rain": table(0.79, 0.52, 0.61),
                         "all": table(0.795, 0.56, 0.64)},
              "fused": {"fog": table(0.8, 0.6, 0.7), "rain": table(0.8, 0.6, 0.7), "all": table(0.8, 0.56, 0.66)}}
    goals = goal_check(tables, coverage=0.55)
    assert goals["tracks_recall_gain"]["value"] == pytest.approx(0.06) and goals["tracks_recall_gain"]["met"]
    precision = goals["tracks_precision_change"]
    assert precision["value"] == pytest.approx(-0.005) and precision["met"]
    # the worst condition (rain, +0.01) misses the +0.02 bar though the mean would not
    assert goals["worst_condition_tracks_f1_gain"]["value"] == pytest.approx(0.01)
    assert not goals["worst_condition_tracks_f1_gain"]["met"]
    assert goals["quality_coverage"]["met"] and goals["fused_recall_gain"]["met"]
    assert not goal_check(tables, coverage=0.3)["quality_coverage"]["met"]


def test_coverage_counts_the_frames_the_quality_stream_answered_per_condition():
    class Recording:
        quality_latency = {0: 0.2, 1: 0.4, 3: 0.3}

    frames = [Frame(i, i, f"f{i}", "fog" if i < 2 else "snow", Detections.empty()) for i in range(4)]
    cover = coverage_by_condition(Recording, frames)
    assert cover["fog"]["coverage"] == 1.0 and cover["snow"]["coverage"] == 0.5
    assert cover["all"] == {"frames": 4, "answered": 3, "coverage": 0.75, "lag_p50_ms": pytest.approx(300.0)}


def test_command_line_values_are_typed():
    assert parse_sets(["late_births=true,false", "report_min_hits=1,2", "late_birth_min_score=0.2"]) == {
        "late_births": [True, False], "report_min_hits": [1, 2], "late_birth_min_score": [0.2]}
    assert typed("history") == "history"
    with pytest.raises(ValueError):
        parse_sets(["report_min_hits"])


def _events(quality_lag_frames=3, frames=20, candidates=True):
    """
    Return the events of two objects, and the ground truth.

    One object seen by the safety stream; one only the quality stream finds (its arrays 3 frames late, every other
    frame), which the safety detector scores below its threshold (a candidate box) where ``candidates``.
    """
    events, truth = [], []
    for i in range(frames):
        stamp = i * PERIOD_NS
        motion = (np.eye(2, 3), i == 0, (i - 1) * PERIOD_NS)
        low = boxes([301, 199, 341, 281], score=0.15) if candidates else Detections.empty()
        events += [("candidates", stamp, low), ("safety", stamp, boxes([80, 60, 120, 140])),
                   ("motion", stamp, motion)]
        source = i - quality_lag_frames
        if source >= 0 and source % 2 == 0:
            events.append(("quality", source * PERIOD_NS,
                           Detections.concatenate([boxes([81, 61, 121, 141], stream=STREAM_FUSED),  # seen again
                                                   boxes([300, 200, 340, 280], score=0.6, stream=STREAM_QUALITY)])))
        truth.append(Frame(i, stamp, f"clip#{i:03d}", "fog", boxes([80, 60, 120, 140], [300, 200, 340, 280])))
    return events, truth


def test_replay_updates_once_per_safety_frame_and_the_quality_only_object_reaches_the_tracks():
    events, truth = _events()
    with_births = replay(events, make_config(late_births=True, frame_period=0.1))
    without = replay(events, make_config(late_births=False, frame_period=0.1))
    assert sorted(with_births) == [f.stamp for f in truth], "one reported array per safety frame, at its stamp"
    recall_with, recall_without = score(with_births, truth)["all"]["recall"], score(without, truth)["all"]["recall"]
    assert recall_without == pytest.approx(0.5, abs=0.05), "the safety object only"
    # from the first late array on (frame 3), kept by the candidates between the quality arrays
    assert recall_with >= 0.5 + 0.5 * 16 / 20, (recall_with, recall_without)
    # without candidates it is reported where its quality evidence is within the quality lag: less often
    alone = score(replay(_events(candidates=False)[0], make_config(late_births=True, frame_period=0.1)), truth)
    assert recall_without + 0.1 < alone["all"]["recall"] < recall_with


def test_replay_takes_a_safety_array_whose_motion_never_came():
    events, truth = _events()
    events = [e for e in events if not (e[0] == "motion" and e[1] == 5 * PERIOD_NS)]
    out = replay(events, make_config(frame_period=0.1))
    assert sorted(out) == [f.stamp for f in truth]
