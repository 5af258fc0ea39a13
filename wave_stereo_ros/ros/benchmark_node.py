"""Measure stereo_node's per-frame overhead outside the engine, next to the engine's own time.

python -m wave_stereo_ros.ros.benchmark_node --width 1280 --height 720 --device cpu

The node runs in-process with the real StereoEngine (the --weights file, else the bundled
default weights, else seeded random ones: the timings do not depend on them); a source
node publishes one synthetic rectified pair at a time over loopback DDS and a sink
subscribes to disparity, points2 and inference_info (and, with --all-outputs, colour and
confidence). Per frame it prints the
node's own stage times from StereoInferenceInfo and the end-to-end time seen by the sink;
overhead = total − inference is what the node adds (decode, cloud, serialisation, publish).
Numbers are printed, never asserted.
"""

import argparse
import functools
import os
import random
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from stereo_msgs.msg import DisparityImage

from wave_stereo_ros.msg import StereoInferenceInfo
from wave_stereo_ros.pipeline.sync import stamp_nanoseconds

from .stereo_node import StereoNode, build_engine

RELIABLE = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)


def _spin_in_thread(context, *nodes):
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    return executor


def _inputs(width, height, stamp):
    """Return a textured pair shifted by 32 px, 0.1 m baseline, f = 0.8·width."""
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    right = np.roll(left, -32, axis=1)
    images = []
    for array, frame in ((left, 'left'), (right, 'right')):
        msg = Image(height=height, width=width, encoding='rgb8', step=width * 3,
                    data=array.tobytes())
        msg.header.stamp, msg.header.frame_id = stamp, frame
        images.append(msg)
    infos = []
    fx = 0.8 * width
    for tx, frame in ((0.0, 'left'), (-fx * 0.1, 'right')):
        info = CameraInfo(width=width, height=height)
        info.header.stamp, info.header.frame_id = stamp, frame
        info.p = [fx, 0.0, width / 2, tx, 0.0, fx, height / 2, 0.0, 0.0, 0.0, 1.0, 0.0]
        infos.append(info)
    return images + infos


def main(argv=None):
    """Run the benchmark and print per-frame and median timings in milliseconds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=720)
    parser.add_argument('--device', default='auto')
    parser.add_argument('--precision', default='fp32')
    parser.add_argument('--iterations', type=int, default=8)
    parser.add_argument('--weights', default='',
                        help='checkpoint; default: the bundled weights (random if none)')
    parser.add_argument('--frames', type=int, default=5, help='timed frames after 1 warm-up')
    parser.add_argument('--all-outputs', action='store_true',
                        help='also subscribe to disparity/color and confidence')
    options = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))

    node_context, test_context = rclpy.Context(), rclpy.Context()
    rclpy.init(context=node_context)
    rclpy.init(context=test_context)
    overrides = [Parameter('weights', value=options.weights),
                 Parameter('device', value=options.device),
                 Parameter('precision', value=options.precision),
                 Parameter('iterations', value=options.iterations),
                 Parameter('reliable_qos', value=True)]
    node = StereoNode(functools.partial(build_engine, allow_random_weights=not options.weights),
                      context=node_context,
                      namespace='/benchmark', parameter_overrides=overrides)
    source = Node('benchmark_source', context=test_context, namespace='/benchmark')
    sink = Node('benchmark_sink', context=test_context, namespace='/benchmark')
    publishers = [source.create_publisher(Image if 'image' in topic else CameraInfo, topic,
                                          RELIABLE)
                  for topic in ('left/image_rect', 'right/image_rect', 'left/camera_info',
                                'right/camera_info')]
    arrivals = {}
    infos = {}
    done = threading.Condition()

    def on_disparity(msg):
        with done:
            arrivals[stamp_nanoseconds(msg)] = time.perf_counter()

    def on_info(msg):
        with done:
            infos[stamp_nanoseconds(msg)] = msg
            done.notify_all()

    sink.create_subscription(DisparityImage, 'disparity', on_disparity, RELIABLE)
    sink.create_subscription(PointCloud2, 'points2', lambda msg: None, RELIABLE)
    sink.create_subscription(StereoInferenceInfo, 'stereo_node/inference_info', on_info,
                             RELIABLE)
    if options.all_outputs:
        for topic in ('disparity/color', 'confidence'):
            sink.create_subscription(Image, topic, lambda msg: None, RELIABLE)
    executors = [_spin_in_thread(node_context, node), _spin_in_thread(test_context, source,
                                                                       sink)]
    while not (all(p.get_subscription_count() for p in publishers)
               and node._cloud_pub.get_subscription_count()
               and node._info_pub.get_subscription_count()):
        time.sleep(0.05)

    print(f'{options.width}x{options.height}, engine on {node._engine.device} '
          f'({node._engine.precision}), {options.iterations} iterations, '
          f'weights {options.weights or "bundled default (random if absent)"}')
    print('frame  decode  inference  cloud  total  overhead  end-to-end  e2e-inference')
    rows = []
    for frame in range(options.frames + 1):
        stamp_ns = time.time_ns()
        stamp = source.get_clock().now().to_msg()
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 10**9)
        messages = _inputs(options.width, options.height, stamp)
        sent = time.perf_counter()
        for publisher, msg in zip(publishers, messages):
            publisher.publish(msg)
        with done:
            if not done.wait_for(lambda: stamp_ns in infos and stamp_ns in arrivals, 600.0):
                raise SystemExit(f'frame {frame} never came back')
        info = infos[stamp_ns]
        end_to_end = (arrivals[stamp_ns] - sent) * 1e3
        row = (info.decode_ms, info.inference_ms, info.point_cloud_ms, info.total_ms,
               info.total_ms - info.inference_ms, end_to_end, end_to_end - info.inference_ms)
        label = 'warm-up' if frame == 0 else str(frame)
        print(f'{label:>7}' + ''.join(f'{value:9.1f}' for value in row))
        if frame:
            rows.append(row)
    median = np.median(np.asarray(rows), axis=0)
    print(' median' + ''.join(f'{value:9.1f}' for value in median))
    print(f'node overhead (total - inference): {median[4]:.1f} ms = '
          f'{100 * median[4] / median[1]:.1f} % of inference')
    for executor in executors:
        executor.shutdown()
    node.destroy_node()
    for context in (node_context, test_context):
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    main()
