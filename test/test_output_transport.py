"""How outputs leave the node.

rcl's serialized publish, the Fast DDS large-data profile, and the output stage split over
two threads.
"""

import ctypes
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from helpers.rclpy_harness import SpinningContext, wait_until
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from wave_stereo_ros.inference.result import StereoResult
from wave_stereo_ros.pipeline import outputs
from wave_stereo_ros.pipeline.camera_model import StereoCamera
from wave_stereo_ros.pipeline.stereo_set import OutputSettings, emit_frame_outputs
from wave_stereo_ros.pipeline.typestore import message_class, serialize, serialized_view
from wave_stereo_ros.ros import dds_profile, serialized_publish

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def cloud_message(height, width, frame_id='left'):
    """Build a PointCloud2 in place, as the node does."""
    rng = np.random.default_rng(height + width)
    camera = StereoCamera(width=width, height=height, fx=100.0, fy=100.0, cx_left=width / 2,
                          cx_right=width / 2, cy=height / 2, baseline=0.1)
    disparity = rng.uniform(5.0, 50.0, (height, width)).astype(np.float32)
    planes = outputs.FramePlanes(disparity, outputs.DisparityRange(0.0, 64.0), camera,
                                 point_cloud=True,
                                 rgb=rng.integers(0, 255, (height, width, 3), dtype=np.uint8))
    planes.build()
    planes.build_cloud()
    return planes.cloud_message(outputs.header(5, 6, frame_id))


@pytest.fixture
def pair():
    """Yield a publisher and a raw subscriber's list in two contexts (two participants)."""
    sender, receiver = SpinningContext(), SpinningContext()
    publisher_node = sender.add(Node('cloud_sender', context=sender.context))
    subscriber_node = receiver.add(Node('cloud_receiver', context=receiver.context))
    received = []
    subscriber_node.create_subscription(PointCloud2, 'points2', received.append, RELIABLE,
                                        raw=True)
    publisher = publisher_node.create_publisher(PointCloud2, 'points2', RELIABLE)
    wait_until(lambda: publisher.get_subscription_count() > 0, what='the subscriber')
    yield publisher, received
    sender.close()
    receiver.close()


def test_rcl_publish_delivers_the_very_bytes_without_rclpys_copy(pair):
    publisher, received = pair
    rcl = serialized_publish._rcl()  # rclpy loaded librcl: the fast path is on
    # A CDLL (not a PyDLL) call releases the interpreter lock while rcl and DDS work.
    assert type(rcl) is ctypes.CDLL
    publish = serialized_publisher_of(publisher)
    clouds = [cloud_message(48, 64), cloud_message(3, 5, 'f' * 300)]
    for cloud in clouds:
        publish(serialized_view(cloud))  # a memoryview around the pixels
    publish(serialize(clouds[0]))  # and plain bytes
    wait_until(lambda: len(received) == 3, what='three clouds')
    assert received == [serialize(clouds[0]), serialize(clouds[1]), serialize(clouds[0])]


def serialized_publisher_of(publisher):
    publish = serialized_publish.serialized_publisher(publisher)
    assert publish.__qualname__.endswith('serialized_publisher.<locals>.publish')
    return publish


def test_without_rcl_it_falls_back_to_rclpys_publish(pair, monkeypatch):
    publisher, received = pair
    monkeypatch.setattr(serialized_publish, '_rcl', lambda: None)
    publish = serialized_publish.serialized_publisher(publisher)
    cloud = cloud_message(4, 6)
    publish(serialized_view(cloud))
    wait_until(lambda: received, what='the cloud')
    assert received == [serialize(cloud)]


def test_an_rcl_failure_raises_with_rcls_reason(pair, monkeypatch):
    publisher, _ = pair

    class FailingRcl:
        def rcl_publish_serialized_message(self, pointer, message, allocation):
            assert pointer == publisher.handle.pointer
            return 1  # RCL_RET_ERROR

        def error_string(self):
            reason = serialized_publish._ErrorString()
            reason.str = b'publisher is invalid'
            return reason

        reset_error = staticmethod(lambda: None)

    monkeypatch.setattr(serialized_publish, '_rcl', FailingRcl)
    publish = serialized_publish.serialized_publisher(publisher)
    with pytest.raises(RuntimeError, match=r'publishing on /points2 failed \(1\): '
                                           r'publisher is invalid'):
        publish(serialize(cloud_message(2, 2)))


def test_the_large_data_profile_is_used_unless_the_user_chose_one(monkeypatch):
    monkeypatch.delenv(dds_profile.PROFILE_VARIABLE, raising=False)
    monkeypatch.delenv('RMW_IMPLEMENTATION', raising=False)
    chosen = dds_profile.use_large_data_profile()
    assert chosen.endswith('config/fastdds_large_data.xml')
    assert '<segment_size>67108864</segment_size>' in open(chosen).read()
    monkeypatch.setenv(dds_profile.PROFILE_VARIABLE, '/etc/my_profile.xml')
    assert dds_profile.use_large_data_profile() == '/etc/my_profile.xml'
    monkeypatch.delenv(dds_profile.PROFILE_VARIABLE)
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    assert dds_profile.use_large_data_profile() is None
    assert dds_profile.PROFILE_VARIABLE not in os.environ


CLOUD_PUBLISHER = """
import time
from wave_stereo_ros.ros.dds_profile import use_large_data_profile
use_large_data_profile()
import numpy as np, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from wave_stereo_ros.inference.result import StereoResult
from wave_stereo_ros.pipeline import outputs
from wave_stereo_ros.pipeline.typestore import message_class, serialized_view
from wave_stereo_ros.ros.serialized_publish import serialized_publisher
rclpy.init()
node = rclpy.create_node('large_cloud_publisher')
publisher = node.create_publisher(PointCloud2, '/large_data_test/points2',
                                  QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
publish = serialized_publisher(publisher)
while publisher.get_subscription_count() == 0:
    time.sleep(0.05)
time.sleep(0.5)
for index in range(10):
    publish(serialized_view(message_class('sensor_msgs/msg/PointCloud2')(
        header=outputs.header(index, 0, 'left'), height=720, width=1280, fields=[],
        is_bigendian=False, point_step=16, row_step=16 * 1280,
        data=np.zeros(16 * 1280 * 720, np.uint8), is_dense=False)))
    time.sleep(0.2)
time.sleep(60)
"""


def test_a_15_mb_cloud_reaches_another_process_with_the_bundled_profile(spawn):
    """Without the profile Fast DDS sends it over UDP, stalls for seconds, and may hang."""
    receiver = SpinningContext()
    try:
        node = receiver.add(Node('large_cloud_receiver', context=receiver.context))
        received = []
        # CDR: a 4-byte encapsulation header, then the header's stamp.sec.
        node.create_subscription(
            PointCloud2, '/large_data_test/points2',
            lambda raw: received.append((len(raw), int.from_bytes(raw[4:8], sys.byteorder))),
            RELIABLE, raw=True)
        spawn([sys.executable, '-c', CLOUD_PUBLISHER], name='cloud_publisher',
              env={dds_profile.PROFILE_VARIABLE: None})
        wait_until(lambda: len(received) == 10, timeout=60.0, what='10 clouds of 15 MB')
        assert [index for _, index in received] == list(range(10))
        empty = message_class('sensor_msgs/msg/PointCloud2')(
            header=outputs.header(0, 0, 'left'), height=720, width=1280, fields=[],
            is_bigendian=False, point_step=16, row_step=16 * 1280, data=np.zeros(0, np.uint8),
            is_dense=False)
        assert {size for size, _ in received} == {len(serialize(empty)) + 16 * 1280 * 720}
    finally:
        receiver.close()


def frame_inputs():
    height, width = 24, 32
    rng = np.random.default_rng(1)
    camera = StereoCamera(width=width, height=height, fx=30.0, fy=30.0, cx_left=16.0,
                          cx_right=15.0, cy=12.0, baseline=0.2)
    disparity = rng.uniform(0.5, 40.0, (height, width)).astype(np.float32)
    disparity[0, :4] = np.nan
    result = StereoResult(
        disparity=disparity, confidence=rng.uniform(0, 1, (height, width)).astype(np.float32),
        network_size=(height, width), scale=1.0, iterations=8, pgcp_injections=1,
        device='cpu', precision='fp32', timings_ms={'total': 10.0})
    info = message_class('sensor_msgs/msg/CameraInfo')(
        header=outputs.header(0, 0, 'left'), height=height, width=width,
        distortion_model='plumb_bob', d=np.zeros(5), k=np.zeros(9), r=np.eye(3).reshape(-1),
        p=np.zeros(12), binning_x=0, binning_y=0,
        roi=message_class('sensor_msgs/msg/RegionOfInterest')(
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    return result, rgb, info, camera


def emitted(pool):
    """(name, CDR bytes, thread name) of every message one frame emits, in order."""
    result, rgb, info, camera = frame_inputs()
    settings = OutputSettings(max_disparity=64.0, depth=True, color=True, confidence=True)
    messages = []
    lock = threading.Lock()

    def emit(name, message):
        with lock:
            messages.append((name, serialize(message), threading.current_thread().name))

    emit_frame_outputs(emit, outputs.header(3, 4, 'left'), result, rgb, info, camera,
                       settings, started=0.0, decode_ms=1.0, dropped_frames=0, pool=pool)
    return messages


def test_the_two_thread_output_stage_emits_what_the_sequential_one_does():
    sequential = emitted(None)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix='geometry') as pool:
        parallel = emitted(pool)
    names = ['disparity', 'depth', 'depth/camera_info', 'points2', 'disparity/color',
             'confidence', 'inference_info']
    assert [name for name, _, _ in sequential] == names
    order = [name for name, _, _ in parallel]
    assert order.index('disparity') < order.index('points2') and order[-1] == 'inference_info'
    assert sorted(name for name, _, _ in parallel) == sorted(names)
    # inference_info reports times, so only its size can be compared.
    assert {name: data for name, data, _ in parallel[:-1]} == {
        name: data for name, data, _ in sequential[:-1]}
    assert len(parallel[-1][1]) == len(sequential[-1][1])
    threads = {name: thread for name, _, thread in parallel}
    assert {name for name, thread in threads.items() if thread.startswith('geometry')} == {
        'points2'}


def test_asynchronous_publication_is_used_unless_the_user_chose_a_mode(monkeypatch):
    variable = dds_profile.PUBLICATION_MODE_VARIABLE
    monkeypatch.delenv(variable, raising=False)
    monkeypatch.delenv('RMW_IMPLEMENTATION', raising=False)
    assert dds_profile.use_asynchronous_publication() == 'ASYNCHRONOUS'
    assert os.environ[variable] == 'ASYNCHRONOUS'
    monkeypatch.setenv(variable, 'SYNCHRONOUS')
    assert dds_profile.use_asynchronous_publication() == 'SYNCHRONOUS'
    monkeypatch.delenv(variable)
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    assert dds_profile.use_asynchronous_publication() is None
    assert variable not in os.environ
