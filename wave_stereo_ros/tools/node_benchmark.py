"""Measure stereo_node's per-frame overhead outside the engine, next to the engine's own time.

python -m wave_stereo_ros.tools.node_benchmark --width 1280 --height 720 --device cpu

The node under test runs in a process of its own, started as stereo_node starts
(spin_stereo_node: the same process tuning and Fast DDS profile), with the real StereoEngine
(the --weights file, else the bundled default weights, else seeded random ones: the timings
do not depend on them). This process plays the camera, publishing one synthetic rectified
pair at a time over loopback DDS, and the consumers, subscribing raw to disparity, points2
and inference_info (and, with --all-outputs, depth, depth/camera_info, color and
confidence), as rviz or nav2 would from their own processes. Per frame it prints the node's
own stage times from StereoInferenceInfo and the end-to-end time seen by the consumer;
overhead = total − inference is what the node adds (decode, every output built, serialised
and published).

``--stand-in-ms MS`` replaces the network by a stand-in that takes a fixed MS per frame
(sleeping, as a GPU engine leaves the CPU free) and answers the pair's true disparity, to
measure the node itself. ``--stream-seconds S`` then also streams sets faster than the engine
(``--stream-factor`` times its rate, 1.25 by default, as a 40 Hz camera before a 33 Hz engine)
for S seconds and reports the node's output rate against the engine's own (1000/MS), and
the drops the node counted on /diagnostics: with inference and outputs in separate threads,
the node should keep up with the engine. Both phases also print the CPU time the node's
process and this one (camera and consumers) spent per timed frame and per answered set: on
a shared machine a wall-clock figure depends on what else the cores run, the CPU time
mostly on how fast the host lets them run, so the two together tell a slow node from a
slow host.
Numbers are printed, never asserted.
"""

import argparse
import functools
import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from stereo_msgs.msg import DisparityImage

from wave_stereo_ros.machine import cpu_name
from wave_stereo_ros.msg import StereoInferenceInfo
from wave_stereo_ros.pipeline.process_tuning import reuse_freed_memory
from wave_stereo_ros.pipeline.sync import stamp_nanoseconds
from wave_stereo_ros.pipeline.typestore import DISPARITY_IMAGE, deserialize
from wave_stereo_ros.settings import ENGINE, NODE_NAME, TOPICS, add_arguments, chosen

from ..ros.dds_profile import use_large_data_profile
from ..ros.executor import BackgroundSpinner
from ..ros.serialized_publish import serialized_publisher
from ..ros.stereo_node import DIAGNOSTICS_PERIOD_S, build_engine, spin_stereo_node

RELIABLE = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
NAMESPACE = '/benchmark'
MODULE = 'wave_stereo_ros.tools.node_benchmark'
NODE_START_TIMEOUT_S = 300.0
"""Loading torch and the weights, on a slow machine, can take a minute."""
FRAME_TIMEOUT_S = 600.0
NODE_EXIT_TIMEOUT_S = 20.0


class StandInEngine:
    """Takes a fixed time per frame and returns the benchmark pair's true disparity."""

    def __init__(self, milliseconds: float, **settings):
        # Imported here, before the node reports ready: the package loads torch, which took
        # 4 s when it was left to the first frame.
        from wave_stereo_ros.inference.result import StereoResult

        self._result_class = StereoResult
        self.seconds = milliseconds / 1e3
        self.device, self.precision = 'stand-in', 'fp32'
        self.iterations = settings['iterations']

    def configure(self, **settings):
        """Keep the iteration count to report; nothing else changes a stand-in."""
        self.iterations = settings.get('iterations', self.iterations)

    def infer(self, left, right, color_order='rgb'):
        """Answer the constant shift of the benchmark pair, taking the fixed time in all.

        Building the answer is part of that time, as a GPU engine's copy back to the host is
        part of its own.
        """
        started = time.perf_counter()
        height, width = left.shape[:2]
        disparity = np.full((height, width), float(SHIFT_PX), np.float32)
        confidence = np.ones((height, width), np.float32)
        time.sleep(max(0.0, self.seconds - (time.perf_counter() - started)))
        return self._result_class(
            disparity=disparity, confidence=confidence, network_size=(height, width),
            scale=1.0, iterations=self.iterations, pgcp_injections=0, device=self.device,
            precision=self.precision,
            timings_ms={'total': (time.perf_counter() - started) * 1e3})


SHIFT_PX = 32


def _inputs(width, height):
    """Return a textured pair shifted by 32 px and its infos: 0.1 m baseline, f = 0.8·width.

    As CDR, serialised once: a camera driver fills its messages in C++ and rcl publishes them
    without rclpy's conversion of every image (2.4 ms of CPU per set against 0.8 ms), CPU
    that a Python camera would take from the node under test on a small machine.
    """
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    right = np.roll(left, -SHIFT_PX, axis=1)
    images = []
    for array, frame in ((left, 'left'), (right, 'right')):
        msg = Image(height=height, width=width, encoding='rgb8', step=width * 3,
                    data=array.tobytes())
        msg.header.frame_id = frame
        images.append(msg)
    infos = []
    fx = 0.8 * width
    for tx, frame in ((0.0, 'left'), (-fx * 0.1, 'right')):
        info = CameraInfo(width=width, height=height)
        info.header.frame_id = frame
        info.p = [fx, 0.0, width / 2, tx, 0.0, fx, height / 2, 0.0, 0.0, 0.0, 1.0, 0.0]
        infos.append(info)
    return [bytearray(serialize_message(msg)) for msg in images + infos]


HEADER_STAMP = struct.Struct('<iI')
"""sec and nanosec of header.stamp, the first field, after CDR's 4-byte encapsulation header
(little-endian, as rclpy serialises on every platform this runs on)."""


def _publish_set(publish, frames, stamp_ns: int) -> None:
    """Stamp the set's CDR in place and hand each message to its ``publish`` function."""
    for send, cdr in zip(publish, frames):
        HEADER_STAMP.pack_into(cdr, 4, *divmod(stamp_ns, 10**9))
        send(cdr)


def _parse_arguments(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--width', type=int, default=1280)
    parser.add_argument('--height', type=int, default=720)
    add_arguments(parser, ENGINE)  # --weights among them (empty: bundled, else random)
    parser.add_argument('--frames', type=int, default=5, help='timed frames after 1 warm-up')
    parser.add_argument('--all-outputs', action='store_true',
                        help='also subscribe to depth, disparity/color and confidence')
    parser.add_argument('--stand-in-ms', type=float, default=None,
                        help='replace the network by a stand-in taking this long per frame')
    parser.add_argument('--stream-seconds', type=float, default=0.0,
                        help='also stream faster than the engine and report throughput')
    parser.add_argument('--stream-factor', type=float, default=1.25,
                        help='input rate of the stream as a multiple of the engine rate')
    parser.add_argument('--serve-node', action='store_true', help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def _serve(options) -> None:
    """Run the node under test, as ``stereo_node`` runs, with the benchmark's engine."""
    overrides = [Parameter(name, value=value) for name, value in chosen(options, ENGINE).items()]
    overrides.append(Parameter('reliable_qos', value=True))
    if options.stand_in_ms is not None:
        factory = functools.partial(StandInEngine, options.stand_in_ms)
    else:
        factory = functools.partial(build_engine, allow_random_weights=not options.weights)
    spin_stereo_node(factory, args=[], namespace=NAMESPACE, parameter_overrides=overrides)


def main(argv=None) -> int:
    """Run the benchmark and print per-frame and median timings in milliseconds."""
    argv = sys.argv[1:] if argv is None else list(argv)
    options = _parse_arguments(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))
    if options.serve_node:
        _serve(options)
        return 0
    # The camera's images are megabytes too: the whole stack uses the profile, as
    # docs/node.md advises (the node under test inherits it).
    use_large_data_profile()
    node_process = subprocess.Popen([sys.executable, '-m', MODULE, '--serve-node', *argv])
    # The camera and the consumers copy as many megabytes per frame as the node, on the same
    # cores: they keep their freed buffers too, so that page faults do not load the machine.
    reuse_freed_memory()
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = BackgroundSpinner(context)
    client = spinner.add(Node('benchmark_client', context=context, namespace=NAMESPACE))
    try:
        _measure(client, options, node_process)
    finally:
        node_process.send_signal(signal.SIGINT)
        try:
            node_process.wait(NODE_EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            node_process.kill()
            node_process.wait()
        spinner.stop()
    return 0


def _measure(client, options, node_process) -> None:
    """Publish the pairs as the camera, receive every output as the consumers, print."""
    publishers = [client.create_publisher(Image if 'image' in topic else CameraInfo, topic,
                                          RELIABLE)
                  for topic in TOPICS.inputs]
    publish = [serialized_publisher(publisher) for publisher in publishers]
    arrivals = {}
    infos = {}
    node_counters = {}
    done = threading.Condition()

    def on_disparity(raw):
        arrived = time.perf_counter()
        with done:
            arrivals[stamp_nanoseconds(deserialize(raw, DISPARITY_IMAGE))] = (
                arrived)

    def on_info(msg):
        with done:
            infos[stamp_nanoseconds(msg)] = msg
            done.notify_all()

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith(f'{NAMESPACE}/{NODE_NAME}:'):
                with done:
                    node_counters.update((value.key, value.value) for value in status.values)
                    node_counters['updates'] = node_counters.get('updates', 0) + 1
                    done.notify_all()

    # Raw subscriptions: the consumers only count what arrives, they do not decode it.
    subscriptions = [
        client.create_subscription(DisparityImage, TOPICS.disparity, on_disparity, RELIABLE,
                                   raw=True),
        client.create_subscription(PointCloud2, TOPICS.points, lambda raw: None, RELIABLE,
                                   raw=True),
        client.create_subscription(StereoInferenceInfo,
                                   f'{NODE_NAME}/{TOPICS.inference_info}', on_info, RELIABLE),
        client.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, RELIABLE)]
    if options.all_outputs:
        subscriptions += [client.create_subscription(Image, topic, lambda raw: None, RELIABLE,
                                                     raw=True)
                          for topic in (TOPICS.depth, TOPICS.disparity_color,
                                        TOPICS.confidence)]
        subscriptions.append(client.create_subscription(
            CameraInfo, TOPICS.depth_info, lambda raw: None, RELIABLE, raw=True))
    deadline = time.monotonic() + NODE_START_TIMEOUT_S
    while not (all(p.get_subscription_count() for p in publishers)
               and all(client.count_publishers(s.topic_name) for s in subscriptions)):
        if node_process.poll() is not None:
            raise SystemExit(f'the node under test exited ({node_process.returncode}) before '
                             'it was ready; its log is above')
        if time.monotonic() > deadline:
            raise SystemExit(f'the node under test was not ready in {NODE_START_TIMEOUT_S} s')
        time.sleep(0.05)
    frames = _inputs(options.width, options.height)

    rows = []
    for frame in range(options.frames + 1):
        if frame == 1:
            cpu_before = _cpu_seconds(node_process.pid)
        stamp_ns = time.time_ns()
        sent = time.perf_counter()
        _publish_set(publish, frames, stamp_ns)
        with done:
            if not done.wait_for(lambda: stamp_ns in infos and stamp_ns in arrivals,
                                 FRAME_TIMEOUT_S):
                raise SystemExit(f'frame {frame} never came back')
        info = infos[stamp_ns]
        if frame == 0:
            print(f'{options.width}x{options.height}, {options.backend} backend, engine on '
                  f'{info.device} ({info.precision}), {options.iterations} iterations, '
                  f'network scale {options.network_scale:g}, '
                  f'weights {options.weights or "bundled default (random if absent)"}; '
                  f'CPU {cpu_name()}')
            print('frame  decode  inference  cloud  total  overhead  end-to-end  e2e-inference')
        end_to_end = (arrivals[stamp_ns] - sent) * 1e3
        row = (info.decode_ms, info.inference_ms, info.point_cloud_ms, info.total_ms,
               info.total_ms - info.inference_ms, end_to_end, end_to_end - info.inference_ms)
        label = 'warm-up' if frame == 0 else str(frame)
        print(f'{label:>7}' + ''.join(f'{value:9.1f}' for value in row))
        if frame:
            rows.append(row)
    cpu_spent = _cpu_seconds(node_process.pid) - cpu_before
    median = np.median(np.asarray(rows), axis=0)
    print(' median' + ''.join(f'{value:9.1f}' for value in median))
    _print_cpu('timed frame', cpu_spent, options.frames)
    print(f'node overhead (total - inference): {median[4]:.1f} ms = '
          f'{100 * median[4] / median[1]:.1f} % of inference')
    if options.stream_seconds > 0:
        _stream(publish, frames, options, median, arrivals, node_counters, done,
                node_process.pid)


def _fresh_drop_count(node_counters, done) -> int:
    """Return the node's dropped_frames from a /diagnostics message sent after this call."""
    with done:
        seen = node_counters.get('updates', 0)
        # The first message after this call may have been under way before it: wait for two.
        if not done.wait_for(lambda: node_counters.get('updates', 0) >= seen + 2,
                             3 * DIAGNOSTICS_PERIOD_S + 1.0):
            raise SystemExit('the node under test published no /diagnostics')
        return int(node_counters['dropped_frames'])


def process_cpu_seconds(pid: int) -> float:
    """User plus system CPU seconds of process `pid`, all its threads, from /proc (Linux)."""
    with open(f'/proc/{pid}/stat') as stat:
        # The command name (field 2) may hold spaces; utime and stime follow it as 12th, 13th.
        fields = stat.read().rpartition(')')[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _cpu_seconds(node_pid: int) -> np.ndarray:
    """CPU seconds spent so far by the node under test and by this process."""
    return np.array([process_cpu_seconds(node_pid), process_cpu_seconds(os.getpid())])


def _print_cpu(what: str, spent: np.ndarray, count: int) -> None:
    node_ms, own_ms = spent * 1e3 / max(count, 1)
    print(f'CPU per {what}: node {node_ms:.1f} ms, camera and consumers {own_ms:.1f} ms')


def _stream(publish, frames, options, median, arrivals, node_counters, done,
            node_pid: int) -> None:
    """Send sets faster than the engine for a while; print the node's rate, drops and CPU."""
    engine_hz = 1e3 / median[1]
    period = 1.0 / (options.stream_factor * engine_hz)
    dropped_before = _fresh_drop_count(node_counters, done)
    cpu_before = _cpu_seconds(node_pid)
    sent, started = 0, time.perf_counter()
    with done:
        answered_before = len(arrivals)
    while time.perf_counter() - started < options.stream_seconds:
        _publish_set(publish, frames, time.time_ns())
        sent += 1
        time.sleep(max(0.0, started + sent * period - time.perf_counter()))
    time.sleep(2 * median[3] / 1e3)
    with done:
        answered = len(arrivals) - answered_before
    cpu_spent = _cpu_seconds(node_pid) - cpu_before
    dropped = _fresh_drop_count(node_counters, done) - dropped_before
    node_hz = answered / options.stream_seconds
    print(f'stream: {sent} sets at {1 / period:.1f} Hz for {options.stream_seconds:g} s; '
          f'the node answered {node_hz:.1f} Hz against the engine\'s {engine_hz:.1f} Hz '
          f'({100 * node_hz / engine_hz:.0f} %); dropped {dropped}')
    _print_cpu('answered set', cpu_spent, answered)


if __name__ == '__main__':
    sys.exit(main())
