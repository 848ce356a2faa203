"""Image conversion for every encoding a camera may send, and clear errors for the rest."""
from types import SimpleNamespace

import numpy as np
import pytest

from cadenet_common.image_conversion import (bgr8_to_image_fields, image_fields_to_array, image_to_bgr8,
                                             ImageConversionError)

RNG = np.random.default_rng(1)
BGR = RNG.integers(0, 256, (5, 7, 3), dtype=np.uint8)


def message(encoding, array, step=None, data=None, bigendian=0):
    height, width = array.shape[:2]
    row = array.reshape(height, -1).view(np.uint8).reshape(height, -1)
    step = row.shape[1] if step is None else step
    padded = np.zeros((height, step), np.uint8)
    padded[:, :min(step, row.shape[1])] = row[:, :step]
    return SimpleNamespace(encoding=encoding, height=height, width=width, step=step,
                           is_bigendian=bigendian, data=padded.tobytes() if data is None else data)


@pytest.mark.parametrize("encoding, make", [
    ("bgr8", lambda bgr: bgr),
    ("rgb8", lambda bgr: bgr[:, :, ::-1].copy()),
    ("bgra8", lambda bgr: np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)])),
    ("rgba8", lambda bgr: np.dstack([bgr[:, :, ::-1], np.full(bgr.shape[:2], 9, np.uint8)])),
])
def test_colour_encodings_give_the_same_bgr(encoding, make):
    out = image_to_bgr8(message(encoding, make(BGR)))
    assert out.dtype == np.uint8 and out.shape == BGR.shape
    np.testing.assert_array_equal(out, BGR)


def test_mono8_becomes_three_equal_channels():
    grey = BGR[:, :, 0].copy()
    out = image_to_bgr8(message("mono8", grey))
    assert out.shape == (5, 7, 3)
    for channel in range(3):
        np.testing.assert_array_equal(out[:, :, channel], grey)


@pytest.mark.parametrize("bigendian", [0, 1])
def test_mono16_is_scaled_to_8_bits_in_either_byte_order(bigendian):
    values = np.array([[0, 65535, 32896, 257]], np.uint16)
    stored = values.astype(">u2" if bigendian else "<u2")
    msg = message("mono16", stored.view(np.uint8).reshape(1, 8), bigendian=bigendian)
    msg.width = 4
    out = image_to_bgr8(msg)
    np.testing.assert_array_equal(out[0, :, 0], [0, 255, 128, 1])


def test_padded_step_is_accepted_and_padding_ignored():
    msg = message("bgr8", BGR, step=7 * 3 + 5)
    np.testing.assert_array_equal(image_to_bgr8(msg), BGR)


def test_step_smaller_than_a_row_is_an_error():
    msg = message("bgr8", BGR)
    msg.step = 7 * 3 - 1
    msg.data = bytes(msg.step * 5)
    with pytest.raises(ImageConversionError, match="step"):
        image_to_bgr8(msg)


def test_wrong_data_length_is_an_error():
    msg = message("bgr8", BGR)
    msg.data = msg.data[:-1]
    with pytest.raises(ImageConversionError, match="data length"):
        image_to_bgr8(msg)


@pytest.mark.parametrize("height, width", [(0, 7), (5, 0), (0, 0)])
def test_zero_size_is_an_error(height, width):
    msg = SimpleNamespace(encoding="bgr8", height=height, width=width, step=width * 3, data=b"")
    with pytest.raises(ImageConversionError, match="zero-size"):
        image_to_bgr8(msg)


@pytest.mark.parametrize("encoding", ["yuv422", "bayer_rggb8", "32FC1", "jpeg", ""])
def test_unsupported_encoding_names_the_supported_ones(encoding):
    msg = SimpleNamespace(encoding=encoding, height=2, width=2, step=6, data=bytes(12))
    with pytest.raises(ImageConversionError, match="unsupported encoding.*bgr8"):
        image_to_bgr8(msg)


def test_round_trip_through_bgr8_fields():
    fields = bgr8_to_image_fields(BGR)
    assert fields["encoding"] == "bgr8" and fields["step"] == 21
    np.testing.assert_array_equal(image_to_bgr8(SimpleNamespace(**fields)), BGR)
    with pytest.raises(ImageConversionError):
        bgr8_to_image_fields(BGR.astype(np.float32))


def test_array_view_shape():
    assert image_fields_to_array("mono8", 3, 4, 4, bytes(12)).shape == (3, 4)


def test_real_sensor_msgs_image():
    from sensor_msgs.msg import Image

    msg = Image(height=5, width=7, encoding="rgb8", step=21, data=BGR[:, :, ::-1].tobytes())
    np.testing.assert_array_equal(image_to_bgr8(msg), BGR)
