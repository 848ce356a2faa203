"""
Memory is bounded by bytes: a quality node fed frames of eight sizes up to 16 Mpx grows by less than 300 MB.

Every cache of the quality stream is bounded by bytes (cadenet_common.bounded_cache), and the node
returns large freed blocks to the system, so frames of many sizes cannot pin their memory.
"""
import time

from cadenet_msgs.msg import DetectionArray
import numpy as np
import psutil
import pytest
from sensor_msgs.msg import Image

from cadenet_bringup.graph_spec import graph_nodes
from cadenet_common.ros.qos import BEST_EFFORT_QOS, CAMERA_QOS
from cadenet_testing import node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
MODEL = offline_model_dir()
SIZES = [(480, 640), (720, 1280), (1080, 1920), (1520, 2688), (2160, 3840), (3000, 4000), (3456, 4608),
         (4000, 4000)]  # up to 16 Mpx; mono8 keeps the largest message (16 MB) within the transport's segment
GROWTH_LIMIT_MB = 300


def mono_frame(height: int, width: int, seed: int) -> Image:
    rng = np.random.default_rng(seed)
    row = rng.integers(0, 256, width, dtype=np.uint8)
    pixels = np.broadcast_to(row, (height, width))
    return Image(height=height, width=width, encoding="mono8", step=width, data=pixels.tobytes())


@pytest.mark.skipif(not MODEL.is_dir(), reason=f"offline YOLO11n not found at {MODEL}")
def test_frames_of_eight_sizes_leave_the_quality_node_bounded(ros_env, listener, tmp_path):
    listener.subscribe(DetectionArray, "/cadenet/quality/detections", BEST_EFFORT_QOS)
    camera = listener.publisher(Image, "/camera/image_raw", CAMERA_QOS)
    nodes = graph_nodes(only=["quality_node"], overrides=[
        "quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
        "quality_node:safety_wait_s:=0.0"])
    stamp = [0]

    def processed(height, width):
        """Publish one frame until the node has answered it (best effort: repeated if lost)."""
        stamp[0] += 1
        msg = mono_frame(height, width, stamp[0])
        msg.header.stamp.sec = stamp[0]
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            camera.publish(msg)
            until = time.monotonic() + 6.0
            while time.monotonic() < until:
                if any(a.header.stamp.sec == stamp[0] for a in listener.received("/cadenet/quality/detections")):
                    return
                time.sleep(0.05)
        raise TimeoutError(f"no quality output for the {width}x{height} frame\n{node_logs(tmp_path / 'logs')}")

    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: listener.node.count_subscribers("/camera/image_raw") >= 1, 60,
                          "the quality node's camera subscription")
        node = psutil.Process(graph.nodes[0].process.pid)
        for _ in range(3):
            processed(720, 1280)
        baseline = node.memory_info().rss
        for _ in range(2):
            for height, width in SIZES:
                processed(height, width)
        processed(720, 1280)
        growth_mb = (node.memory_info().rss - baseline) / 2**20
        assert graph.nodes[0].process.poll() is None, node_logs(tmp_path / "logs")
    print(f"quality node RSS growth after 2 x {len(SIZES)} frame sizes up to 16 Mpx: {growth_mb:.0f} MB")
    assert growth_mb < GROWTH_LIMIT_MB, f"grew {growth_mb:.0f} MB\n{node_logs(tmp_path / 'logs')}"
