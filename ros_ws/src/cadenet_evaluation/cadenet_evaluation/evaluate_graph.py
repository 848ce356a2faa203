"""
evaluate_graph: the real CADENet graph on DAWN's held-out half, scored from its output topics.

    evaluate_graph                                  # what `make eval` runs (about 40 minutes on 2 cores)
    evaluate_graph --configs defaults --limit 10    # a quick look: 20 frames, the shipped defaults only
    evaluate_graph --configs defaults,paper --no-real-rate --domain-id 23

What runs is what is measured. The command

1. builds the held-out bag: ``make_bag DAWN <data>/dawn_odd_bag --split odd`` (the odd-index images of each
   condition, sorted by name; 513 frames at 10 fps of bag time, with ``/dawn/ground_truth`` and ``/dawn/weather``);
2. seeds the scene database from the tuning half only: ``seed_sed --sed <data>/sed_even.sqlite3 --dawn DAWN
   --split even`` (and copies it fresh for every run, since the experience node appends to it);
3. runs the real nodes as processes (``cadenet_bringup.launcher``: graph.yaml, every node's own parameter file),
   once per configuration (``--configs``: the shipped defaults and the baselines ``paper``, ``clahe`` and
   ``union`` of ``cadenet_quality.pipeline.PRESETS``, each a set of quality_node parameters), with the bag
   player **paced** (``pace_topics``: each frame waits for the previous frame's quality detections and weather,
   so the quality stream sees every frame; the quality and experience nodes then run at normal priority, which
   changes how long a paced run takes, never what it publishes), and the shipped defaults once more at the
   **camera's real rate** (10 fps, no pacing, the shipped priorities: how many frames the quality stream covers,
   and its latency there); the player starts once every node's diagnostics are out (its models are loaded);
4. records every output topic (safety detections, the fused quality detections, tracks, weather, the quality
   feedback and timings) and scores them against the bag's ground truth per condition
   (``cadenet_evaluation.dawn.streams``: class-aware greedy matching at IoU 0.5; the safety stream at conf 0.25,
   every other stream with every box it published), on the whole held-out half and on it without the images
   that have a near-duplicate in the tuning half (cosine >= 0.95 of the scene embeddings);
5. checks that the offline evaluator agrees: the node's own pipeline (``dawn.node_pipeline``) fed the recorded
   safety detections and the weather the node held at each frame must publish what the node published;
6. writes ``results/<run>/``: report.md, metrics.json, pr_<condition>.png, gains.png.

Every choice the configurations embody was made on the even half (``evaluate_pipeline --split even``); the odd
half is only scored here.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import os
import pathlib
import shutil
import subprocess
import sys
import threading
import time

import numpy as np

from cadenet_common.detections import Detections
from cadenet_common.image_conversion import image_to_bgr8
from cadenet_common.ros.conversions import stamp_to_nanoseconds
from cadenet_evaluation.dawn import streams
from cadenet_quality.pipeline import PRESETS

CONFIGURATIONS = {"defaults": {}, **PRESETS}
# Nodes a paced run starts at normal priority: the player waits for their every frame, and niced on a machine
# shared with other jobs they would crawl; the 10 fps run, which measures latency, keeps the shipped niceness.
PACED_AT_NORMAL_PRIORITY = ("quality_node", "experience_node")
QUALITY_NODE = "quality_node"
DUPLICATE_THRESHOLD = 0.95


# --------------------------------------------------------------------------- data: the bag, the SED


@dataclass
class Frame:
    """One camera frame of the bag with its annotation."""

    index: int
    stamp: int               # header stamp, ns
    name: str
    condition: str
    ground_truth: Detections
    duplicate: bool = False  # has a near-duplicate in the tuning half


def build_bag(dawn: pathlib.Path, bag: pathlib.Path, split: str, limit: int) -> None:
    """Run make_bag for one half of DAWN (skipped when the bag is up to date)."""
    from cadenet_bag.make_bag import main as make_bag

    argv = [str(dawn), str(bag), "--split", split, "--rate", "10", "--skip-existing"]
    if limit:
        argv += ["--per-condition", str(limit)]
    if make_bag(argv) != 0:
        raise RuntimeError(f"make_bag {' '.join(argv)} failed")


def read_frames(bag: pathlib.Path) -> list[Frame]:
    """Return the bag's camera frames in order, with their ground truth and weather label."""
    from cadenet_bag.bagio import BagReader, CAMERA_TOPIC, GROUND_TRUTH_TOPIC, WEATHER_TOPIC

    names = json.loads((bag / "cadenet_manifest.json").read_text())["names"]
    truth, labels, stamps = {}, {}, []
    with BagReader(bag) as reader:
        cameras = reader.camera_topics or [CAMERA_TOPIC]  # raw or image_transport's .../compressed
        for topic, _, msg in reader.decoded([*cameras, GROUND_TRUTH_TOPIC, WEATHER_TOPIC]):
            stamp = stamp_to_nanoseconds(msg.header.stamp)
            if topic in cameras:
                stamps.append(stamp)
            elif topic == GROUND_TRUTH_TOPIC:
                truth[stamp] = Detections(
                    np.array([[d.x_min, d.y_min, d.x_max, d.y_max] for d in msg.detections], np.float32).reshape(-1, 4),
                    np.ones(len(msg.detections), np.float32), np.array([d.class_id for d in msg.detections], np.int32))
            else:
                labels[stamp] = msg.condition
    return [Frame(i, s, names[i] if i < len(names) else str(i), labels.get(s, "unknown"),
                  truth.get(s, Detections.empty())) for i, s in enumerate(stamps)]


def seed_database(dawn: pathlib.Path, sed: pathlib.Path, split: str, limit: int) -> str:
    """Seed the SED from one half with the experience stream's own command; return what it said."""
    command = ["seed_sed", "--sed", str(sed), "--dawn", str(dawn), "--split", split]
    if limit:
        command += ["--limit", str(limit)]
    help_text = subprocess.run(["seed_sed", "--help"], capture_output=True, text=True).stdout
    if "--split" not in help_text:
        raise RuntimeError("seed_sed has no --split option: the tuning-half scene database cannot be built")
    done = subprocess.run(["nice", "-n", "10", *command], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n"
                           f"{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return " ".join(command) + "\n" + done.stdout.strip()[-1500:]


def mark_near_duplicates(frames: list[Frame], dawn: pathlib.Path, threshold: float = DUPLICATE_THRESHOLD) -> str:
    """Flag the frames with a near-duplicate in the tuning half (scene embeddings, cosine >= ``threshold``)."""
    from cadenet_datasets.dawn import iter_samples, split_samples
    from cadenet_training.dawn_embeddings import embed_dawn
    from cadenet_experience.embedding import SceneEmbedder

    data = embed_dawn(dawn, SceneEmbedder(), progress=False)
    vectors = data.scene_embeddings if data.scene_embeddings is not None else data.embeddings
    by_name = {pathlib.Path(str(n)).stem: v for n, v in zip(data.names, vectors)}
    even = np.array([by_name[s.name] for s in split_samples(iter_samples(dawn), "even") if s.name in by_name])
    for frame in frames:
        vector = by_name.get(frame.name)
        frame.duplicate = bool(vector is not None and len(even) and float((even @ vector).max()) >= threshold)
    basis = "penultimate embedding" if data.scene_embeddings is not None else "scene descriptor"
    return f"{basis} of the experience stream, cosine >= {threshold}"


# --------------------------------------------------------------------------- recording a run


@dataclass
class Recording:
    """What one graph run published, by source-frame stamp."""

    name: str
    paced: bool
    overrides: dict
    safety: dict = field(default_factory=dict)
    fused: dict = field(default_factory=dict)
    quality_latency: dict = field(default_factory=dict)
    tracks: dict = field(default_factory=dict)
    weather: dict = field(default_factory=dict)      # stamp of the frame it was estimated from -> WeatherState fields
    feedback: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    extra_tracks: dict = field(default_factory=dict)  # label -> {stamp: tracks} of the extra tracker nodes
    # with record_events: the tracker's inputs in the order they arrived here, (kind, stamp ns, value); kinds
    # safety, quality, candidates (Detections) and motion ((affine or None, scene change, previous stamp ns))
    events: list = field(default_factory=list)
    exit_code: int = 0
    wall_s: float = 0.0


def _tracks(msg) -> Detections:
    items = msg.tracks
    return Detections(np.array([[t.x_min, t.y_min, t.x_max, t.y_max] for t in items], np.float32).reshape(-1, 4),
                      np.array([t.confidence for t in items], np.float32),
                      np.array([t.class_id for t in items], np.int32))


def graph_recorder(recording: Recording, extra_tracks: dict | None = None, record_events: bool = False):
    """
    Return an rclpy node that records every output topic of the graph into ``recording``.

    ``extra_tracks``: label -> TrackArray topic of further tracker nodes (recorded into ``recording.extra_tracks``).
    ``record_events``: also keep the tracker's inputs in their order of arrival (``Recording.events``), for replaying
    the tracker offline with other settings (``cadenet_evaluation.tracker_replay``).

    rclpy must be initialised (on the graph's domain); spin it with ``cadenet_bringup.probe.ProbeSpinner``.
    """
    from cadenet_msgs.msg import CameraMotion, DetectionArray, QualityFeedback, StageTimings, TrackArray, WeatherState
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from cadenet_common.ros import topics
    from cadenet_common.ros.conversions import msg_to_detections, stamp_to_nanoseconds as stamp
    from cadenet_common.ros.qos import BEST_EFFORT_QOS, LATCHED_QOS, RELIABLE_QOS

    r = recording
    lock = threading.Lock()

    def event(kind, msg, value):
        if record_events:
            r.events.append((kind, stamp(msg.header.stamp), value))

    def record(store, convert, kind=None):
        def callback(msg):
            value = convert(msg)
            with lock:
                store[stamp(msg.header.stamp)] = value
                if kind == "safety":  # what the tracker gets with it (0 x 0: unknown, the tracker decides)
                    event("frame_size", msg, (int(msg.image_width), int(msg.image_height)))
                if kind:
                    event(kind, msg, value)
        return callback

    def on_fused(msg):
        with lock:
            r.fused[stamp(msg.header.stamp)] = msg_to_detections(msg)
            r.quality_latency[stamp(msg.header.stamp)] = float(msg.processing_time)
            event("quality", msg, r.fused[stamp(msg.header.stamp)])

    def on_event(kind, convert):
        def callback(msg):
            with lock:
                event(kind, msg, convert(msg))
        return callback

    def motion(msg):
        affine = np.asarray(msg.affine, np.float64).reshape(2, 3) if msg.valid else None
        return affine, bool(msg.scene_change), stamp(msg.previous_stamp)

    def on_weather(msg):
        with lock:
            r.weather[stamp(msg.header.stamp)] = {
                "condition": msg.condition, "source": int(msg.source), "severity": float(msg.severity),
                "recommended_filter": msg.recommended_filter,
                "filter_parameters": dict(zip(msg.filter_parameter_names, msg.filter_parameter_values))}

    def on_diagnostics(msg):
        with lock:
            for status in msg.status:
                r.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    node = Node("cadenet_graph_recorder")
    node.create_subscription(DetectionArray, topics.SAFETY_DETECTIONS,
                             record(r.safety, msg_to_detections, "safety"), RELIABLE_QOS)
    if record_events:
        node.create_subscription(DetectionArray, topics.SAFETY_CANDIDATES, on_event("candidates", msg_to_detections),
                                 RELIABLE_QOS)
        node.create_subscription(CameraMotion, topics.CAMERA_MOTION, on_event("motion", motion), RELIABLE_QOS)
    node.create_subscription(DetectionArray, topics.QUALITY_DETECTIONS, on_fused, BEST_EFFORT_QOS)
    node.create_subscription(TrackArray, topics.TRACKS, record(r.tracks, _tracks), RELIABLE_QOS)
    node.create_subscription(WeatherState, topics.WEATHER, on_weather, LATCHED_QOS)
    node.create_subscription(QualityFeedback, topics.QUALITY_FEEDBACK, record(r.feedback, lambda m: {
        "condition": m.condition, "source": int(m.condition_source), "filter": m.filter_name}), RELIABLE_QOS)
    node.create_subscription(StageTimings, topics.QUALITY_TIMINGS, record(r.timings, lambda m: dict(
        zip(m.stages, m.durations))), RELIABLE_QOS)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, 50)
    for label, topic in (extra_tracks or {}).items():
        node.create_subscription(TrackArray, topic, record(r.extra_tracks.setdefault(label, {}), _tracks),
                                 RELIABLE_QOS)
    return node


def yaml_value(value) -> str:
    """Return ``value`` as ``-p name:=value`` must spell it for rcl to read it back with its type."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if "." in repr(value) or "e" in repr(value) else f"{value:.1f}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(yaml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return str(value)


def quality_overrides(values: dict) -> list[str]:
    """``quality_node:key:=value`` for the launcher, each value written as the node's YAML reads it back."""
    return [f"{QUALITY_NODE}:{key}:={yaml_value(value)}" for key, value in values.items()]


def run_graph_once(name: str, overrides: dict, bag: pathlib.Path, sed: pathlib.Path, paced: bool,
                   domain_id: int, log_dir: pathlib.Path, pace_timeout: float, frames: int,
                   node_overrides: list[str] = (), extra_tracker_nodes: dict | None = None,
                   record_events: bool = False) -> Recording:
    """
    Start the graph with ``overrides`` for quality_node and a fresh copy of ``sed``; play ``bag``; record.

    ``node_overrides``: further ``node:key:=value`` of any node. ``extra_tracker_nodes``: label -> list of
    ``key:=value`` for further tracker_node processes run beside the graph's on the same inputs (each publishing
    on ``cadenet/tracks_<label>``), recorded into ``Recording.extra_tracks``: a variant of the tracker measured on
    exactly the detections the shipped one got. A bag of compressed frames runs every camera node on
    ``camera_transport:=compressed``.
    """
    from tqdm import tqdm

    from cadenet_bringup.demo import transport_overrides
    from cadenet_bringup.graph_spec import camera_subscribers, core_split, graph_nodes, player_node
    from cadenet_bringup.supervisor import Graph, run_graph
    from cadenet_common.ros import topics

    recording = Recording(name, paced, dict(overrides))
    run_sed = log_dir / "sed.sqlite3"
    log_dir.mkdir(parents=True, exist_ok=True)
    for suffix in ("", "-wal", "-shm"):
        pathlib.Path(f"{run_sed}{suffix}").unlink(missing_ok=True)
    shutil.copyfile(sed, run_sed)
    node_overrides = quality_overrides(overrides) + [f"experience_node:sed_path:={run_sed.resolve()}"] + \
        list(node_overrides)
    node_overrides += transport_overrides(str(bag), node_overrides)
    if paced:  # what a paced run publishes does not depend on priorities, only how long it takes (module doc)
        node_overrides += [f"{node}:nice:=0" for node in PACED_AT_NORMAL_PRIORITY]
        # the player waits for each frame's weather: the experience stream answers every frame, whatever its share
        node_overrides.append("experience_node:cpu_share:=1.0")
    from cadenet_experience.weather_classifier import classifier_path_for

    classifier = classifier_path_for(sed)  # trained beside the SED by seed_sed; the copy above has none beside it
    if classifier.is_file():
        node_overrides.append(f"experience_node:weather_classifier:={classifier.resolve()}")
    nodes = graph_nodes(overrides=node_overrides)
    extra_topics = {}
    for label, tracker_overrides in (extra_tracker_nodes or {}).items():
        (base,) = graph_nodes(only=("tracker_node",), overrides=node_overrides)
        base.name = f"tracker_node_{label}"
        extra_topics[label] = f"{topics.TRACKS}_{label}"
        base.overrides = base.overrides + [f"tracks_topic:={extra_topics[label]}",
                                           f"timings_topic:={topics.TRACKER_TIMINGS}_{label}", *tracker_overrides]
        nodes.append(base)
    for node in nodes:
        if paced and node.name in PACED_AT_NORMAL_PRIORITY:
            node.nice = 0  # graph.yaml's start niceness too
    cameras = camera_subscribers(n.executable for n in nodes)
    player = [f"pace_topics:=['{topics.QUALITY_DETECTIONS}', '{topics.WEATHER}']", f"pace_timeout:={pace_timeout}"] \
        if paced else []
    nodes.append(player_node(str(bag), 1.0, cameras, overrides=player))
    core_split(nodes)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("ROS_LOCALHOST_ONLY", None)
    import rclpy

    from cadenet_bringup.probe import ProbeSpinner

    rclpy.init(domain_id=domain_id)
    spinner = ProbeSpinner(graph_recorder(recording, {k: "/" + v for k, v in extra_topics.items()}, record_events))
    start = time.perf_counter()
    progress = tqdm(total=frames, desc=f"{name} ({'paced' if paced else 'real rate'})", unit="frame")

    def tick():
        done = min(frames, len(recording.safety))
        if done != progress.n:
            progress.update(done - progress.n)
            progress.set_postfix(quality=len(recording.fused), refresh=False)

    try:
        graph = Graph(nodes, env=env, prefix_output=False, log_dir=log_dir)
        graph.check_realtime()  # as cadenet_launch: real time where granted, and the cores it lends
        for node in nodes[:-1]:
            graph.start_node(node)
        # the player starts once every node spins (its diagnostics are out): a node still loading its models
        # would leave the first frames unread, whatever the player's wait for subscriptions
        deadline = time.monotonic() + 600.0
        names = [n.name for n in nodes[:-1]]
        while time.monotonic() < deadline and graph.poll() is None and not all(
                any(key.endswith(f" {name}") or key.endswith(f"/{name}") for key in list(recording.diagnostics))
                for name in names):
            time.sleep(0.2)
        graph.start_node(nodes[-1])
        recording.exit_code = run_graph(graph, drain=5.0, on_tick=tick)
    finally:
        progress.close()
        time.sleep(0.5)
        spinner.close()
        rclpy.try_shutdown()
    recording.wall_s = time.perf_counter() - start
    return recording


# --------------------------------------------------------------------------- scoring


def stream_outputs(recording: Recording, frames: list[Frame]) -> dict:
    """Per frame: safety, fused (the safety detections where no quality array came), tracks."""
    empty = Detections.empty()
    safety = [recording.safety.get(f.stamp, empty) for f in frames]
    fused = [recording.fused.get(f.stamp, s) for f, s in zip(frames, safety)]
    tracks = [recording.tracks.get(f.stamp, empty) for f in frames]
    return {"safety": safety, "fused": fused, "tracks": tracks}


def score_frames(outputs: dict, frames: list[Frame]) -> dict:
    return streams.score_streams(outputs, [f.ground_truth for f in frames], [f.condition for f in frames])


def weather_accuracy(recording: Recording, frames: list[Frame]) -> dict:
    """/cadenet/weather per frame (the estimate made from it) and the condition the quality node routed by."""
    out = {}
    for kind, table in (("weather", recording.weather), ("routed", recording.feedback)):
        rows = {}
        for condition in [c for c in streams.CONDITION_ORDER if any(f.condition == c for f in frames)] + ["all"]:
            chosen = [f for f in frames if condition in ("all", f.condition)]
            answered = [f for f in chosen if f.stamp in table]
            correct = sum(table[f.stamp]["condition"] == f.condition for f in answered)
            rows[condition] = {"frames": len(chosen), "answered": len(answered),
                               "accuracy": correct / len(chosen) if chosen else float("nan"),
                               "accuracy_answered": correct / len(answered) if answered else float("nan")}
        out[kind] = rows
    return out


def detector_alone_ms(bag: pathlib.Path, repeat: int = 10) -> float:
    """Return the median time of quality_node's detector on the bag's first frame, alone on one thread (ms)."""
    from cadenet_bag.bagio import BagReader, CAMERA_TOPIC
    from cadenet_evaluation.dawn.node_pipeline import quality_detector
    from cadenet_quality.node_parameters import node_values

    with BagReader(bag) as reader:
        msg = next(m for _, _, m in reader.decoded([CAMERA_TOPIC]))
    image = image_to_bgr8(msg)  # as the node converts it
    detector, _ = quality_detector(node_values())
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        detector.detect(image)
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def latency_summary(recording: Recording, frames: list[Frame]) -> dict:
    latency = np.array([recording.quality_latency[f.stamp] for f in frames if f.stamp in recording.quality_latency])
    stages = {}
    for timing in recording.timings.values():
        for stage, seconds in timing.items():
            stages.setdefault(stage, []).append(seconds)
    player = next((v for k, v in recording.diagnostics.items() if k.endswith("bag_player")), {})
    return {"frames": len(frames), "quality_arrays": int(len(latency)),
            "coverage": len(latency) / max(1, len(frames)),
            "safety_arrays": sum(f.stamp in recording.safety for f in frames),
            "latency_p50_ms": float(np.percentile(latency, 50) * 1e3) if len(latency) else None,
            "latency_p95_ms": float(np.percentile(latency, 95) * 1e3) if len(latency) else None,
            "stage_p50_ms": {s: float(np.median(v) * 1e3) for s, v in stages.items()},
            "pace_timeouts": int(player.get("pace_timeouts", 0) or 0), "wall_s": recording.wall_s,
            "exit_code": recording.exit_code}


def precision_recall_curve(frames: list[Frame], detections: list, conditions: list[str] | None = None) -> dict:
    """Micro precision and recall per score threshold of a stream, per condition (for the PR plots)."""
    out = {}
    for condition in [c for c in streams.CONDITION_ORDER if any(f.condition == c for f in frames)]:
        chosen = [i for i, f in enumerate(frames) if f.condition == condition]
        scores = np.concatenate([detections[i].scores for i in chosen]) if chosen else np.zeros(0)
        thresholds = np.unique(np.quantile(scores, np.linspace(0, 1, 25))) if len(scores) else np.zeros(0)
        points = []
        for threshold in thresholds:
            counts = streams.counts_of([frames[i].ground_truth for i in chosen], [detections[i] for i in chosen],
                                       float(threshold))
            summary = counts.summary()
            points.append({"threshold": float(threshold), "precision": summary["precision"],
                           "recall": summary["recall"]})
        out[condition] = points
    return out


# --------------------------------------------------------------------------- offline agreement


def latched_at_frames(recording: Recording, frames: list[Frame]) -> list:
    """Return the latched weather the quality node held at each frame of a paced run: the newest stamped before it."""
    from cadenet_evaluation.dawn.node_pipeline import latched_from_label

    order = sorted(recording.weather)
    held, out, j = None, [], 0
    for frame in frames:
        while j < len(order) and order[j] < frame.stamp:
            state = recording.weather[order[j]]
            held = latched_from_label(state["condition"], state["source"], state["recommended_filter"],
                                      state["filter_parameters"])
            j += 1
        out.append(held)
    return out


def offline_agreement(recording: Recording, frames: list[Frame], bag: pathlib.Path, cache_path: pathlib.Path,
                      limit: int = 0) -> dict:
    """Run the node's pipeline offline on the recorded inputs of each frame; count frames with the same output."""
    from tqdm import tqdm

    from cadenet_bag.bagio import BagReader, CAMERA_TOPIC
    from cadenet_evaluation.dawn.cache import EvaluationCache
    from cadenet_evaluation.dawn.node_pipeline import CachedDetector, OfflineQualityNode, quality_detector
    from cadenet_quality.node_parameters import node_values

    values = node_values(None, recording.overrides)
    cache = EvaluationCache(cache_path)
    detector, detector_key = quality_detector(values)
    node = OfflineQualityNode(CachedDetector(detector, detector_key, cache), None, recording.overrides)
    latched = dict(zip((f.stamp for f in frames), latched_at_frames(recording, frames)))
    wanted = {f.stamp for f in frames if f.stamp in recording.fused and f.stamp in recording.safety}
    if limit:
        wanted = set(sorted(wanted)[:limit])
    same, compared, worst = 0, 0, 0.0
    mismatches = []
    try:
        with BagReader(bag) as reader:
            for _, _, msg in tqdm(reader.decoded([CAMERA_TOPIC]), total=len(frames), desc="offline check",
                                  unit="frame"):
                stamp = stamp_to_nanoseconds(msg.header.stamp)
                if stamp not in wanted:
                    continue
                image = image_to_bgr8(msg)  # as the node converts it
                result = node.process(image, recording.safety[stamp], latched[stamp])
                published = recording.fused[stamp]
                compared += 1
                if detections_equal(result.fused, published):
                    same += 1
                else:
                    mismatches.append(stamp)
                if len(result.fused) == len(published) and len(published):
                    worst = max(worst, float(np.abs(result.fused.boxes - published.boxes).max()))
                if compared % 20 == 0:
                    cache.commit()
    finally:
        cache.close()
    return {"compared": compared, "identical": same, "max_box_difference_px": worst,
            "mismatched_stamps": mismatches[:20]}


def detections_equal(a: Detections, b: Detections, box_tolerance: float = 1e-3, score_tolerance: float = 1e-5) -> bool:
    """Return whether two detection sets are the same boxes, classes, streams and scores (in order)."""
    return (len(a) == len(b) and np.array_equal(a.class_ids, b.class_ids) and np.array_equal(a.streams, b.streams)
            and bool(np.all(np.abs(a.boxes - b.boxes) <= box_tolerance))
            and bool(np.all(np.abs(a.scores - b.scores) <= score_tolerance)))


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="evaluate_graph", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dawn", type=pathlib.Path, default=None, help="DAWN root (default: $CADENET_SHARED/dawn)")
    parser.add_argument("--data", type=pathlib.Path, default=pathlib.Path("data"),
                        help="where the held-out bag and the tuning-half SED are made")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("results"))
    parser.add_argument("--run", default="graph_eval", help="results go to <output>/<run>")
    parser.add_argument("--configs", default=",".join(CONFIGURATIONS),
                        help=f"comma-separated configurations run paced: {', '.join(CONFIGURATIONS)} (none: only the "
                             f"10 fps run)")
    parser.add_argument("--no-real-rate", action="store_true", help="skip the 10 fps run of the defaults")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a quality_node parameter of the 'defaults' runs (evaluate another configuration)")
    parser.add_argument("--limit", type=int, default=0, help="only the first N images of each condition (before the "
                        "split, as seed_sed --limit: about N/2 held-out frames each; 0 = all)")
    parser.add_argument("--pace-timeout", type=float, default=30.0, help="s the player waits for a frame's outputs")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    parser.add_argument("--no-offline-check", action="store_true",
                        help="skip replaying the defaults' recorded inputs through the offline pipeline")
    parser.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("results/.cache/evaluate_dawn.sqlite3"))
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from cadenet_training.dawn_embeddings import dawn_root

    dawn = dawn_root(args.dawn, "evaluate_graph")
    if dawn is None:
        return 2
    from cadenet_evaluation.evaluate_pipeline import parse_config
    from cadenet_quality.node_parameters import node_values

    names = [n for n in args.configs.split(",") if n and n != "none"]
    try:
        extra = parse_config("defaults:" + ",".join(args.set))[1]
        node_values(overrides=extra)
    except ValueError as error:
        print(f"evaluate_graph: --set: {error}", file=sys.stderr)
        return 2
    unknown = [n for n in names if n not in CONFIGURATIONS]
    if unknown or not (names or not args.no_real_rate):
        print(f"evaluate_graph: unknown configuration(s) {unknown}; known: {list(CONFIGURATIONS)}", file=sys.stderr)
        return 2
    from cadenet_evaluation.graph_report import write_report

    start = time.perf_counter()
    suffix = f"_limit{args.limit}" if args.limit else ""
    bag = args.data / f"dawn_odd_bag{suffix}"
    sed = args.data / f"sed_even{suffix}.sqlite3"
    output = args.output / args.run
    output.mkdir(parents=True, exist_ok=True)
    try:
        build_bag(dawn, bag, "odd", args.limit)
        seeding = seed_database(dawn, sed, "even", args.limit)
    except RuntimeError as error:
        print(f"evaluate_graph: {error}", file=sys.stderr)
        return 2
    print(seeding)
    frames = read_frames(bag)
    duplicates_basis = mark_near_duplicates(frames, dawn)
    print(f"evaluate_graph: {len(frames)} held-out frames, {sum(f.duplicate for f in frames)} with a near-duplicate "
          f"in the tuning half ({duplicates_basis})")
    runs = [(name, True) for name in names] + ([] if args.no_real_rate else [("defaults", False)])
    recordings = []
    reference = detector_alone_ms(bag)
    print(f"evaluate_graph: the quality detector alone, one thread, in this process: {reference:.1f} ms a frame")
    for name, paced in runs:
        label = name if paced else f"{name}@10fps"
        overrides = {**CONFIGURATIONS[name], **(extra if name == "defaults" else {})}
        recording = run_graph_once(label, overrides, bag, sed, paced, args.domain_id,
                                   output / "logs" / label, args.pace_timeout, len(frames))
        recordings.append(recording)
        print(f"evaluate_graph: {label}: {len(recording.safety)} safety, {len(recording.fused)} quality, "
              f"{len(recording.tracks)} track arrays, {len(recording.weather)} weather states in "
              f"{recording.wall_s:.0f} s (exit {recording.exit_code})")
    agreement = None
    defaults = next((r for r in recordings if r.name == "defaults"), None)
    if defaults is not None and not args.no_offline_check:
        agreement = offline_agreement(defaults, frames, bag, args.cache)
        print(f"evaluate_graph: offline pipeline = node on {agreement['identical']} of {agreement['compared']} "
              f"frames")
    metrics = {"command": " ".join(["evaluate_graph", *(argv if argv is not None else sys.argv[1:])]),
               "dawn": str(dawn), "bag": str(bag), "sed": str(sed), "seeding": seeding,
               "frames": len(frames), "near_duplicates": sum(f.duplicate for f in frames),
               "near_duplicate_basis": duplicates_basis, "cpu_count": os.cpu_count(), "runs": {},
               "detector_alone_ms": reference, "load_average": os.getloadavg(),
               "offline_agreement": agreement}
    unique = [f for f in frames if not f.duplicate]
    for recording in recordings:
        outputs = stream_outputs(recording, frames)
        keep = [i for i, f in enumerate(frames) if not f.duplicate]
        metrics["runs"][recording.name] = {
            "paced": recording.paced, "overrides": recording.overrides,
            "tables": score_frames(outputs, frames),
            "tables_without_near_duplicates": score_frames({k: [v[i] for i in keep] for k, v in outputs.items()},
                                                           unique),
            "weather": weather_accuracy(recording, frames), "speed": latency_summary(recording, frames),
            "pr": {"fused": precision_recall_curve(frames, outputs["fused"]),
                   "safety": precision_recall_curve(frames, outputs["safety"])}}
        if not recording.paced:
            covered = [i for i, f in enumerate(frames) if f.stamp in recording.fused]
            metrics["runs"][recording.name]["tables_covered_frames"] = score_frames(
                {k: [v[i] for i in covered] for k, v in outputs.items()}, [frames[i] for i in covered])
    metrics["wall_s"] = time.perf_counter() - start
    report = write_report(output, metrics)
    (output / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    print(report["summary"])
    print(f"wrote {output / 'report.md'}, {output / 'metrics.json'} and {len(report['figures'])} figures "
          f"({metrics['wall_s'] / 60:.0f} min)")
    return 0 if all(r.exit_code == 0 for r in recordings) else 1


if __name__ == "__main__":
    sys.exit(main())
