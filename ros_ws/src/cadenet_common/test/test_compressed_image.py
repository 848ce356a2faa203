"""
Compressed camera frames (sensor_msgs/CompressedImage, JPEG and PNG) as image_transport writes them.

Their headers are read without decoding, they decode to the frame, and garbage is refused with a reason where it
arrives: counted as a bad frame, never raised.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from cadenet_common.cdr import CdrError, compressed_image_fields
from cadenet_common.compressed_image import check_compressed, decode_compressed, encode_compressed, transport_format
from cadenet_common.image_conversion import image_to_bgr8, ImageConversionError

# a smooth frame with one block, as camera images are (JPEG's error on pixel noise says nothing of them)
_ROWS, _COLUMNS = np.mgrid[0:72, 0:96]
FRAME = np.dstack([_ROWS * 3, _COLUMNS * 2, (_ROWS + _COLUMNS) % 256]).astype(np.uint8)
FRAME[20:50, 30:70] = (40, 40, 200)


@pytest.mark.parametrize("kind, mean_error", [("jpeg", 3.0), ("png", 0.0)])
def test_encoded_frames_report_their_size_and_decode_to_the_frame(kind, mean_error):
    data = encode_compressed(FRAME, kind, quality=95)
    info = check_compressed(data)
    assert (info.kind, info.width, info.height) == (kind, 96, 72)
    decoded = decode_compressed(data)
    assert decoded.shape == FRAME.shape and decoded.dtype == np.uint8
    assert np.abs(decoded.astype(int) - FRAME).mean() <= mean_error  # JPEG is lossy, PNG exact


def test_progressive_jpeg_and_grey_png_are_read():
    import cv2

    ok, progressive = cv2.imencode(".jpg", FRAME, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok and check_compressed(progressive.tobytes()).width == 96
    grey = encode_compressed(FRAME[:, :, 0], "png")
    out = decode_compressed(grey)
    assert out.shape == (72, 96, 3) and (out[:, :, 0] == FRAME[:, :, 0]).all()


@pytest.mark.parametrize("data, reason", [
    (b"", "empty"),
    (b"GIF89a" + bytes(30), "neither JPEG nor PNG"),
    (b"\xff\xd8\xff\xe0\x00\x10JFIF", "without a frame header"),
    (b"\x89PNG\r\n\x1a\n" + bytes(4), "without an IHDR"),
])
def test_garbage_is_refused_with_a_reason(data, reason):
    with pytest.raises(ImageConversionError, match=reason):
        check_compressed(data)


def test_corrupt_pixels_fail_to_decode_as_a_conversion_error():
    data = encode_compressed(FRAME, "png")
    with pytest.raises(ImageConversionError, match="could not be decoded"):
        decode_compressed(data[:len(data) // 2])  # the header survives, the pixels do not


def test_cdr_reader_matches_rclpy_and_the_intake_takes_good_frames_and_counts_bad_ones():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CompressedImage

    from cadenet_common.ros.node_tools import ErrorCounter, FrameIntake

    msg = CompressedImage(format=transport_format("jpeg"), data=encode_compressed(FRAME, "jpeg"))
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1_700_000_001, 7, "cam"
    data = serialize_message(msg)
    fields = compressed_image_fields(data)
    assert (fields.stamp_sec, fields.stamp_nanosec, fields.frame_id) == (1_700_000_001, 7, "cam")
    assert fields.format == "bgr8; jpeg compressed bgr8" and bytes(fields.data) == bytes(msg.data)
    with pytest.raises(CdrError):
        compressed_image_fields(data[:20])

    logged = []
    intake = FrameIntake(ErrorCounter(SimpleNamespace(error=logged.append)), compressed=True)
    frame = intake.accept(data, {"publication_sequence_number": 1})
    assert frame is not None and (frame.width, frame.height, frame.encoding) == (96, 72, "jpeg")
    assert frame.header.stamp.sec == 1_700_000_001 and frame.header.frame_id == "cam"
    np.testing.assert_array_equal(image_to_bgr8(frame), decode_compressed(bytes(msg.data)))
    bad = CompressedImage(format="jpeg", data=b"not an image at all")
    assert intake.accept(serialize_message(bad), {"publication_sequence_number": 2}) is None
    assert intake.accept(data[:30], {"publication_sequence_number": 4}) is None  # truncated CDR
    values = intake.diagnostic_values()
    assert (values["frames_received"], values["frames_bad"], values["frames_lost_before_node"]) == (3, 2, 1)
    assert intake.errors["bad_image"] == 2 and any("neither JPEG nor PNG" in line for line in logged)
