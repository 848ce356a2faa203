"""
Launch the CADENet graph on a full ROS 2 Jazzy install: `ros2 launch cadenet_bringup cadenet.launch.py`.

Reads the same config/graph.yaml as the project's own launcher (cadenet_launch), so both start
the same nodes with the same parameter files.

Launch arguments (name:=value):
  bag:=<path>            also replay a rosbag2 with the project's bag player (or use `ros2 bag play`)
  rate:=<factor>         playback speed of that bag
  drain:=<s>             once the bag is played, the graph runs on this long, then the launch stops (default 3)
  without:=a,b           leave these nodes out (e.g. without:=experience_node)
  with:=a,b              start these optional nodes too (with:=overlay_node,foxglove_bridge: the live views)
  presets:=n=p,...       layer node n's preset p over its parameter file (presets:=tracker_node=paper: the paper's
                         KTT; its package's config/presets/p.yaml), as cadenet_launch --preset
  camera_topic:=<topic>  remap the camera input of every node (default camera/image_raw, in the namespace)
  namespace:=<ns>        run the graph in a namespace (e.g. /front: /front/cadenet/tracks), beside another
  realtime:=false        run every node under the normal scheduler (default: graph.yaml's realtime_priority
                         nodes, and the bag player above them, under chrt where permitted, as cadenet_launch does;
                         else a log line says why not)

The managed (lifecycle) nodes bring themselves up here (their ``autostart``), so a respawned node comes back by itself;
cadenet_launch drives their transitions instead. launch_ros's own way, a ChangeState event per start, sends the
configure request as soon as a ``change_state`` service is seen: after a respawn that can be the killed process's
service, and the request is lost (cadenet_bringup.lifecycle_driver asks ``get_state`` for that reason).
As cadenet_launch it applies graph.yaml's parameter files, respawn, real-time priorities and niceness (``nice``
before the node's first instruction). It does not do the rest of cadenet_launch's supervision: the core split
(set an affinity for the launch, or cpusets, yourself), ``required`` nodes that stop the graph, the background
restarts one at a time, and the bag player waiting until every node said it is ready (here it waits for the
camera topic's subscribers and the safety detections' link to the tracker only).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction, Shutdown, TimerAction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
import yaml

from cadenet_bringup.graph_spec import (camera_subscribers, internal_edges, node_items, PLAYER_REALTIME_PRIORITY,
                                        preset_file)
from cadenet_common.scheduling import realtime_refusal


def _prefix(realtime: bool, policy: str, priority: int, nice: int, actions: list, name: str):
    """Return the command prefix (``chrt`` where real time is granted, else ``nice``) or None; log a refusal."""
    if realtime and priority > 0:
        refusal = realtime_refusal(policy, priority)
        if refusal is None:
            return f"chrt --{policy} {priority}"  # every thread of the node inherits the policy
        actions.append(LogInfo(msg=f"{name} runs under the normal scheduler: {refusal}"))
    return f"nice -n {nice}" if nice > 0 else None


def _nodes(context):
    share = get_package_share_directory("cadenet_bringup")
    with open(os.path.join(share, "config", "graph.yaml")) as handle:
        graph = yaml.safe_load(handle)["nodes"]
    without = {n for n in LaunchConfiguration("without").perform(context).split(",") if n}
    enable = {n for n in LaunchConfiguration("with").perform(context).split(",") if n}
    camera = LaunchConfiguration("camera_topic").perform(context)
    namespace = LaunchConfiguration("namespace").perform(context)
    realtime = LaunchConfiguration("realtime").perform(context).lower() not in ("false", "0", "no")
    presets = node_items([p for p in LaunchConfiguration("presets").perform(context).split(",") if p], "presets:=")
    actions, started = [], []
    for entry in graph:
        if entry["name"] in without or (entry.get("optional") and entry["name"] not in enable):
            continue
        started.append(entry["executable"])
        params = [os.path.join(get_package_share_directory(entry["package"]), "config", entry["params"])]
        params += [str(preset_file(entry["package"], preset)) for preset in presets.get(entry["name"], [])]
        prefix = _prefix(realtime, entry.get("realtime_policy", "rr"), int(entry.get("realtime_priority", 0)),
                         int(entry.get("nice", 0)), actions, entry["name"])
        actions.append(Node(package=entry["package"], executable=entry["executable"], name=entry["name"],
                            namespace=namespace, parameters=params, remappings=[("camera/image_raw", camera)],
                            respawn=bool(entry.get("respawn", False)), prefix=prefix,
                            respawn_delay=float(entry.get("respawn_delay", 1.0)),
                            output="screen", emulate_tty=True))
    bag = LaunchConfiguration("bag").perform(context)
    if bag:
        actions.append(Node(package="cadenet_bag", executable="bag_player", name="bag_player", namespace=namespace,
                            parameters=[os.path.join(get_package_share_directory("cadenet_bag"), "config",
                                                     "player.yaml"),
                                        {"bag": bag, "rate": float(LaunchConfiguration("rate").perform(context)),
                                         "wait_for_subscribers": camera_subscribers(started),
                                         "wait_for_topics": internal_edges(started) or [""]}],
                            prefix=_prefix(realtime, "rr", PLAYER_REALTIME_PRIORITY, 0, actions, "bag_player"),
                            output="screen",
                            # as cadenet_launch: the graph drains for drain s once the bag is played, then stops
                            on_exit=[TimerAction(period=float(LaunchConfiguration("drain").perform(context)),
                                                 actions=[Shutdown(reason="the bag was played")])]))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("bag", default_value="", description="rosbag2 to replay (optional)"),
        DeclareLaunchArgument("rate", default_value="1.0", description="playback speed factor"),
        DeclareLaunchArgument("drain", default_value="3.0",
                              description="s the graph runs on after the bag, then the launch stops"),
        DeclareLaunchArgument("without", default_value="", description="comma-separated nodes to leave out"),
        DeclareLaunchArgument("with", default_value="", description="comma-separated optional nodes to start too"),
        DeclareLaunchArgument("presets", default_value="",
                              description="comma-separated NODE=PRESET files to layer, e.g. tracker_node=paper"),
        DeclareLaunchArgument("camera_topic", default_value="camera/image_raw",
                              description="camera sensor_msgs/Image topic (relative: in the namespace)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node, e.g. /front"),
        DeclareLaunchArgument("realtime", default_value="true",
                              description="real-time policy for graph.yaml's realtime_priority nodes where permitted"),
        OpaqueFunction(function=_nodes),
    ])
