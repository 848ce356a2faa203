"""
The ROS side of the camera-motion estimate: its parameters, its message and the publisher a camera node runs.

safety_node decodes every frame it processes anyway; right after it has published a frame's detections it hands
the frame and those boxes to :class:`MotionPublisher`, which runs :class:`cadenet_common.camera_motion.
CameraMotionEstimator` on a downscaled grey copy (a few ms) on a thread of its own and publishes
``cadenet_msgs/CameraMotion`` on ``cadenet/camera_motion`` with the frame's header. The safety detections never
wait for it: run in the detector's thread, those few ms made the next frame wait whenever the camera was nearly as
fast as the detector (latency p50 at 30 fps 38-51 ms with it against 27 without, `benchmark_safety`).
"""
from __future__ import annotations

import dataclasses
import queue
import threading
import time

from cadenet_msgs.msg import CameraMotion
import numpy as np

from cadenet_common.camera_motion import (affine_to_frame, CameraMotionEstimator, IDENTITY, motion_config,
                                          MOTION_PARAMETERS, MotionEstimate)
from cadenet_common.ros.conversions import stamp_to_seconds
from cadenet_common.ros.node_tools import LatencyWindow
from cadenet_common.ros.qos import RELIABLE_QOS


def estimate_to_msg(estimate: MotionEstimate, header, previous_stamp, processing_time: float) -> CameraMotion:
    """Return the CameraMotion message of an estimate."""
    msg = CameraMotion(header=header, valid=bool(estimate.valid), scene_change=bool(estimate.scene_change),
                       features=int(estimate.features), inliers=int(estimate.inliers),
                       similarity=float(estimate.similarity), processing_time=float(processing_time))
    if previous_stamp is not None:
        msg.previous_stamp = previous_stamp
    msg.affine = [float(v) for v in np.asarray(estimate.affine, np.float64).reshape(6)]
    return msg


def msg_to_affine(msg: CameraMotion) -> np.ndarray:
    """Return the 2x3 affine of a CameraMotion message."""
    return np.asarray(msg.affine, np.float64).reshape(2, 3)


MAX_WAITING_FRAMES = 4  # an estimate takes a few ms: four frames waiting means it cannot keep up


class MotionPublisher:
    """
    Estimate and publish the camera motion of every frame a node processes (``motion_enabled``).

    ``publish`` only queues the frame; a thread of its own estimates and publishes, in order, every frame (the
    tracker waits for each frame's motion, so none is skipped; at a few ms a frame the queue stays empty).
    ``report(kind, text)`` counts an error (the node's ErrorCounter): a failed estimate is an error, never a crash.
    ``close`` finishes what is queued and stops the thread.
    """

    def __init__(self, node, params, report):
        self.node = node
        self.report = report
        self.config = motion_config(params)
        self.estimator = CameraMotionEstimator(self.config)
        # a managed node's outputs go out only while it is active
        create = getattr(node, "create_lifecycle_publisher", node.create_publisher)
        self.publisher = create(CameraMotion, params.camera_motion_topic, RELIABLE_QOS)
        self.latency = LatencyWindow()
        self.published = 0
        self.scene_changes = 0
        self.invalid = 0
        self.skipped = 0
        self._previous_stamp = None
        self._resumed = False  # the estimator was reset mid-stream: its next frame is no scene change
        self._lock = threading.Lock()
        self._waiting = 0  # frames queued for an estimate
        self._queue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="camera_motion", daemon=True)
        self._thread.start()

    def apply(self, changes: dict) -> None:
        """Take run-time changes of the ``motion_*`` parameters (the estimating thread picks them up per frame)."""
        names = {spec.name for spec in MOTION_PARAMETERS}
        if names & set(changes):
            self.config = motion_config(self.node.params)

    def publish(self, bgr: np.ndarray, boxes: np.ndarray, header, view_scale: tuple | None = None) -> None:
        """
        Queue ``bgr`` (boxes: its detections): its motion from the previous frame is published soon after.

        ``view_scale`` (sx, sy): ``bgr`` is the frame scaled by that (the detector's own downscaled copy, which
        spares the estimator the full frame's grey conversion and resize); boxes stay in frame pixels and the
        motion is published in frame pixels (:func:`cadenet_common.camera_motion.affine_to_frame`).
        """
        with self._lock:
            # Fallen behind (settings far slower than the detector): this frame's motion is published as unknown,
            # at once, rather than queueing full frames without bound for estimates the tracker stopped waiting for.
            behind = self._waiting >= MAX_WAITING_FRAMES
            self._waiting += int(not behind)
        self._queue.put((None if behind else bgr, boxes, header, view_scale))

    def close(self, timeout: float = 5.0) -> None:
        """Publish what is queued, then stop the thread."""
        self._queue.put(None)
        self._thread.join(timeout)

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            if item[0] is not None:
                with self._lock:
                    self._waiting -= 1
            try:
                self._estimate_and_publish(*item)
            except Exception as error:  # noqa: BLE001 (e.g. a publisher of a context shut down; never kill the thread)
                self.report("camera_motion", f"{type(error).__name__}: {error}")

    def _restart(self) -> None:
        """Forget the previous frame mid-stream: the next estimate is unknown motion, but no scene change."""
        self.estimator.reset()
        self._previous_stamp = None
        self._resumed = True

    def _publish_unknown(self, header) -> None:
        """One message per frame even without an estimate (unknown motion, no scene change): the tracker never waits."""
        self.publisher.publish(estimate_to_msg(MotionEstimate(IDENTITY.copy(), False, False), header, None, 0.0))

    def _estimate_and_publish(self, bgr: np.ndarray | None, boxes: np.ndarray, header,
                              view_scale: tuple | None = None) -> None:
        config = self.config  # one configuration per frame: apply() replaces it from the executor's thread
        if config is not self.estimator.config:
            if config.analysis_width != self.estimator.config.analysis_width:
                self._restart()  # the previous frame was prepared at the old size
            self.estimator.config = config
        if bgr is None or not config.enabled:
            self.skipped += int(bgr is None)
            self._restart()
            self._publish_unknown(header)
            return
        start = time.perf_counter()
        try:
            if view_scale is None:
                estimate = self.estimator.update(bgr, boxes)
            else:
                sx, sy = view_scale
                estimate = self.estimator.update(bgr, np.asarray(boxes, np.float64).reshape(-1, 4)
                                                 * np.array([sx, sy, sx, sy]))
                estimate = dataclasses.replace(estimate, affine=affine_to_frame(estimate.affine, sx, sy))
        except Exception as error:  # noqa: BLE001 (OpenCV raises cv2.error; the node must stay up)
            self.report("camera_motion", f"{type(error).__name__}: {error}")
            self._restart()
            self._publish_unknown(header)
            return
        if self._resumed:
            self._resumed = False
            estimate = dataclasses.replace(estimate, scene_change=False)
        previous, self._previous_stamp = self._previous_stamp, header.stamp
        if previous is not None and stamp_to_seconds(header.stamp) < stamp_to_seconds(previous):  # a bag restarted
            estimate = dataclasses.replace(estimate, scene_change=True, valid=False, affine=IDENTITY.copy())
        elapsed = time.perf_counter() - start
        self.publisher.publish(estimate_to_msg(estimate, header, previous, elapsed))
        self.latency.add(elapsed)
        self.published += 1
        self.scene_changes += int(estimate.scene_change)
        self.invalid += int(not estimate.valid)

    def diagnostic_values(self) -> dict:
        p50, = self.latency.percentiles(50)
        return {"camera_motion_published": self.published, "camera_motion_invalid": self.invalid,
                "scene_changes": self.scene_changes, "camera_motion_skipped": self.skipped,
                "camera_motion_p50_ms": round(p50 * 1e3, 2)}
