"""Subscriptions to the four rectified-stereo inputs, synchronised by header stamp.

message_filters is used when the ROS install has it; otherwise our StampSynchronizer,
which has the same semantics and also counts messages that never found partners.
"""

from functools import partial
from typing import Callable, Optional

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from wave_stereo_ros.pipeline.sync import StampSynchronizer

try:
    import message_filters
except ImportError:  # not on PyPI: pip-only installs fall back to our synchroniser
    message_filters = None

INPUTS = (
    ('left/image_rect', Image),
    ('right/image_rect', Image),
    ('left/camera_info', CameraInfo),
    ('right/camera_info', CameraInfo),
)


def input_qos(reliable: bool, depth: int) -> QoSProfile:
    """SensorData QoS (best effort, volatile), or the same made reliable for bag playback.

    The history is as deep as the synchroniser's queue, so a burst that the synchroniser
    could still pair is not lost in the subscription first.
    """
    qos = QoSProfile(
        history=qos_profile_sensor_data.history, depth=depth,
        reliability=qos_profile_sensor_data.reliability,
        durability=qos_profile_sensor_data.durability)
    if reliable:
        qos.reliability = ReliabilityPolicy.RELIABLE
    return qos


class StereoInputs:
    """Call `on_set(left_image, right_image, left_info, right_info)` per synchronised set.

    The callback runs under the synchroniser's lock, so it must only hand the set on.
    """

    def __init__(self, node: Node, on_set: Callable[..., None], *, approximate: bool,
                 slop: float, queue_size: int, reliable: bool):
        """Subscribe to the relative input topics of `node` with the chosen sync policy."""
        self._node = node
        qos = input_qos(reliable, queue_size)
        self._own_sync: Optional[StampSynchronizer] = None
        if message_filters is not None:
            filters = [message_filters.Subscriber(node, msg_type, topic, qos_profile=qos)
                       for topic, msg_type in INPUTS]
            if approximate:
                sync = message_filters.ApproximateTimeSynchronizer(filters, queue_size, slop)
            else:
                sync = message_filters.TimeSynchronizer(filters, queue_size)
            sync.registerCallback(on_set)
            self._subscriptions = [f.sub for f in filters]
            self.implementation = 'message_filters'
        else:
            self._own_sync = StampSynchronizer(len(INPUTS), on_set, queue_size,
                                               slop if approximate else None)
            self._subscriptions = [
                node.create_subscription(msg_type, topic, partial(self._own_sync.add, index),
                                         qos)
                for index, (topic, msg_type) in enumerate(INPUTS)]
            self.implementation = 'wave_stereo_ros.pipeline.sync'

    def unpaired_messages(self) -> Optional[int]:
        """Messages that left the queues unpaired (None with message_filters, which hides it)."""
        if self._own_sync is None:
            return None
        return sum(self._own_sync.discarded)

    def destroy(self) -> None:
        """Drop the subscriptions, e.g. before re-creating them with other settings."""
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []
