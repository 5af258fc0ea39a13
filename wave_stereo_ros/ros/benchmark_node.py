"""Measure stereo_node's per-frame overhead outside the engine, next to the engine's own time.

python -m wave_stereo_ros.ros.benchmark_node --width 1280 --height 720 --device cpu

The node runs in-process with the real StereoEngine (the --weights file, else the bundled
default weights, else seeded random ones: the timings do not depend on them); a source
node publishes one synthetic rectified pair at a time over loopback DDS and a sink
subscribes to disparity, points2 and inference_info (and, with --all-outputs, colour and
confidence). Per frame it prints the
node's own stage times from StereoInferenceInfo and the end-to-end time seen by the sink;
overhead = total − inference is what the node adds (decode, cloud, serialisation, publish).

``--stand-in-ms MS`` replaces the network by a stand-in that takes a fixed MS per frame
(sleeping, as a GPU engine leaves the CPU free) and answers the pair's true disparity, to
measure the node itself. ``--stream-seconds S`` then also streams sets at twice the engine's
rate for S seconds and reports the node's output rate against the engine's own (1000/MS):
with inference and outputs in separate threads, the node should keep up with the engine.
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
from wave_stereo_ros.settings import ENGINE, add_arguments, chosen

from .stereo_node import StereoNode, build_engine

RELIABLE = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)


def _spin_in_thread(context, *nodes):
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    return executor, thread


class StandInEngine:
    """Takes a fixed time per frame and returns the benchmark pair's true disparity."""

    def __init__(self, milliseconds: float, **settings):
        self.seconds = milliseconds / 1e3
        self.device, self.precision = 'stand-in', 'fp32'
        self.iterations = settings['iterations']

    def configure(self, **settings):
        """Keep the iteration count to report; nothing else changes a stand-in."""
        self.iterations = settings.get('iterations', self.iterations)

    def infer(self, left, right, color_order='rgb'):
        """Wait the fixed time, then answer the constant shift of the benchmark pair."""
        from wave_stereo_ros.inference.result import StereoResult

        time.sleep(self.seconds)
        height, width = left.shape[:2]
        disparity = np.full((height, width), float(SHIFT_PX), np.float32)
        return StereoResult(
            disparity=disparity, confidence=np.ones((height, width), np.float32),
            network_size=(height, width), scale=1.0, iterations=self.iterations,
            pgcp_injections=0, device=self.device, precision=self.precision,
            timings_ms={'total': self.seconds * 1e3})


SHIFT_PX = 32


def _inputs(width, height, stamp):
    """Return a textured pair shifted by 32 px, 0.1 m baseline, f = 0.8·width."""
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    right = np.roll(left, -SHIFT_PX, axis=1)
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
    add_arguments(parser, ENGINE)
    parser.add_argument('--weights', default='',
                        help='checkpoint; default: the bundled weights (random if none)')
    parser.add_argument('--frames', type=int, default=5, help='timed frames after 1 warm-up')
    parser.add_argument('--all-outputs', action='store_true',
                        help='also subscribe to depth, disparity/color and confidence')
    parser.add_argument('--stand-in-ms', type=float, default=None,
                        help='replace the network by a stand-in taking this long per frame')
    parser.add_argument('--stream-seconds', type=float, default=0.0,
                        help='also stream at twice the engine rate and report throughput')
    options = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))

    node_context, test_context = rclpy.Context(), rclpy.Context()
    rclpy.init(context=node_context)
    rclpy.init(context=test_context)
    overrides = [Parameter(name, value=value) for name, value in chosen(options, ENGINE).items()]
    overrides += [Parameter('weights', value=options.weights),
                  Parameter('reliable_qos', value=True)]
    if options.stand_in_ms is not None:
        factory = functools.partial(StandInEngine, options.stand_in_ms)
    else:
        factory = functools.partial(build_engine, allow_random_weights=not options.weights)
    node = StereoNode(factory, context=node_context,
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
        for topic in ('depth', 'disparity/color', 'confidence'):
            sink.create_subscription(Image, topic, lambda msg: None, RELIABLE)
        sink.create_subscription(CameraInfo, 'depth/camera_info', lambda msg: None, RELIABLE)
    executors = [_spin_in_thread(node_context, node), _spin_in_thread(test_context, source,
                                                                       sink)]
    while not (all(p.get_subscription_count() for p in publishers)
               and node._cloud_pub.get_subscription_count()
               and node._info_pub.get_subscription_count()):
        time.sleep(0.05)

    print(f'{options.width}x{options.height}, {options.backend} engine on '
          f'{options.backend_device or node._engine.device} ({node._engine.precision}), '
          f'{options.iterations} iterations, network scale {options.network_scale:g}, '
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
    if options.stream_seconds > 0:
        engine_hz = 1e3 / median[1]
        period, sent, started = 0.5 / engine_hz, 0, time.perf_counter()
        with done:
            answered_before = len(arrivals)
        while time.perf_counter() - started < options.stream_seconds:
            stamp = source.get_clock().now().to_msg()
            for publisher, msg in zip(publishers, _inputs(options.width, options.height, stamp)):
                publisher.publish(msg)
            sent += 1
            time.sleep(max(0.0, started + sent * period - time.perf_counter()))
        time.sleep(2 * median[3] / 1e3)
        with done:
            answered = len(arrivals) - answered_before
        node_hz = answered / options.stream_seconds
        print(f'stream: {sent} sets at {1 / period:.1f} Hz for {options.stream_seconds:g} s; '
              f'the node answered {node_hz:.1f} Hz against the engine\'s {engine_hz:.1f} Hz '
              f'({100 * node_hz / engine_hz:.0f} %); dropped {node.dropped_frames}')
    for executor, thread in executors:
        executor.shutdown()
        thread.join()  # before the nodes it spins are destroyed
    node.destroy_node()
    for context in (node_context, test_context):
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    main()
