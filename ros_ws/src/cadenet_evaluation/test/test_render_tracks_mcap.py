"""render_tracks --mcap: the bag's frames and the graph's output, as Foxglove channels, read back from the file."""
import json
from types import SimpleNamespace

import pytest

from cadenet_bag.bagio import BagReader, BagWriter
from cadenet_common.compressed_image import decode_compressed
from cadenet_evaluation.render_tracks import write_mcap
from cadenet_testing import decode_image_annotations, protobuf_fields, synthetic_street_frames
from cadenet_visualization.foxglove_streams import (CAMERA_CHANNEL, QUALITY_CHANNEL, SAFETY_CHANNEL, TRACKS_CHANNEL,
                                                    WEATHER_CHANNEL)

START, PERIOD = 1_700_000_000_000_000_000, 100_000_000


def recorded(stamps):
    """Return what TrackRecorder would hold: a track per frame, safety boxes, one quality array, one weather."""
    def box(x):
        return {"x_min": float(x), "y_min": 20.0, "x_max": float(x + 50), "y_max": 80.0}

    tracks = {s: SimpleNamespace(tracks=[SimpleNamespace(id=3, class_name="car", confidence=0.7, updated_by=1,
                                                         time_since_update=0.0, **box(10 + i))])
              for i, s in enumerate(stamps)}
    safety = {s: SimpleNamespace(detections=[SimpleNamespace(**box(10 + i))]) for i, s in enumerate(stamps)}
    quality = {stamps[1]: SimpleNamespace(detections=[SimpleNamespace(**box(11)), SimpleNamespace(**box(90))])}
    weather = {stamps[2]: SimpleNamespace(condition="rain", severity=0.5, conditions=["rain", "fog"],
                                          probabilities=[0.8, 0.2], source=4, recommended_filter="")}
    return SimpleNamespace(tracks=tracks, safety=safety, quality=quality, weather=weather)


@pytest.mark.parametrize("compression", [None, "jpeg"])
def test_mcap_holds_every_frame_and_annotation_at_its_stamp(tmp_path, compression):
    from mcap.reader import make_reader

    frames = list(synthetic_street_frames(4, 120, 160))
    with BagWriter(tmp_path / "bag", compression=compression, quality=85) as writer:
        for index, frame in enumerate(frames):
            writer.write_frame(frame, START + index * PERIOD, "camera", index)
    stamps = [START + i * PERIOD for i in range(4)]
    path = write_mcap(tmp_path / "bag", recorded(stamps), tmp_path / "out" / "graph.mcap", total=3)

    by_topic = {}
    with open(path, "rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages():
            by_topic.setdefault(channel.topic, []).append((schema.name, message))
    assert [m.log_time for _, m in by_topic[CAMERA_CHANNEL]] == stamps[:3], "the first `total` frames"
    assert [m.log_time for _, m in by_topic[TRACKS_CHANNEL]] == stamps[:3]
    assert len(by_topic[SAFETY_CHANNEL]) == 3 and [m.log_time for _, m in by_topic[QUALITY_CHANNEL]] == [stamps[1]]
    assert {name for name, _ in by_topic[TRACKS_CHANNEL]} == {"foxglove.ImageAnnotations"}
    image = protobuf_fields(by_topic[CAMERA_CHANNEL][0][1].data)
    assert image[3] == [b"jpeg"] and decode_compressed(image[2][0]).shape == (120, 160, 3)
    if compression:  # the bag's JPEG goes in as it is
        with BagReader(tmp_path / "bag") as reader:
            first = next(m for _, _, m in reader.decoded(reader.camera_topics))
        assert image[2][0] == bytes(first.data)
    track = decode_image_annotations(by_topic[TRACKS_CHANNEL][1][1].data)
    assert track["texts"] == ["#3 car 0.70 S"] and track["outlines"][0]["points"][0] == (11.0, 20.0)
    assert len(decode_image_annotations(by_topic[QUALITY_CHANNEL][0][1].data)["outlines"]) == 2
    (_, weather), = by_topic[WEATHER_CHANNEL]
    assert weather.log_time == stamps[2] and json.loads(weather.data)["condition"] == "rain"
