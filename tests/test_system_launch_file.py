"""
launch/cadenet.launch.py under ROS 2 launch itself, where launch and launch_ros are installed (a full ROS 2 install).

They are not on the Python registry, so on the wheels-only machines this test is skipped with that reason. It runs
the launch file as ``ros2 launch`` does (a LaunchService), on a short bag: the managed nodes come up by themselves,
the tracks follow the safety stream frame by frame, and the launch stops by itself once the bag is played.
"""
import importlib.util
import subprocess
import sys

from cadenet_msgs.msg import DetectionArray, TrackArray
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.graph_spec import package_share
from cadenet_common.ros.qos import RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, header_stamp_ns, offline_model_dir

pytestmark = pytest.mark.system
VIDEO = shared_dir() / "video" / "test_video.mp4"
HAS_LAUNCH = all(importlib.util.find_spec(name) is not None for name in ("launch", "launch_ros"))
# What `ros2 launch FILE name:=value ...` does, without ros2cli.
RUNNER = """
import sys
import launch
from launch.launch_description_sources import PythonLaunchDescriptionSource
path, *args = sys.argv[1:]
service = launch.LaunchService(argv=args)
service.include_launch_description(launch.LaunchDescription([launch.actions.IncludeLaunchDescription(
    PythonLaunchDescriptionSource(path), launch_arguments=[a.split(':=', 1) for a in args])]))
sys.exit(service.run())
"""


@pytest.mark.skipif(not HAS_LAUNCH, reason="launch / launch_ros are not installed (not on the Python registry; a full "
                    "ROS 2 install has them): cadenet.launch.py is exercised there")
@pytest.mark.skipif(not (VIDEO.is_file() and offline_model_dir().is_dir()), reason=f"needs {VIDEO} and YOLO11n")
def test_the_launch_file_brings_the_graph_up_tracks_the_bag_and_stops_after_it(ros_env, listener, tmp_path):
    bag = tmp_path / "bag"
    assert make_bag([str(VIDEO), str(bag), "--limit", "20", "--rate", "5"]) == 0
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(TrackArray, "/cadenet/tracks", RELIABLE_QOS)
    launch_file = package_share("cadenet_bringup") / "launch" / "cadenet.launch.py"
    env = {**ros_env, "ROS_LOG_DIR": str(tmp_path / "ros_log")}
    result = subprocess.run([sys.executable, "-c", RUNNER, str(launch_file), f"bag:={bag}", "drain:=2.0",
                             "without:=experience_node,quality_node", "realtime:=false"],
                            env=env, capture_output=True, text=True, timeout=400)
    out = result.stdout + result.stderr
    assert result.returncode == 0, out  # stopped by itself: the bag was played and the graph drained
    assert "[safety_node]: lifecycle: activate done" in out, out
    safety = listener.received("/cadenet/safety/detections")
    tracks = listener.received("/cadenet/tracks")
    assert len(safety) >= 10, out
    assert {header_stamp_ns(a) for a in safety} <= set(camera_stamps(bag))
    assert [header_stamp_ns(t) for t in tracks] == [header_stamp_ns(a) for a in safety], "one TrackArray per frame"
