"""
The camera input every camera node shares: raw ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``.

``camera_transport`` picks it with image_transport's topic naming: ``raw`` subscribes ``<camera_topic>``,
``compressed`` subscribes ``<camera_topic>/compressed`` (JPEG or PNG, what image_transport's compressed plugin
and most recordings carry). Either way the subscription takes the serialised bytes (``raw=True``) and
:class:`~cadenet_common.ros.node_tools.FrameIntake` reads them in place; a compressed frame is decoded by the
node's worker (``image_to_bgr8``), so a frame that a busy node drops is never decoded.
"""
from __future__ import annotations

from sensor_msgs.msg import CompressedImage, Image

from cadenet_common.ros.qos import CAMERA_QOS
from cadenet_common.ros.topics import camera_input_topic


def subscribe_camera(node, camera_topic: str, transport: str, callback, qos=CAMERA_QOS):
    """Subscribe ``callback(data, info)`` to the serialised camera frames of ``transport``; return the subscription."""
    kind = Image if transport == "raw" else CompressedImage
    return node.create_subscription(kind, camera_input_topic(camera_topic, transport), callback, qos, raw=True)
