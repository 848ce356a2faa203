"""
The whole fast path on a real dash-cam clip: player, safety, quality and tracker as processes.

/cadenet/tracks follows every safety frame with its stamp, ids persist, late quality detections are fused; the safety
node publishes the camera motion and the low-score candidate boxes of every frame it processes and the tracker uses
them.
"""
import time

from cadenet_msgs.msg import CameraMotion, DetectionArray, Track, TrackArray
from diagnostic_msgs.msg import DiagnosticArray
import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_bringup.graph_spec import graph_nodes, player_node
from cadenet_common.ros.conversions import stamp_to_nanoseconds
from cadenet_common.ros.qos import RELIABLE_QOS
from cadenet_common.shared_data import shared_dir
from cadenet_testing import camera_stamps, header_stamp_ns, latest_status, node_logs, offline_model_dir, running_graph

pytestmark = pytest.mark.system
VIDEO = shared_dir() / "video" / "test_video.mp4"
MODEL = offline_model_dir()
FRAMES = 30


@pytest.mark.skipif(not (VIDEO.is_file() and MODEL.is_dir()), reason=f"needs {VIDEO} and YOLO11n ({MODEL})")
def test_tracks_follow_every_safety_frame_and_absorb_quality(ros_env, listener, tmp_path):
    bag = tmp_path / "bag"
    assert make_bag([str(VIDEO), str(bag), "--limit", str(FRAMES), "--rate", "5"]) == 0
    stamps = camera_stamps(bag)
    listener.subscribe(DetectionArray, "/cadenet/safety/detections", RELIABLE_QOS)
    listener.subscribe(TrackArray, "/cadenet/tracks", RELIABLE_QOS)
    listener.subscribe(CameraMotion, "/cadenet/camera_motion", RELIABLE_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    nodes = graph_nodes(only=["safety_node", "quality_node", "tracker_node"],
                        overrides=["quality_node:quality_model:=yolo11n", "quality_node:allow_download:=false",
                                   "tracker_node:diagnostics_period:=0.5"])
    # paced on the quality stream (each frame waits for the quality array of the one before, at most 60 s): how many
    # frames it answers in time is the machine's speed, not the code's, and the test is about the fusion
    nodes.append(player_node(str(bag), rate=1.0, wait_for_subscribers=2,
                             overrides=["pace_topics:=['cadenet/quality/detections']", "pace_timeout:=60.0"]))
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: listener.node.count_publishers("/cadenet/tracks") >= 1, 60, "the tracker")
        listener.wait_for(lambda: graph.nodes[-1].process.poll() is not None, 600, "the bag to be played")
        time.sleep(4.0)
        alive = {n.name: n.process.poll() is None for n in graph.nodes[:-1]}
        assert all(alive.values()), f"{alive}\n{node_logs(tmp_path / 'logs')}"
    safety = listener.received("/cadenet/safety/detections")
    tracks = listener.received("/cadenet/tracks")
    logs = node_logs(tmp_path / "logs")
    assert [header_stamp_ns(a) for a in safety] == stamps, logs
    assert [header_stamp_ns(t) for t in tracks] == stamps, "one TrackArray per safety frame, with its stamp\n" + logs
    assert [t.frame_sequence for t in tracks] == [a.frame_sequence for a in safety]
    # Real video of cars ahead: tracks live across frames under one id.
    hits = [track.hits for array in tracks for track in array.tracks]
    assert hits and max(hits) >= 5, logs
    ids_per_frame = [{track.id for track in array.tracks} for array in tracks[5:]]
    persistent = set.intersection(*ids_per_frame[:5]) if len(ids_per_frame) >= 5 else set()
    assert persistent, "some track should persist through five consecutive frames"
    # Late quality detections reached the tracker and updated live tracks.
    assert sum(t.late_detections_fused for t in tracks) > 0, logs
    assert any(track.updated_by & Track.UPDATED_BY_QUALITY for array in tracks for track in array.tracks)
    assert max(t.mean_quality_lag for t in tracks) > 0
    for array in tracks:
        for track in array.tracks:
            assert track.x_min < track.x_max and track.y_min < track.y_max and 0 <= track.confidence <= 1
    # The camera motion of every safety frame, relative to the one before; one scene; the tracker used it.
    motions = listener.received("/cadenet/camera_motion")
    assert [header_stamp_ns(m) for m in motions] == [header_stamp_ns(a) for a in safety], logs
    assert [m.scene_change for m in motions] == [True] + [False] * (len(motions) - 1)
    assert [stamp_to_nanoseconds(m.previous_stamp) for m in motions[1:]] == [header_stamp_ns(a) for a in safety[:-1]]
    assert sum(m.valid for m in motions) >= len(motions) - 2
    status = latest_status(listener, "cadenet: tracker_node")
    assert int(status.get("camera_motion_used", 0)) >= len(motions) - 3, status
    # every frame's low-score candidates (published just before its detections) reached the tracker's second stage
    assert int(status.get("candidates_used", 0)) >= len(motions) - 3, status
