"""
The live views as processes over real DDS: the track overlay for RViz / rqt, and the Foxglove bridge.

The test plays the graph's part (camera frames, raw or JPEG, and TrackArrays of the same stamps), so what is drawn
where is known: the overlay's pixels on each track's outline are the track's id colour, the image carries the
source frame's header, the ImageMarkers outline the same boxes, and a corrupt compressed frame is a counted
bad frame that leaves the node up. A WebSocket client on loopback subscribes to the bridge's channels and decodes
an annotation message and the camera frame it streams.
"""
import json
import struct
import time

from cadenet_msgs.msg import Track, TrackArray, WeatherState
import cv2
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage, Image
from visualization_msgs.msg import ImageMarker

from cadenet_bringup.graph_spec import graph_nodes
from cadenet_common.compressed_image import encode_compressed, transport_format
from cadenet_common.ros.qos import CAMERA_QOS, LATCHED_QOS, RELIABLE_QOS
from cadenet_testing import (decode_image_annotations, free_loopback_port, latest_status, node_logs, running_graph,
                             WebSocketClient)
from cadenet_visualization.foxglove_streams import CAMERA_CHANNEL, TRACKS_CHANNEL
from cadenet_visualization.overlay import id_colour

pytestmark = pytest.mark.system
BOX = (200.0, 100.0, 400.0, 260.0)  # x_min, y_min, x_max, y_max of the test's track
TRACK_ID = 42


def camera_frame(sec: int) -> np.ndarray:
    """Return a smooth grey frame (JPEG keeps it close) with a dark rectangle where the track is."""
    frame = np.full((360, 640, 3), 110, np.uint8)
    frame[120:240, 220:380] = (40, 40, 40)
    return frame


def image_msg(frame: np.ndarray, sec: int) -> Image:
    msg = Image(height=frame.shape[0], width=frame.shape[1], encoding="bgr8", step=frame.shape[1] * 3,
                data=frame.tobytes())
    msg.header.stamp.sec, msg.header.frame_id = sec, "front_camera"
    return msg


def compressed_msg(data: bytes, sec: int) -> CompressedImage:
    msg = CompressedImage(format=transport_format("jpeg"), data=data)
    msg.header.stamp.sec, msg.header.frame_id = sec, "front_camera"
    return msg


def track_array(sec: int, coasting_id: int = 43) -> TrackArray:
    msg = TrackArray()
    msg.header.stamp.sec, msg.header.frame_id = sec, "front_camera"
    live = Track(id=TRACK_ID, class_id=2, class_name="car", x_min=BOX[0], y_min=BOX[1], x_max=BOX[2], y_max=BOX[3],
                 confidence=0.9, hits=5, updated_by=Track.UPDATED_BY_SAFETY)
    coasting = Track(id=coasting_id, class_id=7, class_name="truck", x_min=450.0, y_min=150.0, x_max=600.0,
                     y_max=300.0, confidence=0.5, hits=4, time_since_update=0.2, updated_by=Track.UPDATED_BY_NONE)
    msg.tracks = [live, coasting]
    return msg


def near(pixel, colour, tolerance=60) -> bool:
    return int(np.abs(np.asarray(pixel, int) - colour).max()) <= tolerance


@pytest.mark.parametrize("transport", ["raw", "compressed"])
def test_overlay_draws_each_track_on_its_frame_for_rviz_and_rqt(ros_env, listener, tmp_path, transport):
    compressed = transport == "compressed"
    camera_topic = "/camera/image_raw/compressed" if compressed else "/camera/image_raw"
    camera = listener.publisher(CompressedImage if compressed else Image, camera_topic, CAMERA_QOS)
    tracks = listener.publisher(TrackArray, "/cadenet/tracks", RELIABLE_QOS)
    weather = listener.publisher(WeatherState, "/cadenet/weather", LATCHED_QOS)
    listener.subscribe(Image, "/cadenet/debug/tracks", RELIABLE_QOS)  # RViz's and rqt's default: reliable
    listener.subscribe(ImageMarker, "/cadenet/debug/track_markers", RELIABLE_QOS)
    listener.subscribe(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
    nodes = graph_nodes(only=["overlay_node"], overrides=[
        "overlay_node:rate:=50.0", "overlay_node:diagnostics_period:=0.5",
        f"overlay_node:camera_transport:={transport}"])
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        listener.wait_for(lambda: listener.node.count_subscribers(camera_topic) >= 1 and
                          listener.node.count_subscribers("/cadenet/tracks") >= 1, 90, "the overlay's subscriptions")
        weather.publish(WeatherState(condition="fog", conditions=["fog"], probabilities=[1.0]))
        sec = 10
        deadline = time.monotonic() + 90
        for wanted in (1, 3):  # compressed: garbage once the node answers, then it must go on answering
            while len(listener.received("/cadenet/debug/tracks")) < wanted and time.monotonic() < deadline:
                frame = camera_frame(sec)
                camera.publish(compressed_msg(encode_compressed(frame, "jpeg", 90), sec) if compressed
                               else image_msg(frame, sec))
                time.sleep(0.2)  # the frame first, then its tracks, as the safety stream's latency has it
                tracks.publish(track_array(sec))
                time.sleep(0.3)
                sec += 1
            if compressed and wanted == 1:
                camera.publish(compressed_msg(b"\xff\xd8\xff definitely not a JPEG", sec))
                sec += 1
                time.sleep(0.3)
        logs = node_logs(tmp_path / "logs")
        overlays = listener.received("/cadenet/debug/tracks")
        assert overlays, "no overlay image\n" + logs
        listener.wait_for(lambda: int(latest_status(listener, "cadenet: overlay_node").get("overlays_published", 0))
                          >= len(overlays), 30, "the overlay's diagnostics")
        status = latest_status(listener, "cadenet: overlay_node")
        assert graph.nodes[0].process.poll() is None, logs
    image = overlays[-1]
    assert image.header.frame_id == "front_camera" and 10 <= image.header.stamp.sec < sec, "the source frame's header"
    assert (image.width, image.height, image.encoding) == (640, 360, "bgr8")
    pixels = np.frombuffer(bytes(image.data), np.uint8).reshape(360, 640, 3)
    middle = int((BOX[1] + BOX[3]) / 2)
    assert near(pixels[middle, int(BOX[0])], id_colour(TRACK_ID)), pixels[middle, int(BOX[0]) - 2:int(BOX[0]) + 3]
    assert near(pixels[middle, int(BOX[2])], id_colour(TRACK_ID))
    assert near(pixels[225, 450], id_colour(43)), "the coasting track is drawn too"
    assert near(pixels[180, 300], (40, 40, 40), 12), "inside the box the frame shows through"
    assert pixels[:10].mean() < 110 * 0.6, "the status band (weather, quality lag) darkens the top"
    markers = [m for m in listener.received("/cadenet/debug/track_markers") if m.header.stamp == image.header.stamp]
    assert sorted(m.id for m in markers) == [TRACK_ID, 43]
    marker = next(m for m in markers if m.id == TRACK_ID)
    assert marker.type == ImageMarker.POLYGON and marker.header.frame_id == "front_camera"
    assert [(p.x, p.y) for p in marker.points] == [(BOX[0], BOX[1]), (BOX[2], BOX[1]), (BOX[2], BOX[3]),
                                                   (BOX[0], BOX[3])]
    blue, green, red = id_colour(TRACK_ID)
    assert np.allclose([marker.outline_color.r, marker.outline_color.g, marker.outline_color.b],
                       [red / 255, green / 255, blue / 255], atol=1e-6)
    assert int(status["frames_received"]) >= len(overlays)
    if compressed:
        assert int(status["frames_bad"]) == 1 and int(status["errors.bad_image"]) == 1, status
        assert "neither JPEG nor PNG" in logs or "frame header" in logs, logs


def test_foxglove_bridge_streams_annotations_and_the_camera_to_a_websocket_client(ros_env, listener, tmp_path):
    port = free_loopback_port()
    camera = listener.publisher(CompressedImage, "/camera/image_raw/compressed", CAMERA_QOS)
    tracks = listener.publisher(TrackArray, "/cadenet/tracks", RELIABLE_QOS)
    nodes = graph_nodes(only=["foxglove_bridge"], overrides=[
        f"foxglove_bridge:port:={port}", "foxglove_bridge:camera_transport:=compressed",
        "foxglove_bridge:max_image_rate:=50.0"])
    jpeg = encode_compressed(camera_frame(0), "jpeg", 85)
    with running_graph(nodes, ros_env, tmp_path / "logs") as graph:
        deadline, client = time.monotonic() + 90, None
        while client is None:
            try:
                client = WebSocketClient(port, "foxglove.sdk.v1")
            except OSError:
                if time.monotonic() > deadline or graph.nodes[0].process.poll() is not None:
                    raise AssertionError("the bridge's server never accepted\n" + node_logs(tmp_path / "logs"))
                time.sleep(0.5)
        try:
            assert client.subprotocol == "foxglove.sdk.v1"
            channels = {}
            while not {TRACKS_CHANNEL, CAMERA_CHANNEL} <= set(channels):
                opcode, payload = client.receive()
                document = json.loads(payload) if opcode == 1 else {}
                if document.get("op") == "advertise":
                    channels.update({c["topic"]: c for c in document["channels"]})
            assert channels[TRACKS_CHANNEL]["schemaName"] == "foxglove.ImageAnnotations"
            assert channels[TRACKS_CHANNEL]["encoding"] == "protobuf"
            client.send_text(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": channels[TRACKS_CHANNEL]["id"]},
                {"id": 2, "channelId": channels[CAMERA_CHANNEL]["id"]}]}))
            listener.wait_for(lambda: listener.node.count_subscribers("/cadenet/tracks") >= 1 and
                              listener.node.count_subscribers("/camera/image_raw/compressed") >= 1, 60,
                              "the bridge's subscriptions")
            received, sec = {}, 100
            client.sock.settimeout(1.0)
            deadline = time.monotonic() + 60
            while len(received) < 2 and time.monotonic() < deadline:
                camera.publish(compressed_msg(jpeg, sec))
                tracks.publish(track_array(sec))
                sec += 1
                try:
                    while len(received) < 2:
                        opcode, payload = client.receive()
                        if opcode == 2 and payload[0] == 1:  # MessageData: op, subscription, log time, message
                            subscription, log_time = struct.unpack("<IQ", payload[1:13])
                            received.setdefault(subscription, (log_time, payload[13:]))
                except OSError:  # socket timeout: publish again
                    pass
        finally:
            client.close()
    assert set(received) == {1, 2}, f"messages on subscriptions {sorted(received)}\n" + node_logs(tmp_path / "logs")
    log_time, annotations = received[1]
    assert log_time % 1_000_000_000 == 0 and log_time // 1_000_000_000 >= 100, "logged at the source frame's stamp"
    decoded = decode_image_annotations(annotations)
    assert decoded["texts"] == ["#42 car 0.90 S", "#43 truck 0.50  coasting"]
    assert decoded["outlines"][0]["points"] == [(BOX[0], BOX[1]), (BOX[2], BOX[1]), (BOX[2], BOX[3]),
                                                (BOX[0], BOX[3])]
    assert decoded["outlines"][0]["thickness"] > decoded["outlines"][1]["thickness"], "coasting drawn thinner"
    _, image = received[2]
    assert jpeg in image, "a JPEG camera frame is streamed as it came, not re-encoded"
    assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).shape == (360, 640, 3)
