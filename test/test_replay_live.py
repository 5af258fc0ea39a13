"""The live path: a bag's raw messages published through rclpy to a running stereo_node.

This is what ``ros2 bag play`` does against the node. The node (own rclpy context, the same
deterministic engine as the offline tests, reliable QoS as bag playback needs) must answer
every pair, and its DisparityImage CDR must be byte-identical to what ``replay_bag`` writes
for the same bag — one message construction for both paths.
"""

import threading
import time

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy_harness import SpinningContext, wait_until
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage
from test_evaluate import ErrorPatternEngine
from test_replay import read_bag, write_input_bag

from wave_stereo_ros.offline.replay_bag import ReplayOptions, replay
from wave_stereo_ros.ros.stereo_node import StereoNode

FRAMES = 3
TIMEOUT = 30.0
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
INPUT_TYPES = {"/stereo/left/image_rect": Image, "/stereo/right/image_rect": Image,
               "/stereo/left/camera_info": CameraInfo, "/stereo/right/camera_info": CameraInfo}


@pytest.fixture
def contexts():
    node_side, test_side = SpinningContext(), SpinningContext()
    yield node_side, test_side
    test_side.close()
    node_side.close()


def test_bag_messages_played_to_the_node_come_back_as_replay_writes_them(tmp_path, contexts):
    node_side, test_side = contexts
    input_bag = write_input_bag(tmp_path / "in", FRAMES)
    replay(input_bag, tmp_path / "offline", ErrorPatternEngine(), ReplayOptions())
    offline = [raw for _, raw in read_bag(tmp_path / "offline")[0]["/stereo/disparity"]]

    node_side.add(StereoNode(lambda **arguments: ErrorPatternEngine(),
                             context=node_side.context, namespace="/stereo",
                             parameter_overrides=[Parameter("reliable_qos", value=True)]))
    player = test_side.add(Node("bag_player", context=test_side.context))
    publishers = {topic: player.create_publisher(cls, topic, RELIABLE)
                  for topic, cls in INPUT_TYPES.items()}
    received, lock = [], threading.Lock()

    def record(raw):
        with lock:
            received.append(raw)

    player.create_subscription(DisparityImage, "/stereo/disparity", record, RELIABLE, raw=True)
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in publishers.values())
               and player.count_publishers("/stereo/disparity") > 0,
               TIMEOUT, "the node to connect")

    messages, _ = read_bag(input_bag)
    timeline = sorted((log_time, topic, raw) for topic, items in messages.items()
                      if topic in publishers for log_time, raw in items)
    for log_time, topic, raw in timeline:
        publishers[topic].publish(raw)  # raw CDR bytes, as ros2 bag play sends them
        if topic == "/stereo/right/camera_info":
            time.sleep(0.3)  # a 10 Hz-ish pace that leaves the worker idle between pairs
    wait_until(lambda: len(received) >= FRAMES, TIMEOUT,
               f"{FRAMES} disparity images from the node")
    time.sleep(0.5)
    with lock:
        live = list(received)
    assert len(live) == FRAMES
    assert live == offline
