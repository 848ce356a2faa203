"""
tracker_node's parameter declarations, ROS-free: the node's own (topics, waits) and every TrackerConfig field.

:func:`tracker_config` is the TrackerConfig the node runs for a set of parameter values: exactly those values. The
presets are parameter files layered over the node's own (:data:`PARAMETER_PRESETS`, written to
``config/presets/<name>.yaml``; ``cadenet_launch --preset tracker_node=paper``): a later file, or ``-p``, overrides
any of their values.
"""
from __future__ import annotations

from cadenet_common.parameters import config_parameters, ParameterSpec
from cadenet_common.ros import topics
from cadenet_tracker.config import PRESET_DESCRIPTIONS, preset_values, PRESETS, TrackerConfig

NODE_PARAMETERS = [
    ParameterSpec("safety_topic", topics.SAFETY_DETECTIONS, "input safety DetectionArray (reliable)"),
    ParameterSpec("quality_topic", topics.QUALITY_DETECTIONS, "input quality DetectionArray (best effort), "
                  "stamped with its source frame"),
    ParameterSpec("tracks_topic", topics.TRACKS, "output TrackArray, one per safety frame"),
    ParameterSpec("timings_topic", topics.TRACKER_TIMINGS, "output StageTimings, one per safety frame"),
    ParameterSpec("candidates_topic", topics.SAFETY_CANDIDATES, "input safety DetectionArray of the boxes below the "
                  "detections' threshold, same stamp (reliable): may keep live tracks alive (low_score_min); "
                  "none is fine"),
    ParameterSpec("camera_motion_topic", topics.CAMERA_MOTION, "input cadenet_msgs/CameraMotion (reliable): the "
                  "camera's motion and scene changes, per safety frame"),
    ParameterSpec("camera_motion_wait", 0.05, "s a safety array waits for its frame's camera motion before the "
                  "tracker updates without it (no wait when nobody publishes it)", range=(0.0, 5.0),
                  dynamic=True),
    ParameterSpec("diagnostics_period", 1.0, "s between /diagnostics messages", range=(0.05, 60.0)),
]
TRACKER_PARAMETERS = config_parameters(TrackerConfig)
PARAMETERS = NODE_PARAMETERS + TRACKER_PARAMETERS


def tracker_config(values) -> TrackerConfig:
    """Return the TrackerConfig of a node's parameter values (a mapping, or an object with them as attributes)."""
    get = values.get if isinstance(values, dict) else lambda name: getattr(values, name)
    return TrackerConfig(**{spec.name: get(spec.name) for spec in TRACKER_PARAMETERS})


# name -> (what it is, every tracker value it sets): every preset but the defaults, which are the node's own file
PARAMETER_PRESETS = {name: (PRESET_DESCRIPTIONS[name], preset_values(name)) for name in PRESETS if name != "tuned"}
