"""
experience_node: the paper's Thread E.

Background, lowest priority: scene embedding, k-NN over the Scene Embedding Database (SED), CLIP zero-shot weather where
its weights exist.

- /camera/image_raw (best effort, depth 1) in; a worker takes the newest frame whenever it is
  idle (frames arriving meanwhile replace the waiting one and count as dropped), computes its
  scene descriptor (``descriptor``, default ``weather``: EfficientNet-Lite0 stage means plus
  physical features, cadenet_experience.descriptor; ~30-65 ms on one core), queries the SED
  (rec* and the k-NN weather vote over the rows of that descriptor), runs the weather
  classifier where seed_sed trained one (``weather_classifier``, default beside the SED; a
  probe on EfficientNet-Lite0's stage features or the fine-tuned network, ~25 ms more on one core,
  cadenet_experience.weather_classifier)
  or else CLIP, and publishes
- /cadenet/weather: cadenet_msgs/WeatherState, LATCHED (transient local, reliable, depth 1), so
  a node started later gets the last estimate at once. Stamped with the frame's header.
- /cadenet/quality/feedback (reliable) in: each report becomes one SED row (embedding of that
  frame by stamp, condition, CAPE filter and parameters, confidence delta); see
  cadenet_experience.experience for how frames are matched.
- /diagnostics once per ``diagnostics_period``.

Priority: ``nice`` (19, the lowest) for the whole process once its models are loaded (it loads at the
niceness it was started with: 5 under cadenet_launch, as the quality node), and ``torch_threads`` (1) for the
embedding network, so it never competes with the safety node; OpenBLAS gets one thread too
(OPENBLAS_NUM_THREADS, set before numpy loads when this module is the entry point).

No estimate, no message: with an empty SED, no classifier and no CLIP the node publishes nothing
(and says so once) rather than a heuristic guess. A missing, corrupt or foreign weights file
(``embedding_weights``, ``weather_classifier``) is logged and counted (``errors.embedding_weights``,
``errors.classifier_weights``) and the node degrades (to the k-NN; without an embedder, to the
classifier or CLIP alone); it never stops for one. CLIP loads on a background thread (its weights are not on
the offline machines: the reason is logged once and the k-NN serves).

A managed (lifecycle) node (cadenet_common.ros.managed): configure builds the stream (models, SED), activate
subscribes the camera and the feedback, deactivate unsubscribes (nothing is published while inactive; the latch
keeps the last estimate), cleanup closes the SED; with ``autostart`` (the default) it configures and activates
itself at start.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # effective only before numpy's first import

import math  # noqa: E402, I100 (os first: the environment above must precede numpy)
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from cadenet_msgs.msg import QualityFeedback, WeatherState  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402

from cadenet_common.conditions import SOURCE_NAMES  # noqa: E402
from cadenet_common.image_conversion import ImageConversionError  # noqa: E402
from cadenet_common.ros import topics  # noqa: E402
from cadenet_common.ros.camera_input import subscribe_camera  # noqa: E402
from cadenet_common.ros.conversions import image_to_bgr8, stamp_to_nanoseconds, stamp_to_seconds  # noqa: E402
from cadenet_common.ros.managed import ManagedStreamNode  # noqa: E402
from cadenet_common.ros.node_tools import (diagnostic_array, diagnostic_name, ErrorCounter,  # noqa: E402
                                           FirstOutputMark, FrameIntake, LatencyWindow, LatestFrameWorker,
                                           QueueWorker, spin_node)
from cadenet_common.ros.parameters import declare_parameters  # noqa: E402
from cadenet_common.ros.qos import LATCHED_QOS, RELIABLE_QOS  # noqa: E402
from cadenet_common.scheduling import CpuShare, set_niceness  # noqa: E402
from cadenet_experience.experience import ExperienceStream  # noqa: E402
from cadenet_experience.node_parameters import PARAMETERS, validate_values  # noqa: E402


RELEASE_WAIT_S = 30.0  # cleanup waits this long for a frame or an SED append in the workers' hands


def weather_message(header, result) -> WeatherState:
    estimate, recommendation = result.estimate, result.recommendation
    msg = WeatherState(header=header, condition=estimate.condition,
                       severity=float(estimate.severity) if math.isfinite(estimate.severity) else math.nan,
                       conditions=list(estimate.conditions),
                       probabilities=[float(p) for p in estimate.probabilities],
                       top2_spread=estimate.top2_spread, source=int(estimate.source),
                       neighbours=int(estimate.neighbours))
    if recommendation is not None:
        msg.recommended_filter = recommendation.filter_name
        msg.filter_parameter_names = list(recommendation.parameters)
        msg.filter_parameter_values = [float(v) for v in recommendation.parameters.values()]
        msg.recommendation_score = float(recommendation.score)
    return msg


class ExperienceNode(ManagedStreamNode):
    def __init__(self, **node_options):
        # node_options (context, parameter_overrides, ...) go to rclpy's Node: tests use them.
        super().__init__("experience_node", **node_options)
        self.params = declare_parameters(self, PARAMETERS, validate=validate_values, apply=self._apply)
        p = self.params
        import torch

        torch.set_num_threads(p.torch_threads)
        self.errors = ErrorCounter(self.get_logger())
        self.first_output = FirstOutputMark(self.get_logger())
        self.status = {}            # one-line states for diagnostics (embedder, sed, classifier, clip)
        # Without an embedder (no SED, no k-NN) the weather classifier, else CLIP, alone serves.
        self._clip_only = None
        self.stream = None  # configure builds it
        self.niceness = os.getpriority(os.PRIO_PROCESS, 0)
        self.latency = {stage: LatencyWindow() for stage in ("embed", "knn", "classifier", "clip", "total")}
        self.intake = FrameIntake(self.errors, compressed=p.camera_transport == "compressed")
        self.counts = {"weather_published": 0, "no_estimate": 0, "frames_skipped": 0, "feedback_received": 0,
                       "feedback_appended": 0, "feedback_lazy": 0, "feedback_unmatched": 0}
        self.last_condition = ""
        self._last_processed = -math.inf
        self._cpu_share = CpuShare(self.params.cpu_share)
        self._said_no_estimate = False
        # a lifecycle publisher: nothing goes out unless the node is active (the latch keeps the last estimate)
        self.weather_publisher = self.create_lifecycle_publisher(WeatherState, p.weather_topic, LATCHED_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.worker = LatestFrameWorker(self._process, "experience_worker",
                                        lambda text: self.errors.report("processing", text))
        # SED appends wait for the embedding model the frame worker holds: never in the executor's thread, whose
        # spin must end at once on a stop
        self.feedback_worker = QueueWorker(self._append_feedback, "experience_feedback",
                                           lambda text: self.errors.report("sed_write", text))
        self.inputs = []  # subscribed while active
        self.create_timer(p.diagnostics_period, self._publish_diagnostics)

    # -- lifecycle: configure loads the models and opens the SED, activate subscribes ---------------------------
    def configure_stream(self) -> None:
        p = self.params
        self._said_no_estimate = False
        self.stream = self._make_stream()
        # Niced only once the models are in: a restarted node that loaded at nice 19 beside a busy quality
        # node took a minute to come back; loading at the launcher's niceness (5) it takes seconds.
        self.niceness = set_niceness(p.nice)
        if p.clip_enabled:
            self.status["clip"] = "loading"
            threading.Thread(target=self._load_clip, name="clip_loader", daemon=True).start()
        else:
            self.status["clip"] = "disabled (clip_enabled false)"

    def release_stream(self) -> None:
        # the workers may still hold a frame or an append that uses the SED: it is closed only once they are idle
        deadline = time.monotonic() + RELEASE_WAIT_S
        while not (self.worker.idle and self.feedback_worker.idle) and time.monotonic() < deadline:
            time.sleep(0.05)
        stream, self.stream, self._clip_only = self.stream, None, None
        if stream is not None and self.worker.idle and self.feedback_worker.idle:
            stream.database.close()
        self.status = {}

    def activate_stream(self) -> None:
        p = self.params
        if self.stream is not None or self._clip_only is not None or p.clip_enabled:
            self.inputs.append(subscribe_camera(self, p.camera_topic, p.camera_transport, self._on_image))
        self.inputs.append(self.create_subscription(QualityFeedback, p.feedback_topic, self._on_feedback,
                                                    RELIABLE_QOS))

    def deactivate_stream(self) -> None:
        for subscription in self.inputs:
            self.destroy_subscription(subscription)
        self.inputs = []

    def _apply(self, changes: dict) -> None:
        """Run-time changes of the k-NN, the weather source and the CPU share take effect with the next frame."""
        if "cpu_share" in changes and hasattr(self, "_cpu_share"):
            self._cpu_share.share = float(changes["cpu_share"])
        if self.stream is None:
            return
        stream = self.stream
        stream.k = int(changes.get("k", stream.k))
        stream.weather_k = int(changes.get("weather_k", stream.weather_k))
        stream.temperature = float(changes.get("weather_temperature", stream.temperature))
        stream.gain = float(changes.get("recommendation_gain", stream.gain))
        stream.weather_source = changes.get("weather_source", stream.weather_source)

    # -- start-up --------------------------------------------------------------------------
    def _make_stream(self) -> ExperienceStream | None:
        """Build the stream its parameters describe (cadenet_experience.stream_setup: what offline evaluations run)."""
        from cadenet_experience.stream_setup import make_stream, StreamConfig

        setup = make_stream(StreamConfig.from_values(self.params.as_dict()))
        log = self.get_logger()
        for line in setup.infos:
            log.info(line)
        for line in setup.warnings:
            log.warning(line)
        for kind, message in setup.errors:
            self.errors.report(kind, message)
        self.status.update(setup.status)
        if setup.stream is None and setup.classifier is not None:
            self._clip_only = setup.classifier
        return setup.stream

    def _load_clip(self) -> None:
        from cadenet_experience.clip_weather import ClipUnavailableError, load_clip

        p = self.params
        try:
            classifier = load_clip(p.clip_prompts, p.clip_model, p.clip_pretrained, p.clip_weights)
        except (ClipUnavailableError, ValueError) as error:
            self.status["clip"] = f"unavailable: {error}"
            self.get_logger().warning(f"CLIP zero-shot weather unavailable, the k-NN classifier serves: {error}")
            return
        self.status["clip"] = f"{classifier.description}: {', '.join(classifier.conditions)}"
        self.get_logger().info(f"CLIP zero-shot weather ready: {self.status['clip']}")
        if self.stream is not None:
            self.stream.clip = classifier
        elif self._clip_only is None:
            self._clip_only = classifier

    # -- frames ----------------------------------------------------------------------------
    def _on_image(self, data: bytes, info: dict) -> None:  # info: rclpy passes it to a 2-argument callback
        msg = self.intake.accept(data, info)  # serialised (raw): read in place, never deserialised
        if msg is None:
            return
        stamp = stamp_to_nanoseconds(msg.header.stamp)
        try:
            bgr = image_to_bgr8(msg)
        except ImageConversionError as error:
            self.errors.report("bad_image", f"frame {stamp} ({msg.encoding}, {msg.width}x{msg.height}): {error}")
            return
        stream = self.stream
        small = stream.remember_frame(stamp, bgr) if stream is not None else None
        now = time.monotonic()
        if now - self._last_processed < self.params.min_interval or not self._cpu_share.due(now):
            self.counts["frames_skipped"] += 1  # the stream keeps to its interval and CPU share
            return
        self.worker.offer((msg.header, stamp, bgr, small, time.perf_counter()))

    def _process(self, item) -> None:
        header, stamp, bgr, small, arrived = item
        self._last_processed = time.monotonic()
        cpu_started = time.process_time()  # the whole process: what it costs the machine, the executor's share too
        try:
            stream = self.stream  # once: a cleanup may drop it meanwhile
            if stream is not None:
                result = stream.process(stamp, bgr, small)
            elif self._clip_only is not None:
                from cadenet_experience.experience import ExperienceResult

                result = ExperienceResult(self._clip_only.classify(bgr), None, None, None, None)
            else:
                return
        finally:
            self._cpu_share.ran(time.monotonic(), time.process_time() - cpu_started)
        for stage, seconds in result.times.items():
            self.latency[stage].add(seconds)
        if result.estimate is None:
            self.counts["no_estimate"] += 1
            if not self._said_no_estimate:
                self._said_no_estimate = True
                self.get_logger().warning(
                    "no weather estimate yet: the SED has no entries that may vote "
                    f"(weather_vote_sources {list(self.params.weather_vote_sources)}) and CLIP is "
                    f"{self.status.get('clip')}; publishing nothing until there is one (seed the SED with seed_sed)")
            return
        self.weather_publisher.publish(weather_message(header, result))
        self.first_output.published()
        self.counts["weather_published"] += 1
        self.last_condition = f"{result.estimate.condition} ({SOURCE_NAMES.get(result.estimate.source)})"
        self.latency["total"].add(time.perf_counter() - arrived)

    # -- feedback --------------------------------------------------------------------------
    def _on_feedback(self, msg: QualityFeedback) -> None:
        self.counts["feedback_received"] += 1
        if self.stream is None or not self.params.append_feedback:
            return
        if len(msg.filter_parameter_names) != len(msg.filter_parameter_values):
            self.errors.report("bad_feedback", f"{len(msg.filter_parameter_names)} parameter names but "
                                               f"{len(msg.filter_parameter_values)} values")
            return
        if not self.feedback_worker.offer(msg):
            self.errors.report("feedback_overflow", "quality feedback arrives faster than the SED takes it: dropped")

    def _append_feedback(self, msg: QualityFeedback) -> None:
        stream = self.stream
        if stream is None:  # cleaned up meanwhile
            return
        try:
            entry_id, how = stream.add_feedback(
                stamp_to_nanoseconds(msg.header.stamp), msg.condition, msg.condition_source, msg.filter_name,
                dict(zip(msg.filter_parameter_names, msg.filter_parameter_values)), msg.confidence_delta,
                msg.severity, stamp_to_seconds(msg.header.stamp))
        except ValueError as error:
            self.errors.report("bad_feedback", str(error))
            return
        except Exception as error:  # sqlite3 errors (disk full, locked): keep running, count
            self.errors.report("sed_write", f"{type(error).__name__}: {error}")
            return
        self.counts[f"feedback_{how}"] = self.counts.get(f"feedback_{how}", 0) + 1
        if entry_id is not None:
            self.counts["feedback_appended"] += 1

    # -- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        values = {**self.intake.diagnostic_values(), **self.counts}
        values.update({"frames_processed": self.worker.processed, "frames_dropped": self.worker.dropped,
                       "frames_failed": self.worker.failed, "last_condition": self.last_condition,
                       "niceness": self.niceness})
        for stage, window in self.latency.items():
            p50, p95 = window.percentiles(50, 95)
            values[f"{stage}_p50_ms"] = round(p50 * 1e3, 2)
            values[f"{stage}_p95_ms"] = round(p95 * 1e3, 2)
        if self.stream is not None:
            database = self.stream.database
            values.update({"sed_entries": len(database), "sed_evicted": database.evicted,
                           "sed_by_condition": database.count_by_condition()})
        values.update({f"status.{k}": v for k, v in self.status.items()})
        values.update(self.errors.diagnostic_values())
        values["lifecycle_state"] = self.lifecycle_state
        if self.lifecycle_state in ("unconfigured", "finalized"):  # nothing loaded: no fault, a state
            level, message = DiagnosticStatus.OK, f"{self.lifecycle_state}: no models loaded"
        elif self.stream is None and self._clip_only is None:
            level, message = DiagnosticStatus.ERROR, "no embedding and no CLIP: no weather estimates"
        elif self.errors or "in memory only" in self.status.get("sed", ""):
            level, message = DiagnosticStatus.WARN, "errors seen" if self.errors else "SED not persistent"
        else:
            level, message = DiagnosticStatus.OK, "ok"
        self.diagnostics.publish(diagnostic_array(self, diagnostic_name(self), values, level, message))

    def close(self) -> bool:
        """
        Stop the workers (frames, feedback); close the SED once both have ended. Return whether they ended.

        A worker still inside a frame or an append may still use the SED: the database is then left to the process exit
        (committed rows are durable; SQLite rolls an unfinished transaction back), never closed under it.
        """
        stopped = self.worker.stop()
        stopped = self.feedback_worker.stop() and stopped  # each waits up to its grace for the item in hand
        if stopped and self.stream is not None:
            self.stream.database.close()
        return stopped


def main(args=None) -> int:
    sys.exit(spin_node(ExperienceNode, args))


if __name__ == "__main__":
    main()
