"""rosbag2 written by make_bag/BagWriter reads back with rosbags: counts, stamps, pixels, GT."""
import json
import pathlib

import cv2
import numpy as np
import pytest

from cadenet_bag.bagio import BagReader, BagWriter, typestore
from cadenet_bag.make_bag import main as make_bag
from cadenet_common.detections import Detections
from cadenet_common.image_conversion import image_to_bgr8
from cadenet_common.shared_data import shared_dir
from cadenet_datasets.dawn import iter_samples
from cadenet_testing import synthetic_street_frames

DAWN = shared_dir() / "dawn"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_writer_round_trip(tmp_path, storage):
    frames = list(synthetic_street_frames(4, 24, 32))
    truth = Detections(boxes=[[1, 2, 10, 12]], scores=[1.0], class_ids=[2])
    with BagWriter(tmp_path / "bag", storage=storage) as writer:
        for index, frame in enumerate(frames):
            writer.write_frame(frame, 1_000_000_000 + index * 100_000_000, "cam", index,
                               ground_truth=truth, condition="fog")
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    with BagReader(tmp_path / "bag") as reader:
        assert reader.topics["/camera/image_raw"] == ("sensor_msgs/msg/Image", 4)
        assert reader.topics["/dawn/ground_truth"][1] == 4 and reader.topics["/dawn/weather"][1] == 4
        images = [(t, m) for topic, t, m in reader.decoded(["/camera/image_raw"])]
        gts = [m for topic, t, m in reader.decoded(["/dawn/ground_truth"])]
        weather = [m for topic, t, m in reader.decoded(["/dawn/weather"])]
    for index, (bag_time, msg) in enumerate(images):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert stamp == bag_time == 1_000_000_000 + index * 100_000_000
        assert msg.header.frame_id == "cam"
        np.testing.assert_array_equal(image_to_bgr8(msg), frames[index])
    assert gts[0].stream == "ground_truth" and gts[2].frame_sequence == 2
    box = gts[0].detections[0]
    assert (box.class_name, box.x_min, box.y_max) == ("car", 1.0, 12.0)
    assert weather[0].condition == "fog" and weather[0].source == 3
    assert list(weather[0].conditions) == ["fog", "rain", "sand", "snow"]


def _write_images(folder: pathlib.Path) -> None:
    folder.mkdir()
    for index, frame in enumerate(synthetic_street_frames(3, 40, 60)):
        cv2.imwrite(str(folder / f"img_{index}.jpg"), frame)
    whole = (folder / "img_1.jpg").read_bytes()
    (folder / "img_3_truncated.jpg").write_bytes(whole[: len(whole) * 2 // 3])
    (folder / "img_4_garbage.jpg").write_bytes(b"this is not a jpeg")


def test_make_bag_reports_bad_images_and_keeps_going(tmp_path, capsys):
    _write_images(tmp_path / "images")
    assert make_bag([str(tmp_path / "images"), str(tmp_path / "bag"), "--rate", "5"]) == 0
    err = capsys.readouterr().err
    assert "SKIPPED" in err and "img_4_garbage" in err
    assert "WARNING" in err and "img_3_truncated" in err
    manifest = json.loads((tmp_path / "bag" / "cadenet_manifest.json").read_text())
    assert manifest["frames"] == 4 and len(manifest["skipped"]) == 1
    with BagReader(tmp_path / "bag") as reader:
        stamps = [t for _, t, _ in reader.decoded(["/camera/image_raw"])]
        assert "/dawn/ground_truth" not in {t for t, (_, n) in reader.topics.items() if n}
    assert np.allclose(np.diff(stamps), 200_000_000)
    # Unchanged input and options: skipped; the existing bag is kept, not overwritten.
    assert make_bag([str(tmp_path / "images"), str(tmp_path / "bag"), "--rate", "5", "--skip-existing"]) == 0
    assert "up to date" in capsys.readouterr().out
    assert make_bag([str(tmp_path / "images"), str(tmp_path / "bag")]) == 2


def test_make_bag_errors_are_clear(tmp_path, capsys):
    assert make_bag([str(tmp_path / "nope"), str(tmp_path / "bag")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="not a rosbag2"):
        BagReader(tmp_path)


@pytest.mark.skipif(not DAWN.is_dir(), reason=f"DAWN not found at {DAWN}")
def test_make_bag_on_dawn_keeps_ground_truth(tmp_path):
    assert make_bag([str(DAWN), str(tmp_path / "dawn"), "--limit", "3"]) == 0
    expected = list(iter_samples(DAWN))[:3]
    with BagReader(tmp_path / "dawn") as reader:
        gts = [m for _, _, m in reader.decoded(["/dawn/ground_truth"])]
        labels = [m.condition for _, _, m in reader.decoded(["/dawn/weather"])]
    assert [len(m.detections) for m in gts] == [len(s.ground_truth) for s in expected]
    assert labels == [s.condition for s in expected]
    first = expected[0].ground_truth
    np.testing.assert_allclose([gts[0].detections[0].x_min, gts[0].detections[0].y_min], first.boxes[0, :2])
    assert gts[0].image_width == expected[0].width


def test_typestore_knows_cadenet_messages():
    store = typestore()
    for name in ("Detection", "DetectionArray", "Track", "TrackArray", "WeatherState", "QualityFeedback",
                 "StageTimings"):
        assert f"cadenet_msgs/msg/{name}" in store.types


def test_compressed_bag_holds_jpeg_frames_on_the_image_transport_topic(tmp_path):
    video = shared_dir() / "video" / "test_video.mp4"
    if not video.is_file():
        pytest.skip(f"needs {video}")
    raw, jpeg = tmp_path / "raw", tmp_path / "jpeg"
    assert make_bag([str(video), str(raw), "--limit", "5"]) == 0
    assert make_bag([str(video), str(jpeg), "--limit", "5", "--compressed", "--jpeg-quality", "80"]) == 0
    assert make_bag([str(video), str(tmp_path / "bad"), "--compressed", "--jpeg-quality", "0"]) == 2
    with BagReader(raw) as reader:
        originals = [image_to_bgr8(m) for _, _, m in reader.decoded(["/camera/image_raw"])]
        assert reader.camera_transport == "raw"
    with BagReader(jpeg) as reader:
        assert reader.topics["/camera/image_raw/compressed"] == ("sensor_msgs/msg/CompressedImage", 5)
        assert reader.camera_topics == ["/camera/image_raw/compressed"] and reader.camera_transport == "compressed"
        frames = [m for _, _, m in reader.decoded(["/camera/image_raw/compressed"])]
    assert frames[0].format == "bgr8; jpeg compressed bgr8"
    for original, msg in zip(originals, frames):
        decoded = image_to_bgr8(msg)
        assert decoded.shape == original.shape and np.abs(decoded.astype(int) - original).mean() < 4
    manifest = json.loads((jpeg / "cadenet_manifest.json").read_text())
    assert manifest["compression"] == "jpeg" and manifest["jpeg_quality"] == 80
    size = lambda folder: sum(p.stat().st_size for p in folder.rglob("*.mcap"))  # noqa: E731
    assert size(jpeg) * 5 < size(raw), "JPEG frames are a fraction of the raw ones"
