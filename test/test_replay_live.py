"""The live path: a bag played over DDS (play_bag, as ``ros2 bag play``) to a running stereo_node.

The node (own rclpy context, the same deterministic engine as the offline tests, reliable QoS
as bag playback needs) must answer every pair, and its DisparityImage CDR must be
byte-identical to what ``replay_bag`` writes for the same bag — one message construction for
both paths. play_bag runs as its own process, found where ``ros2 run`` looks.
"""

import threading

import pytest
from builtin_interfaces.msg import Time
from helpers.bags import START_NS, read_bag, write_input_bag
from helpers.engines import ErrorPatternEngine
from helpers.rclpy_harness import SpinningContext, wait_until
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from stereo_msgs.msg import DisparityImage

from wave_stereo_ros.offline.replay_bag import ReplayOptions, replay
from wave_stereo_ros.pipeline.bagio import TRUNCATED_INPUT_STATUS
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


@pytest.mark.parametrize("compressed", [None, "png"])
def test_bag_played_to_the_node_comes_back_as_replay_writes_it(tmp_path, contexts, spawn,
                                                                ros_executable, compressed):
    node_side, test_side = contexts
    input_bag = write_input_bag(tmp_path / "in", FRAMES, compressed=compressed)
    replay(input_bag, tmp_path / "offline", ErrorPatternEngine(), ReplayOptions())
    offline = [raw for _, raw in read_bag(tmp_path / "offline")[0]["/stereo/disparity"]]

    transport = "compressed" if compressed else "raw"
    node_side.add(StereoNode(lambda **arguments: ErrorPatternEngine(),
                             context=node_side.context, namespace="/stereo",
                             parameter_overrides=[Parameter("reliable_qos", value=True),
                                                  Parameter("image_transport", value=transport)]))
    sink = test_side.add(Node("disparity_sink", context=test_side.context))
    received, lock = [], threading.Lock()

    def record(raw):
        with lock:
            received.append(raw)

    sink.create_subscription(DisparityImage, "/stereo/disparity", record, RELIABLE, raw=True)
    # A tenth of the recorded 10 Hz (a pair a second) leaves the node idle between pairs even on
    # a cold first frame, so none is dropped.
    player = spawn([ros_executable("play_bag"), input_bag, "--rate", "0.1",
                    "--expect", "/stereo/disparity", "--answer-timeout", str(TIMEOUT)])
    assert player.wait(3 * TIMEOUT) == 0, player.output()
    assert f"answered {FRAMES} of {FRAMES} left images" in player.output()
    wait_until(lambda: len(received) >= FRAMES, TIMEOUT,
               f"{FRAMES} disparity images at the sink")
    barrier = send_barrier(sink, input_bag, compressed)
    wait_until(lambda: len(received) > FRAMES, TIMEOUT, "the barrier's answer")
    with lock:
        live = list(received)
    # The node answers in order over one reliable writer: nothing but the barrier came after.
    assert live[:FRAMES] == offline and len(live) == FRAMES + 1
    assert deserialize_message(live[-1], DisparityImage).header.stamp == barrier


def send_barrier(node, input_bag, compressed):
    """Publish the bag's first pair again under a stamp of its own; return that stamp."""
    stamp = Time(sec=START_NS // 10**9 + 60)
    recorded, _ = read_bag(input_bag)
    publishers = []
    for topic, cls in INPUT_TYPES.items():
        if compressed and cls is Image:
            topic, cls = f"{topic}/compressed", CompressedImage
        message = deserialize_message(recorded[topic][0][1], cls)
        message.header.stamp = stamp
        publishers.append((node.create_publisher(cls, topic, RELIABLE), message))
    wait_until(lambda: all(publisher.get_subscription_count() for publisher, _ in publishers),
               TIMEOUT, "the node to match the barrier's publishers")
    for publisher, message in publishers:
        publisher.publish(message)
    return stamp


def test_play_bag_reports_a_missing_subscriber_and_a_missing_bag(tmp_path, spawn,
                                                                ros_executable):
    input_bag = write_input_bag(tmp_path / "in", 1)
    player = spawn([ros_executable("play_bag"), input_bag, "--wait-subscribers", "1"])
    assert player.wait(TIMEOUT) == 1
    assert "nobody subscribed to /stereo/left/image_rect" in player.output()
    player = spawn([ros_executable("play_bag"), tmp_path / "absent"])
    assert player.wait(TIMEOUT) == 1
    assert "no such bag" in player.output()


def test_play_bag_waits_for_the_expected_answer_topic_and_names_it(tmp_path, contexts, spawn,
                                                                   ros_executable):
    # Subscribers on every input but nobody publishing the --expect topic: play_bag must not
    # start playing into answers it could never receive.
    _, test_side = contexts
    listener = test_side.add(Node("input_listener", context=test_side.context))
    for topic, cls in INPUT_TYPES.items():
        listener.create_subscription(cls, topic, lambda message: None, RELIABLE)
    player = spawn([ros_executable("play_bag"), write_input_bag(tmp_path / "in", 1),
                    "--expect", "/stereo/nobody", "--wait-subscribers", "5"])
    assert player.wait(TIMEOUT) == 1
    assert "nothing publishes /stereo/nobody within 5 s" in player.output()
    assert "published" not in player.output()


def test_play_bag_plays_a_cut_off_recording_up_to_the_cut_and_exits_3(tmp_path, contexts, spawn,
                                                                       ros_executable):
    input_bag = write_input_bag(tmp_path / "in", 12)
    mcap = next(input_bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    recovered, _ = read_bag(input_bag)
    left = "/stereo/left/image_rect"
    assert 0 < len(recovered[left]) < 12
    _, test_side = contexts
    received = []
    listener = test_side.add(Node("input_listener", context=test_side.context))
    listener.create_subscription(Image, left, received.append, RELIABLE)
    player = spawn([ros_executable("play_bag"), input_bag, "--topics", left, "--rate", "100"])
    assert player.wait(TIMEOUT) == TRUNCATED_INPUT_STATUS
    assert "was cut off: in.mcap is cut off mid-write" in player.output()
    assert f"published {len(recovered[left])} left images" in player.output()
    wait_until(lambda: len(received) == len(recovered[left]), TIMEOUT)
    assert received == [deserialize_message(raw, Image) for _, raw in recovered[left]]
