"""
The raw CDR reader agrees with rclpy's own serialiser on every field.

It views the pixels in place, and refuses truncated or foreign bytes with a reason.
"""
import numpy as np
import pytest

from cadenet_common.cdr import CdrError, header_stamp_ns, image_fields
from cadenet_common.image_conversion import image_to_bgr8


@pytest.mark.parametrize("frame_id, encoding, width",
                         [("camera", "bgr8", 7), ("", "mono8", 5), ("front_left_optical", "rgba8", 3)])
def test_fields_and_pixels_match_the_deserialised_message(frame_id, encoding, width):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    channels = {"bgr8": 3, "mono8": 1, "rgba8": 4}[encoding]
    pixels = np.random.default_rng(width).integers(0, 256, (4, width * channels), dtype=np.uint8)
    msg = Image(height=4, width=width, encoding=encoding, step=width * channels, data=pixels.tobytes())
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1_700_000_123, 456_789, frame_id
    data = serialize_message(msg)
    fields = image_fields(data)
    assert (fields.stamp_sec, fields.stamp_nanosec, fields.frame_id) == (1_700_000_123, 456_789, frame_id)
    assert (fields.height, fields.width, fields.encoding, fields.step) == (4, width, encoding, width * channels)
    assert bytes(fields.data) == pixels.tobytes() and header_stamp_ns(data) == 1_700_000_123_000_456_789
    np.testing.assert_array_equal(image_to_bgr8(fields), image_to_bgr8(msg))


def test_truncated_and_foreign_bytes_are_refused():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    data = serialize_message(Image(height=2, width=2, encoding="mono8", step=2, data=bytes(4)))
    with pytest.raises(CdrError, match="truncated"):
        image_fields(data[:-2])
    with pytest.raises(CdrError, match="encapsulation"):
        image_fields(b"\x89PNG\r\n\x1a\n" + bytes(40))
    assert header_stamp_ns(b"\x00") is None
