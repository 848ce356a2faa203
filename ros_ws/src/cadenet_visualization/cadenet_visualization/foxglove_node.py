"""
foxglove_bridge: the graph, live in Foxglove (optional, off by default).

Starts the Foxglove SDK's WebSocket server on ``host``:``port`` (127.0.0.1 by default: only this machine can
connect; set ``host`` to an interface's address to let a laptop on the car's network in) and streams, each at its
source frame's stamp (cadenet_visualization.foxglove_streams): the camera as JPEG (a compressed camera passes
through as it came, a raw one is encoded at ``jpeg_quality``, at most ``max_image_rate`` frames a second), the
tracks, the safety and the quality detections as ImageAnnotations, and the weather. In Foxglove: Open connection,
Foxglove WebSocket, ``ws://127.0.0.1:8765``; an Image panel on /camera/image/compressed with the annotation
topics ticked. A port already in use stops the node at start (exit 2, not restarted). Bad frames are counted
(errors.bad_image) and logged; the node stays up.
"""
from __future__ import annotations

import sys
import time

from cadenet_msgs.msg import DetectionArray, TrackArray, WeatherState
from diagnostic_msgs.msg import DiagnosticArray
import foxglove
from rclpy.node import Node

from cadenet_common.ros import topics
from cadenet_common.ros.camera_input import subscribe_camera
from cadenet_common.ros.conversions import stamp_to_nanoseconds
from cadenet_common.ros.node_tools import (diagnostic_array, diagnostic_name, ErrorCounter, frame_to_bgr8,
                                           FrameIntake, LatestFrameWorker, spin_node)
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import BEST_EFFORT_QOS, LATCHED_QOS, RELIABLE_QOS
from cadenet_visualization.foxglove_parameters import PARAMETERS
from cadenet_visualization.foxglove_streams import FoxgloveStreams


class FoxgloveBridge(Node):
    def __init__(self):
        super().__init__("foxglove_bridge")
        self.params = declare_parameters(self, PARAMETERS, apply=self._apply)
        self.foxglove_context = foxglove.Context()
        self.streams = FoxgloveStreams(self.foxglove_context, self.params.jpeg_quality)
        # raises (the node exits 2) if the address cannot be bound, e.g. the port is taken
        self.server = foxglove.start_server(name="cadenet", host=self.params.host, port=self.params.port,
                                            context=self.foxglove_context)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{self.params.host}:{self.server.port}")
        self.errors = ErrorCounter(self.get_logger())
        self.intake = FrameIntake(self.errors, compressed=self.params.camera_transport == "compressed")
        self.throttled = 0
        self._last_frame = -float("inf")
        self.diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.worker = LatestFrameWorker(self._log_frame, "foxglove_camera",
                                        lambda text: self.errors.report("processing", text))
        subscribe_camera(self, self.params.camera_topic, self.params.camera_transport, self._on_image)
        self.create_subscription(TrackArray, self.params.tracks_topic, self._on_tracks, RELIABLE_QOS)
        self.create_subscription(DetectionArray, self.params.safety_topic,
                                 lambda msg: self._on_detections("safety", msg), RELIABLE_QOS)
        self.create_subscription(DetectionArray, self.params.quality_topic,
                                 lambda msg: self._on_detections("quality", msg), BEST_EFFORT_QOS)
        self.create_subscription(WeatherState, self.params.weather_topic, self._on_weather, LATCHED_QOS)
        self.create_timer(self.params.diagnostics_period, self._publish_diagnostics)

    def _apply(self, changes: dict) -> None:
        if "jpeg_quality" in changes:
            self.streams.jpeg_quality = changes["jpeg_quality"]

    def _on_image(self, data: bytes, info: dict) -> None:  # info: rclpy passes it to a 2-argument callback
        frame = self.intake.accept(data, info)
        if frame is None:
            return
        now = time.monotonic()
        if now - self._last_frame < 1.0 / self.params.max_image_rate:
            self.throttled += 1
            return
        self._last_frame = now
        self.worker.offer(frame)

    def _log_frame(self, frame) -> None:
        stamp = stamp_to_nanoseconds(frame.header.stamp)
        if self.intake.compressed:  # checked at intake: JPEG or PNG, streamed as it came
            self.streams.log_frame(stamp, frame.header.frame_id, compressed=frame.data, kind=frame.info.kind)
            return
        bgr = frame_to_bgr8(frame, self.errors)
        if bgr is not None:
            self.streams.log_frame(stamp, frame.header.frame_id, bgr=bgr)

    def _on_tracks(self, msg: TrackArray) -> None:
        self.streams.log_tracks(msg.tracks, stamp_to_nanoseconds(msg.header.stamp))

    def _on_detections(self, stream: str, msg: DetectionArray) -> None:
        self.streams.log_detections(stream, msg.detections, stamp_to_nanoseconds(msg.header.stamp))

    def _on_weather(self, msg: WeatherState) -> None:
        self.streams.log_weather(msg, stamp_to_nanoseconds(msg.header.stamp))

    def _publish_diagnostics(self) -> None:
        values = {**self.intake.diagnostic_values(), **{f"logged.{k}": n for k, n in self.streams.logged.items()},
                  "frames_throttled": self.throttled, "frames_dropped": self.worker.dropped,
                  "port": self.server.port, **self.errors.diagnostic_values()}
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values, *self.errors.status()))

    def close(self) -> None:
        self.worker.stop()
        self.server.stop()


def main(args=None) -> int:
    sys.exit(spin_node(FoxgloveBridge, args))


if __name__ == "__main__":
    main()
