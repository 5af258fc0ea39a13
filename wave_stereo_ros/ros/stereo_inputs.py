"""Subscriptions to the four rectified-stereo inputs, synchronized by header stamp.

message_filters' synchronizers are used when the ROS install has them; otherwise our
StampSynchronizer, which has the same semantics and also counts messages that never found
partners. Either way every message first passes a StampGate (see wave_stereo_ros.pipeline.sync
for the eviction policy): a stamp that is invalid or too far in the future is refused before
it can crash or stall the synchronizer, and the synchronizer is rebuilt empty when the clock
has gone back behind what it holds, or when it raised (message_filters would keep its lock).

Images are taken raw and decoded by rosbags into views of the received bytes: rclpy's
conversion copies the pixels twice while holding the interpreter lock, which the output
threads then wait for (docs/performance.md has the time per image).
"""

from functools import partial
from typing import Callable, Optional

from builtin_interfaces.msg import Time as StampMessage
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from wave_stereo_ros.pipeline.errors import MESSAGE, InputError
from wave_stereo_ros.pipeline.sync import StampGate, StampSynchronizer
from wave_stereo_ros.pipeline.typestore import COMPRESSED_IMAGE, IMAGE, deserialize
from wave_stereo_ros.settings import TOPICS

from .callback_guard import CallbackGuard

try:
    import message_filters
except ImportError:  # not on PyPI: pip-only installs fall back to our synchronizer
    message_filters = None

INPUTS = tuple(zip(TOPICS.inputs, (Image, Image, CameraInfo, CameraInfo)))
"""(topic relative to the namespace, type) of the four inputs, in the synchronizer's order."""
RAW_TAKEN = {Image: IMAGE, CompressedImage: COMPRESSED_IMAGE}
"""Input types taken as CDR bytes, with the rosbags type each is decoded as."""


def subscribed_inputs(node: Node, transport: str):
    """(topic, type) of the four inputs; images over `transport`, as image_transport names them.

    The compressed topic is the *resolved* image topic plus "/compressed", so a remapping of
    left/image_rect moves its compressed stream with it.
    """
    if transport == 'raw':
        return INPUTS
    return tuple((f'{node.resolve_topic_name(topic)}/compressed', CompressedImage)
                 if msg_type is Image else (topic, msg_type) for topic, msg_type in INPUTS)


def image_from_cdr(raw: bytes, typename: str, topic: str):
    """Decode a raw-taken image; its pixels stay a view of `raw`.

    The stamp becomes a builtin_interfaces/Time, which message_filters' synchronizers take.
    """
    try:
        msg = deserialize(raw, typename)
    except Exception as error:  # rosbags raises several types on malformed CDR
        raise InputError(f'{topic}: the {len(raw)}-byte message does not decode as '
                         f'{typename} ({error}); check that the publisher uses that type',
                         MESSAGE) from None
    stamp = msg.header.stamp
    msg.header.stamp = StampMessage(sec=stamp.sec, nanosec=stamp.nanosec)
    return msg


def input_qos(reliable: bool, depth: int) -> QoSProfile:
    """SensorData QoS (best effort, volatile), or the same made reliable for bag playback.

    The history is as deep as the synchronizer's queue, so a burst that the synchronizer
    could still pair is not lost in the subscription first.
    """
    qos = QoSProfile(
        history=qos_profile_sensor_data.history, depth=depth,
        reliability=qos_profile_sensor_data.reliability,
        durability=qos_profile_sensor_data.durability)
    if reliable:
        qos.reliability = ReliabilityPolicy.RELIABLE
    return qos


class _MessageFiltersSync:
    """message_filters' synchronizer, fed from our own subscriptions through SimpleFilters."""

    implementation = 'message_filters'

    def __init__(self, on_set, queue_size: int, slop: Optional[float]):
        self._inputs = [message_filters.SimpleFilter() for _ in INPUTS]
        if slop is None:
            sync = message_filters.TimeSynchronizer(self._inputs, queue_size)
        else:
            sync = message_filters.ApproximateTimeSynchronizer(self._inputs, queue_size, slop)
        sync.registerCallback(on_set)

    def add(self, index: int, msg, stamp_ns: int) -> None:
        self._inputs[index].signalMessage(msg)

    def unpaired(self) -> Optional[int]:
        return None  # message_filters does not tell


class _OwnSync:
    """The fallback: wave_stereo_ros.pipeline.sync.StampSynchronizer."""

    implementation = 'wave_stereo_ros.pipeline.sync'

    def __init__(self, on_set, queue_size: int, slop: Optional[float]):
        self._sync = StampSynchronizer(len(INPUTS), on_set, queue_size, slop)

    def add(self, index: int, msg, stamp_ns: int) -> None:
        self._sync.add(index, msg, stamp_ns)

    def unpaired(self) -> Optional[int]:
        return sum(self._sync.unpaired())


class StereoInputs:
    """Call `on_set(left_image, right_image, left_info, right_info)` per synchronized set.

    `on_set` runs under the synchronizer's lock, so it must only hand the set on, and must
    not raise. `on_reject(error)` gets the InputError of every message the gate refuses.
    Subscription callbacks run through `guard`.
    """

    def __init__(self, node: Node, on_set: Callable[..., None],
                 on_reject: Callable[[InputError], None], guard: CallbackGuard, *,
                 approximate: bool, slop: float, queue_size: int, reliable: bool,
                 future_tolerance: float, transport: str = 'raw'):
        """Subscribe to the relative input topics of `node` with the chosen sync policy."""
        self._node = node
        self._on_reject = on_reject
        self._gate = StampGate(future_tolerance)
        sync_class = _OwnSync if message_filters is None else _MessageFiltersSync
        self._new_sync = partial(sync_class, on_set, queue_size, slop if approximate else None)
        self._sync = self._new_sync()
        self._unpaired_before_resets = 0
        self.resets = 0
        self.implementation = sync_class.implementation
        qos = input_qos(reliable, queue_size)
        self._subscriptions = [
            node.create_subscription(
                msg_type, topic,
                guard.wrap(f'{topic} subscription', partial(self._receive, index, topic,
                                                            RAW_TAKEN.get(msg_type))),
                qos, raw=msg_type in RAW_TAKEN)
            for index, (topic, msg_type) in enumerate(subscribed_inputs(node, transport))]

    def _receive(self, index: int, topic: str, raw_typename: Optional[str], msg) -> None:
        if raw_typename is not None:
            try:
                msg = image_from_cdr(msg, raw_typename, topic)
            except InputError as error:
                self._on_reject(error)
                return
        now_ns = self._node.get_clock().now().nanoseconds
        if self._gate.must_reset(now_ns):
            self._reset('the clock went back behind the stamps it held')
        try:
            stamp_ns = self._gate.admit(msg, topic, now_ns)
        except InputError as error:
            self._on_reject(error)
            return
        try:
            self._sync.add(index, msg, stamp_ns)
        except Exception:
            self._reset('it raised an error')
            raise

    def _reset(self, why: str) -> None:
        unpaired = self._sync.unpaired()
        self._unpaired_before_resets += unpaired or 0
        self._sync = self._new_sync()
        self.resets += 1
        self._node.get_logger().warning(
            f'synchronizer rebuilt empty because {why}; '
            f'{"its queued messages" if unpaired is None else f"{unpaired} queued messages"} '
            'were dropped')

    def unpaired_messages(self) -> Optional[int]:
        """Messages that left the queues unpaired (None with message_filters, which hides it)."""
        unpaired = self._sync.unpaired()
        return None if unpaired is None else unpaired + self._unpaired_before_resets

    def destroy(self) -> None:
        """Drop the subscriptions, e.g. before re-creating them with other settings."""
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []
