"""peer_comparison and tracker_clips: the verdict against the best peer, and the DAWN clips' scoring."""
from types import SimpleNamespace

import numpy as np
import pytest

from cadenet_common.detections import Detections
from cadenet_evaluation.benchmark_tracker import import_motmetrics
from cadenet_evaluation.peer_comparison import best_peer, OVERALL, peer_verdict
from cadenet_evaluation.peer_trackers import numpy_allows_trackers
from cadenet_evaluation.tracker_clips import accumulate_class_aware, clip_sequences, peer_hypotheses


def metrics(mota, idf1, switches):
    return {"mota": mota, "idf1": idf1, "num_switches": switches}


PEERS = {"A": {"s1": metrics(0.70, 0.60, 5), OVERALL: metrics(0.70, 0.60, 5)},
         "B": {"s1": metrics(0.65, 0.75, 9), OVERALL: metrics(0.65, 0.75, 9)}}


def test_the_best_peer_is_the_best_on_each_metric_and_the_switches_are_the_best_idf1_peers():
    best = best_peer(PEERS, "s1")
    assert (best["mota"], best["mota_peer"]) == (0.70, "A")
    assert (best["idf1"], best["idf1_peer"], best["num_switches"]) == (0.75, "B", 9)


def test_the_verdict_needs_every_metric_against_the_best():
    ours = {"s1": metrics(0.71, 0.76, 9), OVERALL: metrics(0.69, 0.80, 3)}
    verdict = peer_verdict(ours, PEERS, ["s1", OVERALL], strict=True)
    assert verdict["s1"]["met"]
    assert not verdict[OVERALL]["met"] and not verdict[OVERALL]["checks"]["mota"]  # 0.69 < A's 0.70
    level = peer_verdict({"s1": metrics(0.70, 0.75, 9)}, PEERS, ["s1"])
    assert level["s1"]["met"] and not peer_verdict({"s1": metrics(0.70, 0.75, 9)}, PEERS, ["s1"], strict=True)["s1"][
        "met"]
    margin = peer_verdict({"s1": metrics(0.71, 0.76, 9)}, PEERS, ["s1"], idf1_margin=0.02)
    assert not margin["s1"]["checks"]["idf1"]  # 0.76 < 0.75 + 0.02
    assert not peer_verdict({"s1": metrics(0.71, 0.76, 10)}, PEERS, ["s1"])["s1"]["checks"]["num_switches"]


def test_clip_scoring_is_class_aware():
    mm = import_motmetrics()
    box = np.array([[10.0, 10.0, 50.0, 90.0]])
    truth = [(np.array([1]), box, np.array([2]))] * 3
    same_class = [(np.array([7]), box, np.array([2]))] * 3
    other_class = [(np.array([7]), box, np.array([7]))] * 3
    handler = mm.metrics.create()
    right = handler.compute(accumulate_class_aware(mm, truth, same_class), metrics=["num_misses", "idf1"])
    wrong = handler.compute(accumulate_class_aware(mm, truth, other_class), metrics=["num_misses", "idf1"])
    assert int(right["num_misses"].iloc[0]) == 0 and float(right["idf1"].iloc[0]) == 1.0
    assert int(wrong["num_misses"].iloc[0]) == 3  # a truck's box does not find a car


def frame(index, name, condition, boxes):
    return SimpleNamespace(index=index, stamp=1000 + index, name=name, condition=condition,
                           ground_truth=Detections(boxes=boxes, scores=np.ones(len(boxes)),
                                                   class_ids=np.full(len(boxes), 2)))


def test_clips_are_grouped_by_condition_in_the_tables_order():
    frames = [frame(2, "snow-1#000", "snow", np.zeros((0, 4))), frame(0, "fog-1#000", "fog", np.zeros((0, 4))),
              frame(1, "fog-1#001", "fog", np.zeros((0, 4)))]
    grouped = clip_sequences(frames)
    assert list(grouped) == ["fog", "snow"] and [f.index for f in grouped["fog"]] == [0, 1]


@pytest.mark.skipif(not numpy_allows_trackers(), reason="trackers 2.6.1 needs numpy >= 2 (a system ROS install)")
def test_peers_restart_at_every_clip_with_ids_unique_over_the_clips():
    box = np.array([[100.0, 100.0, 200.0, 300.0]])
    frames = [frame(i, f"{clip}#{i % 5:03d}", "fog", box) for i, clip in enumerate(["a"] * 5 + ["b"] * 5)]
    safety = {f.stamp: Detections(boxes=box, scores=[0.9], class_ids=[2]) for f in frames}
    out = peer_hypotheses("ByteTrack", frames, safety)
    first = {int(i) for f in frames[:5] for i in out[f.index][0]}
    second = {int(i) for f in frames[5:] for i in out[f.index][0]}
    assert len(first) == 1 and len(second) == 1 and first != second  # one object per clip, two identities
    assert all(np.all(out[f.index][2] == 2) for f in frames if len(out[f.index][0]))  # the detection's class
