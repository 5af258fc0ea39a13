"""The generated StereoInferenceInfo works over DDS and agrees with the rosbags definition."""

import json
import sys

from conftest import PACKAGE

TOPIC = '/wave_stereo_test/inference_info'
FIELDS = {
    'network_width': 736, 'network_height': 480, 'scale': 0.75, 'iterations': 8,
    'pgcp_injections': 3, 'device': 'cuda:0', 'precision': 'fp16', 'decode_ms': 1.5,
    'inference_ms': 42.25, 'point_cloud_ms': 3.5, 'total_ms': 47.25,
    'dropped_frames': 2**40 + 5,
}
FRAME_ID = 'left_camera_optical'

PUBLISHER = f"""
import rclpy
from wave_stereo_ros.msg import StereoInferenceInfo
rclpy.init()
node = rclpy.create_node('inference_info_publisher')
publisher = node.create_publisher(StereoInferenceInfo, {TOPIC!r}, 10)
message = StereoInferenceInfo(**{FIELDS!r})
message.header.frame_id = {FRAME_ID!r}
message.header.stamp.sec = 1234
node.create_timer(0.05, lambda: publisher.publish(message))
rclpy.spin(node)
"""

SUBSCRIBER = f"""
import json, sys
import rclpy
from wave_stereo_ros.msg import StereoInferenceInfo
rclpy.init()
node = rclpy.create_node('inference_info_subscriber')
received = []
node.create_subscription(StereoInferenceInfo, {TOPIC!r}, received.append, 10)
deadline = node.get_clock().now().nanoseconds + 60 * 10**9
while not received and node.get_clock().now().nanoseconds < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
if not received:
    sys.exit('no StereoInferenceInfo within 60 s')
message = received[0]
fields = {{name: getattr(message, name) for name in {sorted(FIELDS)!r}}}
fields['frame_id'] = message.header.frame_id
fields['sec'] = message.header.stamp.sec
print(json.dumps(fields))
"""


def rosbags_message(typestore, inference_info):
    """Build the rosbags twin of the message the DDS test publishes."""
    header_class = typestore.types['std_msgs/msg/Header']
    time_class = typestore.types['builtin_interfaces/msg/Time']
    header = header_class(stamp=time_class(sec=1234, nanosec=0), frame_id=FRAME_ID)
    return typestore.types[inference_info](header=header, **FIELDS)


def test_inference_info_travels_between_two_processes(spawn):
    subscriber = spawn([sys.executable, '-c', SUBSCRIBER], name='subscriber')
    spawn([sys.executable, '-c', PUBLISHER], name='publisher')
    assert subscriber.wait(timeout=90) == 0, subscriber.output()
    received = json.loads(subscriber.output().strip().splitlines()[-1])
    assert received == {**FIELDS, 'frame_id': FRAME_ID, 'sec': 1234}


def test_rosbags_and_rclpy_read_each_others_cdr(package_prefix):
    from rclpy.serialization import deserialize_message, serialize_message

    from wave_stereo_ros.msg import StereoInferenceInfo
    from wave_stereo_ros.pipeline import typestore

    # The node publishes rosbags-built CDR bytes as this message type, and bags hold them.
    built = rosbags_message(typestore.typestore(), typestore.INFERENCE_INFO)
    from_rosbags = deserialize_message(typestore.serialize(built), StereoInferenceInfo)
    assert {name: getattr(from_rosbags, name) for name in FIELDS} == FIELDS
    assert from_rosbags.header.frame_id == FRAME_ID
    # Padding bytes differ (Fast CDR leaves them unset), so compare the decoded fields.
    from_rclpy = typestore.deserialize(serialize_message(from_rosbags), typestore.INFERENCE_INFO)
    assert {name: getattr(from_rclpy, name) for name in FIELDS} == FIELDS
    assert (from_rclpy.header.frame_id, from_rclpy.header.stamp.sec) == (FRAME_ID, 1234)


def test_rosbags_type_hash_matches_the_generated_description(package_prefix):
    from wave_stereo_ros.pipeline.typestore import INFERENCE_INFO, typestore

    description = package_prefix / 'share' / PACKAGE / 'msg' / 'StereoInferenceInfo.json'
    hashes = {entry['type_name']: entry['hash_string']
              for entry in json.loads(description.read_text())['type_hashes']}
    assert typestore().hash_rihs01(INFERENCE_INFO) == hashes[INFERENCE_INFO]
