"""
GraphProbe: an rclpy node that records what the CADENet graph publishes.

Used by the demo, the safety benchmark and the system tests: it subscribes to the graph's
outputs (never to the camera, so it adds no image copies) and keeps, per topic, the arrival
time and the fields that matter of every message.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
import threading
import time

from cadenet_msgs.msg import DetectionArray, TrackArray, WeatherState
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from cadenet_common.ros import topics
from cadenet_common.ros.conversions import stamp_to_nanoseconds
from cadenet_common.ros.qos import BEST_EFFORT_QOS, LATCHED_QOS, RELIABLE_QOS


@dataclass
class Arrival:
    received: float        # time.monotonic() at arrival
    stamp_ns: int          # header stamp of the source frame
    count: int             # detections / tracks in the message
    processing_time: float
    message: object
    frame_sequence: int = 0  # as the publishing node counts its frames (from 0 at each start)


class GraphProbe(Node):
    def __init__(self, name: str = "cadenet_probe", keep_messages: bool = False, namespace: str = ""):
        # the graph's relative topic names resolve in ``namespace``, as the nodes' own do
        super().__init__(name, namespace=namespace or "/")
        self.keep_messages = keep_messages
        self.lock = threading.Lock()
        self.arrivals: dict[str, list[Arrival]] = defaultdict(list)
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.weather: list[WeatherState] = []
        for topic, kind, qos in ((topics.SAFETY_DETECTIONS, DetectionArray, RELIABLE_QOS),
                                 (topics.QUALITY_DETECTIONS, DetectionArray, BEST_EFFORT_QOS),
                                 (topics.TRACKS, TrackArray, RELIABLE_QOS)):
            self.create_subscription(kind, topic, lambda m, t=topic: self._record(t, m), qos)
        self.create_subscription(WeatherState, topics.WEATHER, self._on_weather, LATCHED_QOS)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 50)

    def _record(self, topic: str, msg) -> None:
        items = msg.detections if isinstance(msg, DetectionArray) else msg.tracks
        arrival = Arrival(time.monotonic(), stamp_to_nanoseconds(msg.header.stamp), len(items),
                          msg.processing_time, msg if self.keep_messages else None, int(msg.frame_sequence))
        with self.lock:
            self.arrivals[topic].append(arrival)

    def _on_weather(self, msg: WeatherState) -> None:
        with self.lock:
            self.weather.append(msg)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        with self.lock:
            for status in msg.status:
                self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.arrivals[topic])

    def summary(self, frames_in: int) -> dict:
        """Return the numbers the demo prints: counts, latency percentiles, drops, quality lag."""
        with self.lock:
            safety = list(self.arrivals[topics.SAFETY_DETECTIONS])
            quality = list(self.arrivals[topics.QUALITY_DETECTIONS])
            tracks = list(self.arrivals[topics.TRACKS])
            weather = list(self.weather)
            diagnostics = dict(self.diagnostics)
        latency = np.array([a.processing_time for a in safety]) * 1e3
        safety_stamps = np.array(sorted({a.stamp_ns for a in safety}), np.int64)
        # How late a quality result is, in safety frames: frames already answered when it came.
        lag_frames = []
        for q in quality:
            answered = [a.stamp_ns for a in safety if a.received <= q.received]
            lag_frames.append(sum(1 for s in answered if s > q.stamp_ns))
        span = (safety[-1].received - safety[0].received) if len(safety) > 1 else float("nan")
        return {
            "frames_in": frames_in,
            "safety_arrays_out": len(safety),
            "safety_unique_stamps": int(len(safety_stamps)),
            "safety_detections_total": int(sum(a.count for a in safety)),
            "safety_latency_ms_p50": float(np.percentile(latency, 50)) if len(latency) else None,
            "safety_latency_ms_p95": float(np.percentile(latency, 95)) if len(latency) else None,
            "safety_throughput_fps": (len(safety) - 1) / span if len(safety) > 1 and span > 0 else None,
            "dropped_frames": int(frames_in - len(safety_stamps)),
            "quality_arrays_out": len(quality),
            "quality_lag_frames_median": float(np.median(lag_frames)) if lag_frames else None,
            "track_arrays_out": len(tracks),
            "tracks_last": tracks[-1].count if tracks else None,
            "weather_states": len(weather),
            "weather_last": weather[-1].condition if weather else None,
            "diagnostics": diagnostics,
        }


class ProbeSpinner:
    """Spins a GraphProbe on a background thread (rclpy must be initialised)."""

    def __init__(self, probe: GraphProbe):
        self.probe = probe
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(probe)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self._stop = threading.Event()
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and rclpy.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.executor.remove_node(self.probe)
        self.probe.destroy_node()
