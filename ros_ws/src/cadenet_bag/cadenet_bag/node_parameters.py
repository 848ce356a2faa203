"""bag_player's parameter declarations, ROS-free: the one source of its parameters, its YAML and README table."""
from __future__ import annotations

from cadenet_common.parameters import ParameterSpec

PARAMETERS = [
    ParameterSpec("bag", "", "path of the rosbag2 folder to play (required)"),
    ParameterSpec("rate", 1.0, "playback speed factor (1.0 = real time)", range=(0.001, 1000.0)),
    ParameterSpec("loop", False, "restart from the beginning when the bag ends"),
    ParameterSpec("start_offset", 0.0, "seconds into the bag to start from", range=(0.0, 1e9)),
    ParameterSpec("duration", 0.0, "s of bag time to play from the start offset (0 = to the end)",
                  range=(0.0, 1e9)),
    ParameterSpec("topics", [""], "topics to play; [''] = all"),
    ParameterSpec("publish_clock", False, "publish /clock from the bag time (for use_sim_time)"),
    ParameterSpec("wait_for_subscribers", 1, "wait until the camera topic has this many subscribers (0 = no wait)",
                  range=(0, 100)),
    ParameterSpec("wait_for_topics", [""], "topics the graph's own nodes talk on (relative: in the player's "
                  "namespace) that must have a publisher and a subscriber before the first frame, after the camera's "
                  "subscribers (cadenet_launch: the safety detections, when the tracker runs): discovery under load "
                  "can take seconds, and a frame played before it lost its tracks; [''] = none"),
    ParameterSpec("wait_timeout", 30.0, "s to wait for subscribers before playing anyway", range=(0.0, 3600.0)),
    ParameterSpec("start_delay", 0.5, "s to wait after subscribers appeared (discovery settling)",
                  range=(0.0, 60.0)),
    ParameterSpec("exit_when_done", True, "shut down once the bag has been played"),
    ParameterSpec("relative_topics", True, "publish a bag topic /a/b as a/b, in the player's namespace (a bag "
                  "recorded at the root replays into a namespaced graph; at the root nothing changes)"),
    ParameterSpec("pace_topics", [""], "paced playback: before each camera frame, wait until every one of these "
                  "topics (any message type with a header, e.g. cadenet/quality/detections) has published a "
                  "message stamped at or after the previous frame, so slow nodes see every frame; [''] = play by "
                  "the bag's clock alone"),
    ParameterSpec("pace_timeout", 10.0, "s to wait for the pace topics per frame, then play on (counted as a "
                  "pace timeout)", range=(0.0, 3600.0)),
]
