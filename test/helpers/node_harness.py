"""stereo_node with a stub engine in one rclpy context; a source and a sink node in another.

Every message between the test and the node crosses DDS between two participants. The node's
engine comes from ``helpers.engines.StubFactory`` unless a test passes its own factory.
"""

import contextlib
import threading
import time

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from stereo_msgs.msg import DisparityImage

from helpers.engines import StubFactory
from helpers.rclpy_harness import SpinningContext, wait_until
from helpers.stereo_messages import stereo_set
from wave_stereo_ros.msg import StereoInferenceInfo
from wave_stereo_ros.ros import stereo_inputs
from wave_stereo_ros.ros.stereo_node import StereoNode

TIMEOUT = 20.0
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


class Sink:
    """The subscriber node: records every output with its arrival time."""

    TOPICS = {
        'disparity': DisparityImage,
        'depth': Image,
        'depth/camera_info': CameraInfo,
        'points2': PointCloud2,
        'disparity/color': Image,
        'confidence': Image,
        'stereo_node/inference_info': StereoInferenceInfo,
        '/diagnostics': DiagnosticArray,
    }

    def __init__(self, spinner, namespace):
        self.node = spinner.add(Node('stereo_sink', context=spinner.context,
                                     namespace=namespace))
        self.received = {topic: [] for topic in self.TOPICS}
        self.lock = threading.Lock()
        self.subscriptions = {}
        for topic in self.TOPICS:
            self.subscribe(topic)

    def subscribe(self, topic):
        def record(msg, topic=topic):
            with self.lock:
                self.received[topic].append((time.time(), msg))

        self.subscriptions[topic] = self.node.create_subscription(
            self.TOPICS[topic], topic, record, RELIABLE)

    def unsubscribe(self, topic):
        self.node.destroy_subscription(self.subscriptions.pop(topic))

    def messages(self, topic):
        with self.lock:
            return [msg for _, msg in self.received[topic]]

    def stamps_after(self, topic, count):
        """Stamps of the messages on `topic` after the first `count`, in arrival order."""
        return [msg.header.stamp for msg in self.messages(topic)[count:]]

    def stamped(self, topic, stamp):
        for msg in self.messages(topic):
            if msg.header.stamp == stamp:
                return msg
        return None

    def wait_stamped(self, topic, stamp, timeout=TIMEOUT):
        return wait_until(lambda: self.stamped(topic, stamp), timeout, f'{topic} at {stamp}')

    def diagnostics(self, predicate=lambda status: True, since=None, timeout=TIMEOUT):
        """Key/value dict (plus 'level') of the first /diagnostics matching `predicate`.

        Only statuses stamped after `since` (seconds, default now) count.
        """
        since = time.time() if since is None else since

        def matching():
            for msg in self.messages('/diagnostics'):
                if msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 <= since:
                    continue
                status = msg.status[0]
                if not status.name.startswith(f'{self.node.get_namespace()}/stereo_node:'):
                    continue  # another harness's node
                values = {value.key: value.value for value in status.values}
                values['level'] = status.level
                if predicate(values):
                    return values
            return None

        return wait_until(matching, timeout, 'matching diagnostics')


class Source:
    """The publisher node: one publisher per input of the stereo node."""

    TOPICS = ('left/image_rect', 'right/image_rect', 'left/camera_info', 'right/camera_info')

    def __init__(self, spinner, namespace):
        self.node = spinner.add(Node('stereo_source', context=spinner.context,
                                     namespace=namespace))
        self.publishers = [
            self.node.create_publisher(Image if 'image' in topic else CameraInfo, topic,
                                       QoSProfile(depth=10,
                                                  reliability=ReliabilityPolicy.RELIABLE))
            for topic in self.TOPICS]
        self.sequence = 0

    def stamp(self):
        """Return a fresh wall-clock stamp, unique per call."""
        self.sequence += 1
        sec, nanosec = divmod(time.time_ns() + self.sequence, 10**9)
        return Time(sec=sec, nanosec=nanosec)

    def publish(self, messages):
        for publisher, msg in zip(self.publishers, messages):
            if msg is not None:
                publisher.publish(msg)


class Harness:
    """stereo_node with a stub engine in one context; source and sink in another.

    Each harness has its own namespace, so two of them never hear each other.
    """

    def __init__(self, engine_factory=None, namespace='/stub', **parameters):
        self.factory = engine_factory or StubFactory()
        self.node_side = SpinningContext()
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        self.node = self.node_side.add(StereoNode(
            self.factory, context=self.node_side.context, namespace=namespace,
            parameter_overrides=overrides))
        self.test_side = SpinningContext()
        self.source = Source(self.test_side, namespace)
        self.sink = Sink(self.test_side, namespace)
        self.parameters = AsyncParameterClient(self.sink.node, 'stereo_node')
        self.sent = []  # the stamp of every set send() published, in order
        self.wait_connected()

    def subscriptions_matched(self, topic):
        """Return how many subscriptions the node's publisher on `topic` has matched.

        It goes through rclpy's public Node.publishers, not the node's attributes.
        """
        name = self.node.resolve_topic_name(topic)
        return sum(publisher.get_subscription_count() for publisher in self.node.publishers
                   if publisher.topic_name == name)

    def wait_connected(self):
        wait_until(lambda: all(p.get_subscription_count() > 0 for p in self.source.publishers),
                   what='the node to subscribe to every input')
        wait_until(lambda: all(self.sink.node.count_publishers(topic) > 0
                               for topic in Sink.TOPICS), what='the node\'s publishers')
        wait_until(lambda: self.subscriptions_matched('disparity') > 0
                   and self.subscriptions_matched('points2') > 0,
                   what='the node to see the sink')
        assert self.parameters.wait_for_services(TIMEOUT)

    def send(self, left=None, right=None, messages=None):
        """Publish one set (the synthetic pair by default) and return its stamp."""
        stamp = self.source.stamp()
        if messages is None:
            messages = stereo_set(stamp, left, right)
        else:
            messages = messages(stamp)
        self.source.publish(messages)
        self.sent.append(stamp)
        return stamp

    def frame(self, timeout=TIMEOUT, **kwargs):
        """Send sets until one comes back (best-effort inputs may lose the first).

        It returns once the node has also counted every set of these that came back, which
        it does after the last of each set's outputs.
        """
        deadline = time.monotonic() + timeout
        processed = self.node.processed_frames
        first = len(self.sent)
        while time.monotonic() < deadline:
            stamp = self.send(**kwargs)
            try:
                disparity = self.sink.wait_stamped('disparity', stamp, timeout=1.0)
            except AssertionError:
                continue
            answered = sum(self.sink.stamped('disparity', sent) is not None
                           for sent in self.sent[first:])
            wait_until(lambda: self.node.processed_frames - processed >= answered,
                       what='the node to count the frame')
            return stamp, disparity
        raise AssertionError('no disparity came back')

    def barrier(self, topic='disparity', **kwargs):
        """Send valid sets until one is answered on `topic` too; return the stamps it sent.

        The node takes complete sets in arrival order, and each output topic is one reliable
        writer to the sink: once the barrier's answer is in, an answer to anything sent before
        it would be in too. A test that something gets no answer sends it, then a barrier, and
        checks with assert_only_barrier_answered instead of sleeping.
        """
        first = len(self.sent)
        stamp, _ = self.frame(**kwargs)  # all of the frame's outputs are published once counted
        self.sink.wait_stamped(topic, stamp)
        return self.sent[first:]

    def assert_only_barrier_answered(self, topic, count, barrier):
        """Assert that the messages on `topic` after the first `count` answer `barrier` alone.

        They must be stamped with sets of the barrier, in order, its last one included.
        """
        answered = self.sink.stamps_after(topic, count)
        assert answered and answered[-1] == barrier[-1], (topic, answered, barrier)
        assert [stamp for stamp in barrier if stamp in answered] == answered, (
            f'{topic} answered sets sent before the barrier: {answered} (barrier {barrier})')

    def set(self, **values):
        """Set parameters through the node's service; return the SetParametersResults."""
        future = self.parameters.set_parameters(
            [Parameter(name, value=value) for name, value in values.items()])
        wait_until(future.done, what='set_parameters')
        return future.result().results

    def set_ok(self, **values):
        results = self.set(**values)
        assert all(result.successful for result in results), [r.reason for r in results]

    def get(self, name):
        future = self.parameters.get_parameters([name])
        wait_until(future.done, what='get_parameters')
        return parameter_value_to_python(future.result().values[0])

    def close(self):
        self.test_side.close()
        self.node_side.close()


SYNCHRONIZERS = {'message_filters': 'message_filters', 'fallback': 'wave_stereo_ros.pipeline.sync'}


@contextlib.contextmanager
def synchronizer(name):
    """Make nodes created inside use the `name` synchronizer ('message_filters' or 'fallback')."""
    with pytest.MonkeyPatch.context() as patch:
        if name == 'fallback':
            patch.setattr(stereo_inputs, 'message_filters', None)
        elif stereo_inputs.message_filters is None:
            pytest.skip('message_filters is not installed (a ROS install has it)')
        yield SYNCHRONIZERS[name]
