#!/usr/bin/env python3
"""Long fuzz run of the real stereo_node process: crashes, stalls, memory, non-finite outputs.

    source .env.sh && python scripts/fuzz_node.py [--messages 20000] [--seed 0]

It starts the installed stereo_node (real engine, bundled weights, CPU) in a private DDS
domain and sends it a seeded stream of malformed messages (wave_stereo_ros.tools.fuzz_inputs)
with a valid set after every three malformed items, waiting for each valid set's answer.
Then it overloads the node with valid sets at twice the engine's own rate and measures
latency and drops. It prints one report and exits 1 if the node crashed or stalled, published
a non-finite field, grew by 50 MB or more, or slowed down under overload.
"""

import argparse
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

STALL_S = 2.0
RSS_LIMIT_MB = 50.0
LATENCY_RATIO_LIMIT = 1.2


def parse_args(argv=None):
    """Read the command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=20_000, help='malformed messages to send')
    parser.add_argument('--seed', type=int, default=0)
    # Small images keep bursts of ten within DDS's buffers, so that a late answer is the
    # node's fault, not a retransmission's.
    parser.add_argument('--height', type=int, default=48)
    parser.add_argument('--width', type=int, default=64)
    parser.add_argument('--iterations', type=int, default=4, help='the node\'s iterations')
    parser.add_argument('--overload-seconds', type=float, default=60.0)
    parser.add_argument('--threads', type=int, default=2, help='the node\'s torch threads')
    return parser.parse_args(argv)


def rss_mb(pid: int) -> float:
    """Resident memory of process `pid` in MB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f'no VmRSS for pid {pid}')


def start_node(args, log_path):
    """Start the installed stereo_node in its own process group, output to `log_path`."""
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix('wave_stereo_ros'))
    executable = prefix / 'lib' / 'wave_stereo_ros' / 'stereo_node'
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
    log = open(log_path, 'wb')
    return subprocess.Popen(
        [str(executable), '--ros-args', '-r', '__ns:=/fuzz', '-p', 'device:=cpu',
         '-p', f'iterations:={args.iterations}', '-p', 'reliable_qos:=true',
         '-p', 'max_disparity:=64'],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)


class Probe:
    """Publishes to the node's inputs and records its outputs with arrival times."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2
        from stereo_msgs.msg import DisparityImage

        from wave_stereo_ros.msg import StereoInferenceInfo
        from wave_stereo_ros.ros.stereo_inputs import INPUTS

        rclpy.init()
        self.node = rclpy.create_node('fuzz_probe', namespace='/fuzz')
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers = [self.node.create_publisher(msg_type, topic, reliable)
                           for topic, msg_type in INPUTS]
        self.lock = threading.Lock()
        self.answers = {}
        self.non_finite = []
        self.infos = []
        self.diagnostics = None
        self.node.create_subscription(DisparityImage, 'disparity', self._disparity, reliable)
        self.node.create_subscription(PointCloud2, 'points2', lambda msg: None, reliable)
        self.node.create_subscription(StereoInferenceInfo, 'stereo_node/inference_info',
                                      self._info, reliable)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostic, reliable)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.spinner = threading.Thread(target=self.executor.spin)
        self.spinner.start()

    def close(self):
        """Stop spinning and leave the DDS domain."""
        import rclpy

        self.executor.shutdown()
        self.spinner.join()
        self.node.destroy_node()
        rclpy.try_shutdown()

    def _disparity(self, msg):
        arrived = time.monotonic()
        fields = (msg.f, msg.t, msg.min_disparity, msg.max_disparity)
        with self.lock:
            self.answers[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = arrived
            if not all(math.isfinite(value) for value in fields):
                self.non_finite.append(fields)

    def _info(self, msg):
        with self.lock:
            self.infos.append(msg)

    def _diagnostic(self, msg):
        status = msg.status[0]
        if status.name.startswith('/fuzz/stereo_node'):
            with self.lock:
                self.diagnostics = {value.key: value.value for value in status.values}

    def publish(self, indexed_messages):
        """Publish (input index, message) pairs in order."""
        for index, msg in indexed_messages:
            self.publishers[index].publish(msg)

    def wait_answer(self, stamp, timeout):
        """Return when the disparity stamped `stamp` arrived (monotonic s), or None."""
        key = (stamp.sec, stamp.nanosec)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if key in self.answers:
                    return self.answers[key]
            time.sleep(0.002)
        return None


def percentile(values, q):
    """Return the q-th percentile, NaN for no values."""
    return float(np.percentile(values, q)) if values else float('nan')


def main(argv=None) -> int:
    """Run the fuzz and overload phases; exit status 1 on any failure."""
    args = parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(101, 200)))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from tqdm import tqdm

    from wave_stereo_ros.tools.fuzz_inputs import FuzzInputs

    log_path = Path(tempfile.mkdtemp(prefix='fuzz_node_')) / 'stereo_node.log'
    node = start_node(args, log_path)
    probe = Probe()
    report = {'stalls': 0, 'valid_sets': 0, 'malformed_messages': 0}
    try:
        deadline = time.monotonic() + 180
        while not all(p.get_subscription_count() for p in probe.publishers):
            if node.poll() is not None or time.monotonic() > deadline:
                print(log_path.read_text(), file=sys.stderr)
                raise SystemExit('stereo_node did not start')
            time.sleep(0.1)
        fuzz = FuzzInputs(args.seed, args.height, args.width)
        for _ in range(10):  # warm-up, and the engine's own time per frame
            item = fuzz.valid()
            probe.publish(item.messages)
            if probe.wait_answer(item.stamp, 60.0) is None:
                raise SystemExit('stereo_node does not answer valid sets')
        rss_start = rss_mb(node.pid)
        started = time.monotonic()
        recent = []
        with tqdm(total=args.messages, unit='msg', desc='fuzz') as progress:
            while report['malformed_messages'] < args.messages and node.poll() is None:
                item = fuzz.item()
                probe.publish(item.messages)
                recent = (recent + [item.kind])[-4:]
                if item.answered:
                    report['valid_sets'] += 1
                    if probe.wait_answer(item.stamp, STALL_S) is None:
                        report['stalls'] += 1
                        tqdm.write(f'stall: no answer within {STALL_S:g} s to the valid set '
                                   f'after {recent[:-1]}')
                else:
                    report['malformed_messages'] += len(item.messages)
                    progress.update(len(item.messages))
        report['fuzz_s'] = time.monotonic() - started
        report['crashed'] = node.poll() is not None
        if report['crashed']:
            raise SystemExit(f'stereo_node exited with {node.returncode}:\n{log_path.read_text()}')
        time.sleep(2.0)
        report['rss_start_mb'], report['rss_end_mb'] = rss_start, rss_mb(node.pid)
        with probe.lock:
            engine_ms = float(np.median([info.inference_ms for info in probe.infos[-50:]]))
            dropped_before = int(probe.diagnostics['dropped_frames'])
        period = engine_ms / 2e3  # twice the engine's rate
        sent = []
        started = time.monotonic()
        while time.monotonic() - started < args.overload_seconds:
            item = fuzz.valid()
            sent.append((time.monotonic(), item.stamp))
            probe.publish(item.messages)
            time.sleep(max(0.0, sent[-1][0] + period - time.monotonic()))
        time.sleep(3.0)
        with probe.lock:
            latencies = [probe.answers[(s.sec, s.nanosec)] - at for at, s in sent
                         if (s.sec, s.nanosec) in probe.answers]
            dropped = int(probe.diagnostics['dropped_frames']) - dropped_before
            diagnostics = dict(probe.diagnostics)
            non_finite = list(probe.non_finite)
        third = max(1, len(latencies) // 3)
        first, last = percentile(latencies[:third], 50), percentile(latencies[-third:], 50)
    finally:
        os.killpg(node.pid, signal.SIGINT)
        try:
            node.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(node.pid, signal.SIGKILL)
        probe.close()

    growth = report['rss_end_mb'] - report['rss_start_mb']
    ratio = last / first
    print(f'\nstereo_node fuzz run (seed {args.seed}, {args.height}x{args.width}, '
          f'{args.iterations} iterations, {args.threads} threads)')
    print(f'  malformed messages sent: {report["malformed_messages"]}, valid sets: '
          f'{report["valid_sets"]}, in {report["fuzz_s"]:.0f} s')
    print(f'  crashes: {int(report["crashed"])}, stalls (valid set unanswered after '
          f'{STALL_S:g} s): {report["stalls"]}, outputs with non-finite fields: {len(non_finite)}')
    print(f'  RSS: {report["rss_start_mb"]:.1f} MB after warm-up, {report["rss_end_mb"]:.1f} MB '
          f'after the fuzz run: growth {growth:+.1f} MB')
    print(f'  node counters: rejected_messages {diagnostics["rejected_messages"]}, '
          f'skipped_frames {diagnostics["skipped_frames"]}, callback_errors '
          f'{diagnostics["callback_errors"]}, ' + ', '.join(
              f'{key} {value}' for key, value in diagnostics.items()
              if key.startswith('skipped.')))
    print(f'  overload: {len(sent)} sets at {1 / period:.1f} Hz (engine {engine_ms:.0f} ms = '
          f'{1e3 / engine_ms:.1f} Hz) for {args.overload_seconds:g} s: answered {len(latencies)}, '
          f'dropped {dropped} (counted by the node)')
    print(f'  overload latency p50: first third {first * 1e3:.0f} ms, last third '
          f'{last * 1e3:.0f} ms (ratio {ratio:.2f}); p90 overall '
          f'{percentile(latencies, 90) * 1e3:.0f} ms')
    failed = (report['crashed'] or report['stalls'] or non_finite or growth >= RSS_LIMIT_MB
              or ratio > LATENCY_RATIO_LIMIT or diagnostics['callback_errors'] != '0')
    print('  result: ' + ('FAILED' if failed else 'passed'))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
