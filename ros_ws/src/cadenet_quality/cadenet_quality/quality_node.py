"""
quality_node: the paper's Thread Q as a ROS 2 node, a thin adapter around QualityPipeline.

Subscribes the camera (best effort, depth 1), the safety detections (reliable; the last
``safety_cache_size`` frames' are kept by header stamp) and the latched weather of the
experience stream (transient local). A worker thread takes the newest camera frame whenever the
previous one is finished (frames arriving meanwhile replace the waiting one and count as dropped;
nothing queues), runs WEM -> PEE -> CAPE -> re-detection, then takes that frame's safety
detections, waiting for them until ``safety_wait_s`` after the frame's arrival (proceeding
without them after that), runs EG-NMS and publishes, all stamped with the SOURCE frame's header:

- /cadenet/quality/detections  DetectionArray (best effort), stream "fused", each box's origin in
  Detection.stream, its PEE R in Detection.reliability, the EG-NMS weighted score as score;
- /cadenet/quality/feedback    QualityFeedback (reliable): condition, severity, its source, CAPE
  filter and parameters, the proxy quality signal (NaN when the safety detections never came);
- /cadenet/quality/timings     StageTimings, the stages of ``pipeline.STAGES``: wem, pee, cape, detect,
  wait_safety, select, detect_tiles, fuse, proxy;
- /diagnostics once per ``diagnostics_period``: frames received/processed/dropped, safety
  detections missing, errors by kind, p50 per stage, latency p50/p95, the detector used.

Bad images, a missing model and failing frames are logged and counted (ErrorCounter); the node
stays up. ``threads`` limits OpenCV, torch and OpenVINO so a core stays free for the safety node.
Where the process may use more than one CPU (the launcher's core split lets it onto the real-time safety
stream's core), up to ``detector_workers`` detectors take a frame's views at once (view_detection), the extra
ones loaded in the background once the first frame is published.

A managed (lifecycle) node (cadenet_common.ros.managed): configure loads the detector, activate subscribes the
weather, the safety detections and the camera, deactivate unsubscribes (nothing is published while inactive),
cleanup releases the detectors; with ``autostart`` (the default) it configures and activates itself at start.
"""
from __future__ import annotations

import collections
import functools
import os
import sys
import threading
import time

from cadenet_msgs.msg import DetectionArray, QualityFeedback, StageTimings, WeatherState
import cv2
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from cadenet_common.detections import STREAM_FUSED
from cadenet_common.image_conversion import ImageConversionError
from cadenet_common.ros import topics
from cadenet_common.ros.camera_input import subscribe_camera
from cadenet_common.ros.conversions import detections_to_msg, image_to_bgr8, msg_to_detections, stamp_to_nanoseconds
from cadenet_common.ros.managed import ManagedStreamNode
from cadenet_common.ros.node_tools import (diagnostic_array, diagnostic_name, ErrorCounter, FirstOutputMark,
                                           FrameIntake, LatencyWindow, LatestFrameWorker, spin_node)
from cadenet_common.ros.parameters import declare_parameters
from cadenet_common.ros.qos import BEST_EFFORT_QOS, LATCHED_QOS, RELIABLE_QOS
from cadenet_common.scheduling import set_niceness
# the node's declarations live in a ROS-free module, so an offline evaluation runs the node's own configuration
from cadenet_quality.input_sync import SafetyByStamp
from cadenet_quality.node_parameters import (effective_values, NODE_NAME, PARAMETERS,  # noqa: F401 (PARAMETERS)
                                             pipeline_config)
from cadenet_quality.pipeline import make_quality_detector, QualityPipeline, STAGES
from cadenet_quality.view_detection import ViewDetection
from cadenet_quality.wem import LatchedWeather


def latched_from_msg(msg: WeatherState, received_at: float) -> LatchedWeather:
    return LatchedWeather(condition=msg.condition, received_at=received_at, severity=float(msg.severity),
                          source=int(msg.source), recommended_filter=msg.recommended_filter,
                          filter_parameters=dict(zip(msg.filter_parameter_names, msg.filter_parameter_values)))


class QualityNode(ManagedStreamNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        self._extra_detectors = []  # loaded after start (detector_workers)
        self._loader = None  # the thread loading them, once started
        self.params = declare_parameters(self, PARAMETERS, validate=pipeline_config, apply=self._apply)
        self.errors = ErrorCounter(self.get_logger())
        self.first_output = FirstOutputMark(self.get_logger())
        pipeline_config(self.params.as_dict())  # a bad configuration stops the start, before any model loads
        if self.params.threads > 0:
            cv2.setNumThreads(self.params.threads)
        # Niced (with its autogroup) only once its first frame is out: niced, its load took a quarter of a core
        # beside one other program at nice 19 (that program's own session is an equal under autogroup scheduling),
        # so a restart took 27 s instead of about 10; its first frame after a restart, niced, got 2.0 CPU-s in 8.3 s
        # beside two such programs (see _process)
        self.niceness = os.getpriority(os.PRIO_PROCESS, 0)
        self.detector, self.detector_line = None, "not configured"  # configure loads it
        self.views = None
        self.pipeline = None
        self._thread_limit_pending = False
        self._extra_to_load = 0
        self.intake = FrameIntake(self.errors, compressed=self.params.camera_transport == "compressed")
        self.latency = LatencyWindow()
        self.stage_windows = {stage: LatencyWindow() for stage in STAGES}
        self.conditions = collections.Counter()
        self.latched: LatchedWeather | None = None
        self.weather_received = 0
        self.safety_arrays = SafetyByStamp(self.params.safety_cache_size)  # by frame stamp

        # lifecycle publishers: nothing goes out unless the node is active
        self.detections_publisher = self.create_lifecycle_publisher(DetectionArray, self.params.detections_topic,
                                                                    BEST_EFFORT_QOS)
        self.feedback_publisher = self.create_lifecycle_publisher(QualityFeedback, self.params.feedback_topic,
                                                                  RELIABLE_QOS)
        self.timings_publisher = self.create_lifecycle_publisher(StageTimings, self.params.timings_topic,
                                                                 RELIABLE_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.worker = LatestFrameWorker(self._process, "quality_worker",
                                        lambda text: self.errors.report("processing", text))
        self.inputs = []  # subscribed while active
        self.create_timer(self.params.diagnostics_period, self._publish_diagnostics)
        self._closing = threading.Event()

    # -- lifecycle: configure loads the detector, activate subscribes the inputs -----------------------------------
    def configure_stream(self) -> None:
        self.detector, self.detector_line = self._load_detector()
        self.views = ViewDetection(self.detector.detect, mode=self.params.view_detection)
        self.pipeline = QualityPipeline(self.detector, pipeline_config(self.params.as_dict()), clock=self._now,
                                        views=self.views)
        self._thread_limit_pending = self.params.threads > 0 and not self.params.warm_up
        # loaded once the first frame is out: neither the node's start nor a restart's first answer waits for them
        self._extra_to_load = min(self.params.detector_workers, len(os.sched_getaffinity(0))) - 1

    def release_stream(self) -> None:
        self._extra_to_load = 0
        if self._loader is not None:  # it adds to the views: let it finish before they go
            self._loader.join()
            self._loader = None
        self.pipeline = None
        if self.views is not None:
            self.views.close()
        self.views, self.detector, self._extra_detectors = None, None, []
        self.detector_line = "not configured"

    def activate_stream(self) -> None:
        # the latched weather and the safety detections first, the frames last: a first frame then finds them waiting
        self.inputs = [
            self.create_subscription(WeatherState, self.params.weather_topic, self._on_weather, LATCHED_QOS),
            self.create_subscription(DetectionArray, self.params.safety_topic, self._on_safety, RELIABLE_QOS),
            subscribe_camera(self, self.params.camera_topic, self.params.camera_transport, self._on_image)]

    def deactivate_stream(self) -> None:
        for subscription in self.inputs:
            self.destroy_subscription(subscription)
        self.inputs = []

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _apply(self, changes: dict) -> None:
        """
        Apply run-time parameter changes: they take effect with the next frame.

        The pipeline reads its configuration once per frame, the detector its thresholds once per inference.
        """
        for detector in ([self.detector] if self.detector is not None else []) + self._extra_detectors:
            if "confidence" in changes:
                detector.confidence = changes["confidence"]
            if "detector_iou" in changes:
                detector.iou = changes["detector_iou"]
        if self.pipeline is not None:
            self.pipeline.config = pipeline_config(self.params.as_dict())

    def _make_detector(self, model: str, allow_download: bool, warm_up: bool):
        """Return a quality detector (and its log line) as the node's parameters ask, warmed up if ``warm_up``."""
        p = self.params
        detector, line = make_quality_detector(model, p.quality_model_fallback, allow_download, p.confidence,
                                               p.detector_iou, p.image_size, p.device, threads=p.threads,
                                               compiled_cache=p.compiled_model_cache)
        line += f"; {detector.cache_note}"
        if warm_up:
            detector.warm_up()
            if p.threads > 0:  # a .pt model's runtime exists only after an inference
                line += "; " + self._limit_threads(detector)
        return detector, line

    def _load_detector(self):
        p = self.params
        model = effective_values(p.as_dict())["quality_model"]
        try:
            detector, line = self._make_detector(model, p.allow_download, p.warm_up)
        except Exception as error:  # missing, broken or unsafe weights: the node cannot do its job, say so and exit
            raise RuntimeError(f"no quality detector: {type(error).__name__}: {error}") from None
        if model != p.quality_model:
            line += (f" (single view: {p.quality_model!r} has no local weights, single_view_model {model!r} has; "
                     f"no tiles)")
        elif p.single_view_model:
            line += (f" (single_view_model {p.single_view_model!r} not used: no local weights, or quality_model "
                     f"has them)")
        self.get_logger().info(line)
        return detector, line

    def _load_more_detectors(self, count: int) -> None:
        p = self.params
        model = effective_values(p.as_dict())["quality_model"]
        for _ in range(count):
            if self._closing.is_set():
                return
            try:  # the first detector's weights (a download is in place by now; a failed one is not tried again)
                detector, _ = self._make_detector(model, p.allow_download, warm_up=True)
            except Exception as error:  # the node runs on with the detectors it has
                self.errors.report("detector_workers", f"another quality detector did not load: "
                                                       f"{type(error).__name__}: {error}")
                return
            self.views.add(detector.detect)
            self._extra_detectors.append(detector)
        way = "the faster way, measured" if p.view_detection == "auto" else p.view_detection
        self.detector_line += f"; {self.views.workers} detectors ({p.view_detection})"
        self.get_logger().info(f"{self.views.workers} quality detectors on {len(os.sched_getaffinity(0))} CPUs: "
                               f"a frame's views are detected {way}")

    def _limit_threads(self, detector) -> str:
        try:
            return detector.limit_threads(self.params.threads)
        except Exception as error:  # ultralytics internals changed: run on, with default threads
            self.errors.report("threads", f"could not limit detector threads: {type(error).__name__}: {error}")
            return "detector threads unchanged"

    def _on_image(self, data: bytes, info: dict) -> None:  # info: rclpy passes it to a 2-argument callback
        frame = self.intake.accept(data, info)  # serialised (raw): read in place, never deserialised
        if frame is not None:
            self.worker.offer((frame, time.perf_counter(), self.intake.received - 1))

    def _on_safety(self, msg: DetectionArray) -> None:
        try:
            detections = msg_to_detections(msg)
        except Exception as error:
            self.errors.report("bad_safety_detections", f"{type(error).__name__}: {error}")
            return
        self.safety_arrays.put(stamp_to_nanoseconds(msg.header.stamp), detections)

    def _on_weather(self, msg: WeatherState) -> None:
        if self.latched is None:  # the first one: with a latched topic it comes at once
            self.get_logger().info(f"latched weather received: {msg.condition} (source {msg.source}, "
                                   f"recommended filter {msg.recommended_filter or 'none'})")
        self.latched = latched_from_msg(msg, self._now())
        self.weather_received += 1

    def _process(self, item) -> None:
        msg, arrived, sequence = item
        pipeline = self.pipeline
        if pipeline is None:  # cleaned up while the frame waited
            return
        try:
            bgr = image_to_bgr8(msg)
        except ImageConversionError as error:
            self.errors.report("bad_image", f"frame {sequence} ({msg.encoding}, {msg.width}x{msg.height}): {error}")
            return
        # the pipeline asks for the frame's safety detections once it needs them, waiting until the deadline
        provider = functools.partial(self.safety_arrays.take, stamp_to_nanoseconds(msg.header.stamp),
                                     arrived + self.params.safety_wait_s)
        result = pipeline.process(bgr, provider, self.latched)
        if self._thread_limit_pending and self.detector is not None:  # without warm-up: the model exists after a frame
            self._thread_limit_pending = False
            self.detector_line += "; " + self._limit_threads(self.detector)
        for note in result.notes:
            self.errors.report("recommendation_rejected", note)
        header = msg.header
        fused = detections_to_msg(result.fused, header, sequence, STREAM_FUSED, msg.width, msg.height,
                                  time.perf_counter() - arrived)
        self.detections_publisher.publish(fused)
        if not self.first_output.done:  # back: from now on the safety stream gets the CPU first
            self.first_output.published()
            self.niceness = set_niceness(self.params.nice)
        self.feedback_publisher.publish(self._feedback(header, result))
        self.timings_publisher.publish(StageTimings(header=header, node=NODE_NAME, stages=list(result.stage_times),
                                                    durations=list(result.stage_times.values()),
                                                    total=result.total_time))
        self.latency.add(fused.processing_time)
        if self._extra_to_load > 0:
            self._loader = threading.Thread(target=self._load_more_detectors, args=(self._extra_to_load,),
                                            name="quality_detector_loader", daemon=True)
            self._loader.start()
            self._extra_to_load = 0
        for stage, seconds in result.stage_times.items():
            self.stage_windows[stage].add(seconds)
        self.conditions[result.weather.condition] += 1

    def _view_values(self) -> dict:
        if self.views is None:
            return {}
        values = {"detectors": self.views.workers}
        for way, seconds in self.views.per_view.items():
            if seconds is not None:
                values[f"view_ms.{way}"] = round(seconds * 1e3, 2)
                values[f"frames.{way}"] = self.views.frames[way]
        return values

    @staticmethod
    def _feedback(header, result) -> QualityFeedback:
        parameters = result.filter_parameters
        return QualityFeedback(
            header=header, condition=result.weather.condition, severity=float(result.weather.severity),
            condition_source=int(result.weather.source), filter_name=result.filter_name,
            filter_parameter_names=list(parameters), filter_parameter_values=[float(v) for v in parameters.values()],
            confidence_delta=float(result.confidence_delta),
            detections_original=len(result.original) if result.original is not None else 0,
            detections_enhanced=len(result.quality))

    def _publish_diagnostics(self) -> None:
        p50, p95 = self.latency.percentiles(50, 95)
        values = {**self.intake.diagnostic_values(), "frames_processed": self.worker.processed,
                  "frames_dropped": self.worker.dropped, "frames_failed": self.worker.failed,
                  "safety_missing": self.safety_arrays.missing, "latency_p50_ms": round(p50 * 1e3, 2),
                  **self._view_values(),
                  "latency_p95_ms": round(p95 * 1e3, 2), **self.errors.diagnostic_values(),
                  "detector": self.detector_line, "niceness": self.niceness, "weather_received": self.weather_received,
                  "latched_weather": self.latched.condition if self.latched is not None else "none"}
        for stage, window in self.stage_windows.items():
            median, = window.percentiles(50)
            if median == median:  # not NaN: the stage has run
                values[f"stage_p50_ms.{stage}"] = round(median * 1e3, 3)
        values.update({f"condition.{name}": n for name, n in self.conditions.items()})
        values["lifecycle_state"] = self.lifecycle_state
        if self.pipeline is None:  # not configured (yet, or cleaned up): no fault, a state
            level, message = DiagnosticStatus.OK, f"{self.lifecycle_state}: no quality detector loaded"
        else:
            level, message = self.errors.status()
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values, level, message))

    def close(self) -> bool:
        """Stop the worker; return whether it and the detector loader ended (spin_node exits at once if not)."""
        self._closing.set()
        stopped = self.worker.stop()
        if self.views is not None:
            self.views.close()
        # a loader still compiling a model (a loaded machine: seconds) cannot be stopped; the interpreter's exit would
        # tear the runtime down under it (std::terminate, SIGABRT: test_system_shutdown under load)
        loading = self._loader is not None and self._loader.is_alive()
        return stopped and not loading


def main(args=None) -> int:
    sys.exit(spin_node(QualityNode, args))


if __name__ == "__main__":
    main()
