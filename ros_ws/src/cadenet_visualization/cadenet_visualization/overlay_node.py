"""
overlay_node: the reported tracks drawn on their camera frame, live, for RViz and rqt (optional, off by default).

Subscribes the camera (raw, or JPEG / PNG with ``camera_transport:=compressed``), /cadenet/tracks, the latched
/cadenet/weather and /cadenet/quality/detections (for the quality lag: how far behind the newest camera frame the
newest quality array's source frame was when it arrived, in camera time). It keeps the newest ``frames_kept``
frames; each TrackArray finds the frame of its stamp (the safety frame it was made of) and, at most ``rate`` times
a second, a worker draws it (cadenet_visualization.overlay: box, id, class, confidence, the stream that last
updated each track, coasting tracks thin; the latched weather and the quality lag on a status band) and publishes

- /cadenet/debug/tracks (sensor_msgs/Image, bgr8) with the source frame's header,
- /cadenet/debug/track_markers (visualization_msgs/ImageMarker, one closed polygon per track in its id's colour,
  living two publication periods) for viewers that overlay the image themselves,

both reliable (what RViz's and rqt's subscriptions ask for). The safety stream never waits for it: it is its own
process and only reads what the graph publishes. Bad frames are counted (errors.bad_image) and logged; the node
stays up. Diagnostics once per ``diagnostics_period``.
"""
from __future__ import annotations

import sys
import time

from builtin_interfaces.msg import Duration
from cadenet_msgs.msg import DetectionArray, TrackArray, WeatherState
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import ImageMarker

from cadenet_common.ros import topics
from cadenet_common.ros.camera_input import subscribe_camera
from cadenet_common.ros.conversions import bgr8_to_image, stamp_to_nanoseconds
from cadenet_common.ros.node_tools import (diagnostic_array, diagnostic_name, ErrorCounter, frame_to_bgr8,
                                           FrameIntake, LatestFrameWorker, spin_node)
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import BEST_EFFORT_QOS, LATCHED_QOS, RELIABLE_QOS, VIEWER_QOS
from cadenet_visualization.overlay import box_corners, draw_overlay, id_colour, live_status, RecentFrames
from cadenet_visualization.overlay_parameters import PARAMETERS


def track_markers(tracks, header, lifetime_s: float) -> list[ImageMarker]:
    """Return one closed polygon ImageMarker per track, in its id's colour, living ``lifetime_s``."""
    lifetime = Duration(sec=int(lifetime_s), nanosec=int((lifetime_s % 1.0) * 1e9))
    markers = []
    for t in tracks:
        blue, green, red = id_colour(int(t.id))
        outline = ColorRGBA(r=red / 255.0, g=green / 255.0, b=blue / 255.0, a=1.0)
        markers.append(ImageMarker(header=header, ns="cadenet_tracks", id=int(t.id) % 2**31, type=ImageMarker.POLYGON,
                                   action=ImageMarker.ADD, scale=2.0, outline_color=outline, filled=0,
                                   lifetime=lifetime, points=[Point(x=float(x), y=float(y))
                                                              for x, y in box_corners(t)]))
    return markers


class OverlayNode(Node):
    def __init__(self):
        super().__init__("overlay_node")
        self.params = declare_parameters(self, PARAMETERS)
        self.errors = ErrorCounter(self.get_logger())
        self.intake = FrameIntake(self.errors, compressed=self.params.camera_transport == "compressed")
        self.frames = RecentFrames(self.params.frames_kept)
        self.counts = {"track_arrays": 0, "throttled": 0, "tracks_without_frame": 0, "overlays_published": 0,
                       "markers_published": 0}
        self.weather: tuple[str, float] | None = None  # (condition, monotonic arrival)
        self.quality_lag: tuple[float, float] | None = None  # (s of camera time, monotonic arrival), newest array
        self.newest_frame_ns: int | None = None
        self._last_offer = -float("inf")
        self.overlay_publisher = self.create_publisher(Image, self.params.overlay_topic, VIEWER_QOS)
        self.marker_publisher = self.create_publisher(ImageMarker, self.params.markers_topic, VIEWER_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.worker = LatestFrameWorker(self._process, "overlay_worker",
                                        lambda text: self.errors.report("processing", text))
        subscribe_camera(self, self.params.camera_topic, self.params.camera_transport, self._on_image)
        self.create_subscription(TrackArray, self.params.tracks_topic, self._on_tracks, RELIABLE_QOS)
        self.create_subscription(WeatherState, self.params.weather_topic, self._on_weather, LATCHED_QOS)
        self.create_subscription(DetectionArray, self.params.quality_topic, self._on_quality, BEST_EFFORT_QOS)
        self.create_timer(self.params.diagnostics_period, self._publish_diagnostics)

    def _on_image(self, data: bytes, info: dict) -> None:  # info: rclpy passes it to a 2-argument callback
        frame = self.intake.accept(data, info)
        if frame is not None:
            stamp = stamp_to_nanoseconds(frame.header.stamp)
            self.frames.add(stamp, frame)
            self.newest_frame_ns = stamp if self.newest_frame_ns is None else max(self.newest_frame_ns, stamp)

    def _on_weather(self, msg: WeatherState) -> None:
        self.weather = (msg.condition, time.monotonic())

    def _on_quality(self, msg: DetectionArray) -> None:
        if self.newest_frame_ns is not None:
            lag = max(0.0, (self.newest_frame_ns - stamp_to_nanoseconds(msg.header.stamp)) * 1e-9)
            self.quality_lag = (lag, time.monotonic())

    def _on_tracks(self, msg: TrackArray) -> None:
        now = time.monotonic()
        self.counts["track_arrays"] += 1
        if now - self._last_offer < 1.0 / self.params.rate:
            self.counts["throttled"] += 1
            return
        frame = self.frames.get(stamp_to_nanoseconds(msg.header.stamp))
        if frame is None:  # its frame was replaced before the tracks came, or lost on the way
            self.counts["tracks_without_frame"] += 1
            return
        self._last_offer = now
        self.worker.offer((frame, msg, self._status(msg, now)))

    def _status(self, msg: TrackArray, now: float) -> list[str]:
        weather, weather_at = self.weather or (None, now)
        lag, lag_at = self.quality_lag or (None, now)
        return live_status(len(msg.tracks), weather, now - weather_at, lag, now - lag_at)

    def _process(self, item) -> None:
        frame, tracks, status = item
        bgr = frame_to_bgr8(frame, self.errors)  # a compressed frame is decoded here, only when it is drawn
        if bgr is None:
            return
        self.overlay_publisher.publish(bgr8_to_image(draw_overlay(bgr, tracks.tracks, status=status), frame.header))
        self.counts["overlays_published"] += 1
        for marker in track_markers(tracks.tracks, frame.header, 2.0 / self.params.rate):
            self.marker_publisher.publish(marker)
            self.counts["markers_published"] += 1

    def _publish_diagnostics(self) -> None:
        values = {**self.intake.diagnostic_values(), **self.counts, "frames_dropped": self.worker.dropped,
                  "frames_kept": len(self.frames), **self.errors.diagnostic_values()}
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values, *self.errors.status()))

    def close(self) -> None:
        self.worker.stop()


def main(args=None) -> int:
    sys.exit(spin_node(OverlayNode, args))


if __name__ == "__main__":
    main()
