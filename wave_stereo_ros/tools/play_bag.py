"""play_bag: publish a rosbag2 recording over DDS, as `ros2 bag play` does.

rosbag2 is not on PyPI, so this is how a PyPI install feeds recordings to a running
stereo_node. Messages go out as the bag's raw CDR with reliable QoS and their recorded
spacing (scaled by --rate), after the node has subscribed to the inputs. With --expect,
it then waits until that topic has answered every left image it played (matched by
stamp), so a script can tell that the node handled the whole recording. An MCAP recording
cut off mid-write is played up to the cut, which is reported.
"""

import argparse
import importlib
import sys
import threading
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from wave_stereo_ros.pipeline.bagio import (
    TRUNCATED_INPUT_STATUS,
    BagError,
    decode_recorded,
    image_topic,
    open_reader,
    read_messages,
    truncation,
)
from wave_stereo_ros.pipeline.sync import stamp_nanoseconds
from wave_stereo_ros.pipeline.typestore import DISPARITY_IMAGE
from wave_stereo_ros.ros.executor import BackgroundSpinner
from wave_stereo_ros.settings import TOPICS, absolute_topic

STEREO_INPUTS = (*(absolute_topic(name) for name in TOPICS.inputs),
                 *(f'{absolute_topic(name)}/compressed'
                   for name in (TOPICS.left_image, TOPICS.right_image)))
"""The node's inputs, raw or compressed: those the bag has are waited for."""
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def message_type(typename: str):
    """Import the rclpy class of 'pkg/msg/Name'."""
    package, _, name = typename.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {typename} is not installed here; source the '
                       'workspace that provides it, or leave its topic out with --topics'
                       ) from None


def _poll_until(ready, deadline: float, failure) -> None:
    """Poll `ready()` until it holds; past `deadline`, raise TimeoutError(failure())."""
    while not ready():
        if time.monotonic() > deadline:
            raise TimeoutError(failure())
        time.sleep(0.05)


class Player:
    """Publishes one bag's messages from an rclpy node and collects answers on a topic."""

    def __init__(self, node: Node, reader, topics, expect=None):
        self.node, self.reader = node, reader
        self.connections = [c for c in reader.connections if not topics or c.topic in topics]
        missing = set(topics or ()) - {c.topic for c in self.connections}
        if missing:
            raise BagError(f'{reader.path}: no topic {", ".join(sorted(missing))} in the bag')
        self.publishers = {c.topic: node.create_publisher(message_type(c.msgtype), c.topic,
                                                          RELIABLE)
                           for c in self.connections}
        self.answered = set()
        self.lock = threading.Lock()
        self.answers = None
        if expect:
            topic, typename = expect
            answer_type = message_type(typename)
            self.answers = node.create_subscription(answer_type, topic, self._record, RELIABLE)

    def _record(self, message):
        with self.lock:
            self.answered.add(stamp_nanoseconds(message))

    def wait_for_peers(self, topics, timeout_s: float) -> None:
        """Block until our input topics have subscribers and the answer topic a publisher.

        Only topics in `topics` that we publish are waited for. Without the answer wait,
        the first answers could go out before discovery matched our subscription, and
        would be reported missing.
        """
        waiting = [t for t in dict.fromkeys(topics) if t in self.publishers]
        deadline = time.monotonic() + timeout_s

        def lonely():
            return [t for t in waiting if self.publishers[t].get_subscription_count() == 0]

        _poll_until(lambda: not lonely(), deadline, lambda: (
            f'nobody subscribed to {", ".join(lonely())} within {timeout_s:g} s; is '
            'stereo_node running (and in the same ROS_DOMAIN_ID)?'))
        if self.answers is not None:
            _poll_until(lambda: self.answers.get_publisher_count() > 0, deadline, lambda: (
                f'nothing publishes {self.answers.topic_name} within {timeout_s:g} s; '
                'check the --expect topic name'))

    def play(self, rate: float, stamps_of: str) -> list:
        """Publish every message at its recorded spacing; return the stamps seen on `stamps_of`."""
        played, first_log, started = [], None, time.monotonic()
        for connection, log_time, raw in read_messages(self.reader, self.connections):
            first_log = log_time if first_log is None else first_log
            delay = (log_time - first_log) * 1e-9 / rate - (time.monotonic() - started)
            if delay > 0:
                time.sleep(delay)
            self.publishers[connection.topic].publish(bytes(raw))
            if connection.topic == stamps_of:
                message = decode_recorded(raw, connection.msgtype, connection.topic)
                played.append(stamp_nanoseconds(message))
        return played

    def unanswered(self, stamps) -> list:
        """Return the stamps in `stamps` that no answer has carried yet."""
        with self.lock:
            return [stamp for stamp in stamps if stamp not in self.answered]


def build_parser() -> argparse.ArgumentParser:
    """Describe the command line."""
    parser = argparse.ArgumentParser(
        prog='play_bag', description=__doc__.split('\n\n')[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument('bag', help='rosbag2 folder (sqlite3 or mcap)')
    parser.add_argument('--topics', nargs='+', help='play only these topics (default: all)')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--wait-subscribers', type=float, default=120.0, metavar='SECONDS',
                        help='how long to wait for subscribers on the stereo input topics '
                        '(and, with --expect, for its publisher)')
    parser.add_argument('--expect', metavar='TOPIC',
                        help='DisparityImage topic that must answer every played left image, '
                        f'e.g. {absolute_topic(TOPICS.disparity)}')
    parser.add_argument('--left-topic', default=None,
                        help='left image topic whose stamps --expect checks (default: '
                             f'{STEREO_INPUTS[0]}, or its /compressed one if only that is in '
                             'the bag)')
    parser.add_argument('--answer-timeout', type=float, default=300.0, metavar='SECONDS',
                        help='how long --expect waits for the last answer')
    return parser


def main(argv=None) -> int:
    """Play the bag; exit 1 with a one-line reason when it cannot, 2 if answers are missing.

    A bag cut off mid-write is played up to the cut and exits 3 (TRUNCATED_INPUT_STATUS)
    when nothing else went wrong.
    """
    args = build_parser().parse_args(remove_ros_args(sys.argv if argv is None else argv)[1:])
    if not args.rate > 0:
        print('play_bag: --rate must be > 0', file=sys.stderr)
        return 1
    rclpy.init()
    spinner = BackgroundSpinner(rclpy.get_default_context())
    node = spinner.add(Node('play_bag'))
    try:
        reader = open_reader(args.bag)
        cut = truncation(reader)
        if cut:
            print(f'play_bag: {args.bag} was cut off: {cut}; playing what it holds',
                  file=sys.stderr)
        try:
            player = Player(node, reader, args.topics,
                            (args.expect, DISPARITY_IMAGE) if args.expect
                            else None)
            left_topic = args.left_topic or image_topic(player.publishers, STEREO_INPUTS[0])
            player.wait_for_peers(STEREO_INPUTS + (left_topic,), args.wait_subscribers)
            started = time.monotonic()
            played = player.play(args.rate, left_topic)
        finally:
            reader.close()
        print(f'play_bag: published {len(played)} left images from {args.bag} in '
              f'{time.monotonic() - started:.1f} s')
        status = TRUNCATED_INPUT_STATUS if cut else 0
        if not args.expect:
            return status
        deadline = time.monotonic() + args.answer_timeout
        while player.unanswered(played) and time.monotonic() < deadline:
            time.sleep(0.1)
        missing = player.unanswered(played)
        print(f'play_bag: {args.expect} answered {len(played) - len(missing)} of '
              f'{len(played)} left images')
        return 2 if missing else status
    except (BagError, TimeoutError) as error:
        print(f'play_bag: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        spinner.stop()


if __name__ == "__main__":
    sys.exit(main())
