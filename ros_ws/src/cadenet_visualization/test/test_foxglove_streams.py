"""The Foxglove channels written to an MCAP read back: every channel, its schema, each message at its stamp."""
import json
from types import SimpleNamespace

import numpy as np

from cadenet_common.compressed_image import decode_compressed
from cadenet_testing import decode_image_annotations, protobuf_fields
from cadenet_visualization.foxglove_streams import (CAMERA_CHANNEL, FoxgloveStreams, QUALITY_CHANNEL, SAFETY_CHANNEL,
                                                    TRACKS_CHANNEL, WEATHER_CHANNEL)
from cadenet_visualization.overlay import id_colour

STAMP = 1_700_000_000_250_000_000


def test_every_channel_reads_back_from_an_mcap(tmp_path):
    import foxglove
    from mcap.reader import make_reader

    context = foxglove.Context()
    path = tmp_path / "graph.mcap"
    writer = foxglove.open_mcap(path, context=context)
    streams = FoxgloveStreams(context, jpeg_quality=90)
    frame = np.full((48, 64, 3), 120, np.uint8)
    box = SimpleNamespace(x_min=4.0, y_min=5.0, x_max=30.0, y_max=40.0)
    track = SimpleNamespace(id=5, class_name="car", confidence=0.9, updated_by=1, time_since_update=0.0, **vars(box))
    weather = SimpleNamespace(condition="fog", severity=0.4, conditions=["fog", "rain"], probabilities=[0.7, 0.3],
                              source=4, recommended_filter="clahe_lab")
    streams.log_frame(STAMP, "camera", bgr=frame)
    streams.log_tracks([track], STAMP)
    streams.log_detections("safety", [box], STAMP)
    streams.log_detections("quality", [box, box], STAMP)
    streams.log_weather(weather, STAMP)
    writer.close()

    with open(path, "rb") as handle:
        messages = {channel.topic: (schema.name, message) for schema, channel, message in
                    make_reader(handle).iter_messages()}
    assert set(messages) == {CAMERA_CHANNEL, TRACKS_CHANNEL, SAFETY_CHANNEL, QUALITY_CHANNEL, WEATHER_CHANNEL}
    assert {topic: name for topic, (name, _) in messages.items() if topic != WEATHER_CHANNEL} == {
        CAMERA_CHANNEL: "foxglove.CompressedImage", TRACKS_CHANNEL: "foxglove.ImageAnnotations",
        SAFETY_CHANNEL: "foxglove.ImageAnnotations", QUALITY_CHANNEL: "foxglove.ImageAnnotations"}
    assert all(message.log_time == STAMP for _, message in messages.values())
    image = protobuf_fields(messages[CAMERA_CHANNEL][1].data)
    assert image[3] == [b"jpeg"] and image[4] == [b"camera"]
    assert np.abs(decode_compressed(image[2][0]).astype(int) - 120).max() <= 2
    tracks = decode_image_annotations(messages[TRACKS_CHANNEL][1].data)
    assert tracks["texts"] == ["#5 car 0.90 S"]
    outline, = tracks["outlines"]
    assert outline["points"] == [(4.0, 5.0), (30.0, 5.0), (30.0, 40.0), (4.0, 40.0)] and outline["type"] == 2
    blue, green, red = id_colour(5)
    assert np.allclose(outline["colour"], (red / 255, green / 255, blue / 255, 1.0))
    assert len(decode_image_annotations(messages[QUALITY_CHANNEL][1].data)["outlines"]) == 2
    document = json.loads(messages[WEATHER_CHANNEL][1].data)
    assert document["condition"] == "fog" and document["probabilities"] == {"fog": 0.7, "rain": 0.3}
    assert streams.logged == {"camera": 1, "tracks": 1, "safety": 1, "quality": 1, "weather": 1}
