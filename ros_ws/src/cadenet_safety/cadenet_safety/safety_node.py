"""
safety_node: the paper's Thread S. YOLO11n on the newest camera frame, never waiting.

Subscribes the camera with a best-effort, depth-1 QoS; a worker thread always takes the newest
frame (frames that arrive while it is busy replace the waiting one and count as dropped) and
publishes that frame's detections, stamped with the frame's own header, on
/cadenet/safety/detections; the boxes of the same inference between ``candidate_confidence`` and
``confidence`` go, just before, to /cadenet/safety/candidates (the tracker's second stage, ByteTrack's low-score
boxes: they may keep a live track alive, never start one; the detections topic means what it always meant, since
NMS keeps a box only for higher-scoring ones, which a lower threshold does not change). Latency (frame arrival to
publish) p50/p95, frame and drop counts and errors go to /diagnostics once per ``diagnostics_period``; with
``publish_debug_image`` the frame with its boxes goes to /cadenet/debug/image.

A managed (lifecycle) node (cadenet_common.ros.managed): configure loads the detector, activate subscribes the
camera, deactivate unsubscribes (nothing is published while inactive), cleanup releases the detector; with
``autostart`` (the default) it configures and activates itself at start.
"""
from __future__ import annotations

import sys
import time

from cadenet_msgs.msg import DetectionArray
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Image

from cadenet_common.detections import STREAM_SAFETY
from cadenet_common.detector import Detector
from cadenet_common.image_conversion import ImageConversionError
from cadenet_common.model_files import choose_model
from cadenet_common.ros import topics
from cadenet_common.ros.camera_input import subscribe_camera
from cadenet_common.ros.camera_motion import MotionPublisher
from cadenet_common.ros.conversions import bgr8_to_image, detections_to_msg, image_to_bgr8
from cadenet_common.ros.managed import ManagedStreamNode
from cadenet_common.ros.node_tools import (diagnostic_array, diagnostic_name, ErrorCounter, FirstOutputMark,
                                           FrameIntake, LatencyWindow, LatestFrameWorker, spin_node)
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import CAMERA_QOS, RELIABLE_QOS
from cadenet_safety.node_parameters import PARAMETERS
from cadenet_safety.outputs import (draw_detections, inference_confidence, kept_classes,
                                    split_by_confidence)


class SafetyNode(ManagedStreamNode):
    def __init__(self):
        super().__init__("safety_node")
        self.params = declare_parameters(self, PARAMETERS, validate=self._validate, apply=self._apply)
        self.detector = None  # loaded by configure
        self.errors = ErrorCounter(self.get_logger())
        self.first_output = FirstOutputMark(self.get_logger())
        self.latency = LatencyWindow()
        self.inference = LatencyWindow()
        self.intake = FrameIntake(self.errors, compressed=self.params.camera_transport == "compressed")
        self.frame_sequence = 0
        # lifecycle publishers: nothing goes out unless the node is active
        self.publisher = self.create_lifecycle_publisher(DetectionArray, self.params.detections_topic, RELIABLE_QOS)
        self.candidates = self.create_lifecycle_publisher(DetectionArray, self.params.candidates_topic, RELIABLE_QOS)
        self.motion = MotionPublisher(self, self.params, self.errors.report)
        self.debug_publisher = None
        if self.params.publish_debug_image:
            self._apply({"publish_debug_image": True})
        self.diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.worker = LatestFrameWorker(self._process, "safety_worker",
                                        lambda text: self.errors.report("processing", text))
        self.camera = None  # subscribed while active
        self.create_timer(self.params.diagnostics_period, self._publish_diagnostics)

    # -- lifecycle: configure loads the detector, activate subscribes the camera ------------------------------
    def configure_stream(self) -> None:
        model, why = choose_model(self.params.model, self.params.model_fallback)
        if why:
            self.get_logger().warning(f"safety detector: {why}")
        confidence = inference_confidence(self.params.confidence, self.params.candidate_confidence)
        detector = Detector(model, confidence=confidence,
                            iou=self.params.iou, image_size=self.params.image_size, device=self.params.device,
                            classes=kept_classes(self.params.classes), stream=STREAM_SAFETY,
                            compiled_cache=self.params.compiled_model_cache)
        self._validate(self.params.as_dict(), detector)  # the class ids against the model's classes
        if self.params.warm_up:
            detector.warm_up()
        shapes = ", ".join(f"{w}x{h}" for h, w in detector.input_shapes)
        self.get_logger().info(f"safety detector {detector.source} ready (inputs {shapes}; {detector.cache_note})")
        self.detector = detector

    def release_stream(self) -> None:
        self.detector = None  # the worker skips frames without it; a frame in its hands keeps its own reference

    def activate_stream(self) -> None:
        self.camera = subscribe_camera(self, self.params.camera_topic, self.params.camera_transport, self._on_image)

    def deactivate_stream(self) -> None:
        if self.camera is not None:
            self.destroy_subscription(self.camera)
            self.camera = None

    def _validate(self, values: dict, detector=None) -> None:
        classes = kept_classes(values["classes"])
        detector = detector or getattr(self, "detector", None)
        if classes and detector is not None and max(classes) >= len(detector.names):
            raise ValueError(f"classes {values['classes']}: the model {detector.source} knows class ids "
                             f"0 to {len(detector.names) - 1} only")

    def _apply(self, changes: dict) -> None:
        """Run-time parameter changes take effect with the next frame."""
        detector = getattr(self, "detector", None)  # none before configure and after cleanup: configure reads them
        if detector is not None and ("confidence" in changes or "candidate_confidence" in changes):
            values = {**self.params.as_dict(), **changes}
            detector.confidence = inference_confidence(values["confidence"], values["candidate_confidence"])
        if detector is not None and "iou" in changes:
            detector.iou = changes["iou"]
        if detector is not None and "classes" in changes:
            detector.classes = kept_classes(changes["classes"])
        if changes.get("publish_debug_image") and self.debug_publisher is None:
            self.debug_publisher = self.create_lifecycle_publisher(Image, self.params.debug_image_topic, CAMERA_QOS)
        if hasattr(self, "motion"):
            self.motion.apply(changes)

    def _on_image(self, data: bytes, info: dict) -> None:  # info: rclpy passes it to a 2-argument callback
        frame = self.intake.accept(data, info)  # serialised (raw): read in place, never deserialised
        if frame is not None:
            self.worker.offer((frame, time.perf_counter()))

    def _process(self, item) -> None:
        msg, arrived = item
        detector = self.detector
        if detector is None:  # cleaned up while the frame waited
            return
        sequence = self.frame_sequence
        self.frame_sequence += 1
        try:
            bgr = image_to_bgr8(msg)
        except ImageConversionError as error:
            self.errors.report("bad_image", f"frame {sequence} ({msg.encoding}, {msg.width}x{msg.height}): {error}")
            return
        found = detector.detect(bgr)
        detections, candidates = split_by_confidence(found, self.params.confidence)
        if self.params.candidate_confidence < self.params.confidence:
            # before the detections: the tracker updates on those and finds the candidates already there
            self.candidates.publish(detections_to_msg(candidates, msg.header, sequence, STREAM_SAFETY,
                                                      msg.width, msg.height, time.perf_counter() - arrived))
        out = detections_to_msg(detections, msg.header, sequence, STREAM_SAFETY, msg.width, msg.height,
                                time.perf_counter() - arrived)
        self.publisher.publish(out)
        self.first_output.published()
        self.latency.add(out.processing_time)
        self.inference.add(detector.last_inference_time)
        # after the detections: they never wait for it; from the detector's downscaled copy where there is one
        view = detector.last_view() if self.params.motion_enabled else None
        if view is not None and self.params.motion_analysis_width <= view[0].shape[1]:
            self.motion.publish(view[0], detections.boxes, msg.header, view_scale=view[1])
        else:
            self.motion.publish(bgr, detections.boxes, msg.header)
        if self.debug_publisher is not None and self.params.publish_debug_image:
            self.debug_publisher.publish(bgr8_to_image(draw_detections(bgr, detections), msg.header))

    def _publish_diagnostics(self) -> None:
        p50, p95 = self.latency.percentiles(50, 95)
        i50, = self.inference.percentiles(50)
        values = {**self.intake.diagnostic_values(), "frames_processed": self.worker.processed,
                  "frames_dropped": self.worker.dropped, "scheduling": self.worker.scheduling,
                  "latency_p50_ms": round(p50 * 1e3, 2),
                  "latency_p95_ms": round(p95 * 1e3, 2), "inference_p50_ms": round(i50 * 1e3, 2),
                  **self.motion.diagnostic_values(), **self.errors.diagnostic_values(),
                  "lifecycle_state": self.lifecycle_state}
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values, *self.errors.status()))

    def close(self) -> bool:
        """Stop the workers; return whether they ended (spin_node exits at once if not)."""
        stopped = self.worker.stop()
        self.motion.close()
        return stopped


def main(args=None) -> int:
    sys.exit(spin_node(SafetyNode, args))


if __name__ == "__main__":
    main()
