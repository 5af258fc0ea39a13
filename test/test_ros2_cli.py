"""stereo_node started as users of an apt ROS 2 install start it: `ros2 run` and `ros2 launch`.

These need the real ros2cli, ros2launch and launch_ros (not on PyPI; scripts/test.sh installs
them from ../shared/ros-src where that exists, and a ROS install has them). The node runs the
real engine with the bundled weights and answers a stereo set over DDS.
"""

import shutil
import subprocess
import time

import pytest
from helpers.rclpy_harness import SpinningContext, wait_until
from helpers.stereo_messages import stereo_set, synthetic_pair
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from stereo_msgs.msg import DisparityImage

from wave_stereo_ros.ros.stereo_inputs import INPUTS

ROS2 = shutil.which('ros2')
pytestmark = pytest.mark.skipif(ROS2 is None,
                                reason='ros2cli is not installed (a ROS install has it)')
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
START_S = 120.0


def wait_ready(child):
    deadline = time.monotonic() + START_S
    while 'ready: engine on ' not in child.output():
        assert child.process.poll() is None, child.output()
        assert time.monotonic() < deadline, child.output()
        time.sleep(0.2)


def ros2(*args, timeout=60.0):
    return subprocess.run([ROS2, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def spinner():
    spinner = SpinningContext()
    yield spinner
    spinner.close()


def answer_one_set(spinner, input_topics, disparity_topic):
    node = spinner.add(Node('cli_probe', context=spinner.context))
    publishers = [node.create_publisher(msg_type, topic, RELIABLE)
                  for topic, (_, msg_type) in zip(input_topics, INPUTS)]
    answers = []
    node.create_subscription(DisparityImage, disparity_topic, answers.append, RELIABLE)
    wait_until(lambda: all(p.get_subscription_count() for p in publishers), 60.0,
               'the node to subscribe to the inputs')
    left, right, _ = synthetic_pair(64, 96)
    stamp = node.get_clock().now().to_msg()
    for publisher, msg in zip(publishers, stereo_set(stamp, left, right)):
        publisher.publish(msg)
    answer = wait_until(lambda: answers, 60.0, f'an answer on {disparity_topic}')[0]
    assert answer.header.stamp == stamp
    assert (answer.image.height, answer.image.width) == (64, 96)


def test_ros2_run_starts_the_node_which_answers_and_validates_parameters(spawn, spinner):
    child = spawn([ROS2, 'run', 'wave_stereo_ros', 'stereo_node', '--ros-args',
                   '-r', '__ns:=/cli', '-p', 'device:=cpu', '-p', 'iterations:=1',
                   '-p', 'reliable_qos:=true'], name='ros2_run')
    wait_ready(child)
    answer_one_set(spinner, [f'/cli/{topic}' for topic, _ in INPUTS], '/cli/disparity')
    topics = ros2('topic', 'list', '--no-daemon', '--spin-time', '5').stdout.split()
    assert {'/cli/disparity', '/cli/points2', '/cli/stereo_node/inference_info'} <= set(topics)
    parameter = ('param', 'set', '--no-daemon', '--spin-time', '5', '/cli/stereo_node')
    refused = ros2(*parameter, 'iterations', '99')
    assert 'Setting parameter failed' in refused.stdout + refused.stderr, refused
    accepted = ros2(*parameter, 'iterations', '2')
    assert 'Set parameter successful' in accepted.stdout, accepted
    assert child.stop() == 0, child.output()
    assert 'Traceback' not in child.output(), child.output()


def test_ros2_launch_starts_the_node_in_its_namespace_with_remapped_inputs(spawn, spinner):
    remapped = ['/camera/left/image_rect', '/camera/right/image_rect',
                '/camera/left/camera_info', '/camera/right/camera_info']
    child = spawn([ROS2, 'launch', 'wave_stereo_ros', 'stereo.launch.py', 'namespace:=launched',
                   f'left_image:={remapped[0]}', f'right_image:={remapped[1]}',
                   f'left_camera_info:={remapped[2]}', f'right_camera_info:={remapped[3]}'],
                  name='ros2_launch')
    wait_ready(child)
    # The YAML default is SensorData QoS: a reliable publisher still reaches it.
    answer_one_set(spinner, remapped, '/launched/disparity')
    assert child.stop() == 0, child.output()
    assert 'Traceback' not in child.output(), child.output()
