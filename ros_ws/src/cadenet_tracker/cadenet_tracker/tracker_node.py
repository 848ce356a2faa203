"""
tracker_node: the Kalman temporal tracker (KTT) over both detection streams.

Subscribes the safety detections (reliable), the quality detections (best effort), both
``cadenet_msgs/DetectionArray`` stamped with their source camera frame, and the camera motion
(``cadenet_msgs/CameraMotion``, which safety_node publishes right after each frame's detections).
Quality arrays are only buffered; every safety array triggers one tracker update at its stamp, with
that frame's camera motion and scene-change flag (it waits up to ``camera_motion_wait`` s for them,
and not at all when nobody publishes them), which first fuses the buffered quality detections
(``late_fusion``: ignore, the paper's projection, or the history / out-of-sequence update), then
uses the frame's low-score candidate boxes from /cadenet/safety/candidates where they came (ByteTrack's second
stage; the safety node publishes them just before the detections), publishes ``cadenet_msgs/TrackArray`` on
/cadenet/tracks with the safety frame's header, and
``StageTimings`` on /cadenet/tracker/timings. Stamps going backwards (a bag restarting) reset the
tracker with a warning. Diagnostics once per ``diagnostics_period``.

All the algorithm lives in the ROS-free modules beside it (:mod:`cadenet_tracker.tracker` and its parts);
every ``TrackerConfig`` field is a parameter here, its default the tuned value. The other presets (``mot15``,
``paper``, ``sort``) are parameter files layered over the node's own (``config/presets/<name>.yaml``;
``cadenet_launch --preset tracker_node=paper``); a later file or ``-p`` overrides any of their values.
"""
from __future__ import annotations

from collections import OrderedDict
import sys
import time

from cadenet_msgs.msg import CameraMotion, DetectionArray, StageTimings, Track, TrackArray
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from cadenet_common.detections import COCO_NAMES
from cadenet_common.ros import topics
from cadenet_common.ros.camera_motion import msg_to_affine
from cadenet_common.ros.conversions import msg_to_detections, stamp_to_nanoseconds, stamp_to_seconds
from cadenet_common.ros.node_tools import (diagnostic_array, diagnostic_name, ErrorCounter, FirstOutputMark,
                                           LatencyWindow, spin_node)
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import BEST_EFFORT_QOS, RELIABLE_QOS
from cadenet_tracker.config import describe_config
from cadenet_tracker.input_sync import MotionSync
from cadenet_tracker.node_parameters import PARAMETERS, tracker_config
from cadenet_tracker.reporting import TrackSet
from cadenet_tracker.tracker import TemporalTracker

CANDIDATES_KEPT = 64  # frames of candidate boxes waiting for their detections
EXPIRY_CHECK_S = 0.01  # s between checks for safety arrays that waited camera_motion_wait for their motion


def track_set_to_msg(tracks: TrackSet, header, frame_sequence: int, processing_time: float) -> TrackArray:
    msg = TrackArray(header=header, frame_sequence=int(frame_sequence), processing_time=float(processing_time),
                     late_detections_fused=int(tracks.late_fused), mean_quality_lag=float(tracks.mean_late_lag))
    boxes = tracks.boxes.tolist()
    velocities = tracks.velocities.tolist()
    classes = tracks.class_ids.tolist()
    msg.tracks = [
        Track(id=int(tracks.ids[i]), class_id=int(classes[i]),
              class_name=COCO_NAMES[classes[i]] if 0 <= classes[i] < len(COCO_NAMES) else str(classes[i]),
              x_min=boxes[i][0], y_min=boxes[i][1], x_max=boxes[i][2], y_max=boxes[i][3],
              velocity_x=velocities[i][0], velocity_y=velocities[i][1], confidence=float(tracks.confidences[i]),
              age=float(tracks.ages[i]), hits=int(tracks.hits[i]),
              time_since_update=float(tracks.time_since_update[i]), updated_by=int(tracks.updated_by[i]))
        for i in range(len(tracks))]
    return msg


class TrackerNode(Node):
    def __init__(self):
        super().__init__("tracker_node")
        self.params = declare_parameters(self, PARAMETERS, validate=tracker_config, apply=self._apply)
        self.config = tracker_config(self.params.as_dict())
        self.tracker = TemporalTracker(self.config)
        self.errors = ErrorCounter(self.get_logger())
        self.first_output = FirstOutputMark(self.get_logger())
        self.latency = LatencyWindow()
        self.safety_frames = 0
        self.quality_arrays = 0
        self.late_fused = 0
        self.live_tracks = 0
        self.reported_tracks = 0
        self.motion_used = 0
        self.motion_missing = 0
        self.motion_mismatch = 0
        self.scene_changes = 0
        self.sync = MotionSync()
        self.candidates: OrderedDict = OrderedDict()  # stamp (ns) -> the frame's candidate Detections
        self.candidates_used = 0
        self.candidates_missing = 0
        self.publisher = self.create_publisher(TrackArray, self.params.tracks_topic, RELIABLE_QOS)
        self.timings = self.create_publisher(StageTimings, self.params.timings_topic, RELIABLE_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(DetectionArray, self.params.safety_topic, self._on_safety, RELIABLE_QOS)
        self.create_subscription(DetectionArray, self.params.quality_topic, self._on_quality, BEST_EFFORT_QOS)
        self.create_subscription(DetectionArray, self.params.candidates_topic, self._on_candidates, RELIABLE_QOS)
        self.create_subscription(CameraMotion, self.params.camera_motion_topic, self._on_motion, RELIABLE_QOS)
        # Releases safety arrays whose camera motion did not come in time; it runs only while one waits (an idle
        # 100 Hz timer costs rclpy about 9 % of a core, taken from the background streams' core).
        self.expiry_timer = self.create_timer(EXPIRY_CHECK_S, self._on_timer)
        self.expiry_timer.cancel()
        self.create_timer(self.params.diagnostics_period, self._publish_diagnostics)
        self.get_logger().info(f"tracker ready: {describe_config(self.config)}; late_fusion "
                               f"{self.config.late_fusion}, max_age {self.config.max_age} frames")

    def _apply(self, changes: dict) -> None:
        """Apply a run-time change of any tracker parameter: it takes effect with the next update."""
        self.config = tracker_config(self.params.as_dict())
        self.tracker.config = self.config

    def _on_quality(self, msg: DetectionArray) -> None:
        try:
            self.tracker.add_late(stamp_to_seconds(msg.header.stamp), msg_to_detections(msg))
            self.quality_arrays += 1
        except Exception as error:  # a malformed array must not take the node down
            self.errors.report("bad_quality_array", f"{type(error).__name__}: {error}")

    def _on_candidates(self, msg: DetectionArray) -> None:
        try:
            self.candidates[stamp_to_nanoseconds(msg.header.stamp)] = msg_to_detections(msg)
        except Exception as error:  # a malformed array must not take the node down
            self.errors.report("bad_candidates_array", f"{type(error).__name__}: {error}")
            return
        while len(self.candidates) > CANDIDATES_KEPT:
            self.candidates.popitem(last=False)

    def _frame_candidates(self, stamp: int):
        """Return the frame's candidate boxes (None where none came: the tracker runs on the detections alone)."""
        low = self.candidates.pop(stamp, None)
        for older in [s for s in self.candidates if s < stamp]:  # frames the tracker will never update
            del self.candidates[older]
        if low is not None:
            self.candidates_used += 1
        elif self.tracker.config.low_score_min < 1.0 and self.count_publishers(self.params.candidates_topic):
            self.candidates_missing += 1
        return low

    def _on_safety(self, msg: DetectionArray) -> None:
        expect = self.count_publishers(self.params.camera_motion_topic) > 0
        ready = self.sync.safety(stamp_to_nanoseconds(msg.header.stamp), msg, time.monotonic(),
                                 self.params.camera_motion_wait, expect)
        self._update_all(ready)
        if len(self.sync) and self.expiry_timer.is_canceled():
            self.expiry_timer.reset()

    def _on_motion(self, msg: CameraMotion) -> None:
        self._update_all(self.sync.motion(stamp_to_nanoseconds(msg.header.stamp), msg))

    def _on_timer(self) -> None:
        if len(self.sync):
            self._update_all(self.sync.expired(time.monotonic()))
        if not len(self.sync):
            self.expiry_timer.cancel()

    def _update_all(self, ready: list) -> None:
        for safety, motion in ready:
            self._update(safety, motion)

    def _frame_motion(self, motion: CameraMotion | None):
        """Return (affine or None, scene change) of a frame's CameraMotion, if it is relative to the tracker's state."""
        if motion is None:
            self.motion_missing += 1
            return None, False
        self.scene_changes += int(motion.scene_change)
        if not motion.valid:
            return None, bool(motion.scene_change)
        previous = stamp_to_seconds(motion.previous_stamp)
        if self.tracker.stamp is None or abs(previous - self.tracker.stamp) > 1e-6:
            self.motion_mismatch += 1  # relative to a frame the tracker did not see: unknown here
            return None, bool(motion.scene_change)
        self.motion_used += 1
        return msg_to_affine(motion), bool(motion.scene_change)

    def _update(self, msg: DetectionArray, motion: CameraMotion | None) -> None:
        start = time.perf_counter()
        try:
            detections = msg_to_detections(msg)
            affine, new_scene = self._frame_motion(motion)
            converted = time.perf_counter()
            low = self._frame_candidates(stamp_to_nanoseconds(msg.header.stamp))
            tracks = self.tracker.update(stamp_to_seconds(msg.header.stamp), detections, affine, new_scene, low,
                                         (msg.image_width, msg.image_height))  # 0 x 0: unknown
            tracked = time.perf_counter()
            if tracks.invalid_detections:
                self.errors.report("invalid_detections", f"frame {msg.frame_sequence}: {tracks.invalid_detections} "
                                   "detection(s) with non-finite or empty boxes or negative class ids ignored")
            if tracks.reset:
                self.get_logger().warning(f"stamp {stamp_to_seconds(msg.header.stamp):.3f} s went backwards "
                                          f"(bag loop?): tracker reset #{self.tracker.resets}")
            self.publisher.publish(track_set_to_msg(tracks, msg.header, msg.frame_sequence, tracked - start))
            self.first_output.published()
            published = time.perf_counter()
        except Exception as error:
            self.errors.report("processing", f"frame {msg.frame_sequence}: {type(error).__name__}: {error}")
            return
        self.safety_frames += 1
        self.late_fused += tracks.late_fused
        self.live_tracks = len(self.tracker)
        self.reported_tracks = len(tracks)
        self.latency.add(published - start)
        self.timings.publish(StageTimings(header=msg.header, node=self.get_name(),
                                          stages=["convert", "track", "publish"],
                                          durations=[converted - start, tracked - converted, published - tracked],
                                          total=published - start))

    def _publish_diagnostics(self) -> None:
        p50, p95 = self.latency.percentiles(50, 95)
        values = {"safety_frames": self.safety_frames, "quality_arrays": self.quality_arrays,
                  "live_tracks": self.live_tracks, "reported_tracks": self.reported_tracks,
                  "late_detections_fused": self.late_fused, "late_detections_dropped": self.tracker.late_dropped_total,
                  "resets": self.tracker.resets, "frame_period_ms": round(self.tracker.period * 1e3, 2),
                  "candidates_used": self.candidates_used, "candidates_missing": self.candidates_missing,
                  "camera_motion_used": self.motion_used, "camera_motion_missing": self.motion_missing,
                  "camera_motion_mismatch": self.motion_mismatch, "scene_changes": self.scene_changes,
                  "latency_p50_ms": round(p50 * 1e3, 3), "latency_p95_ms": round(p95 * 1e3, 3),
                  **self.errors.diagnostic_values()}
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values, *self.errors.status()))


def main(args=None) -> int:
    sys.exit(spin_node(TrackerNode, args))


if __name__ == "__main__":
    main()
