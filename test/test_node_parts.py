"""The node's pure-Python parts: newest-set handoff, statistics, callback guard, parameters."""

import logging
import threading
import time

import pytest

from wave_stereo_ros.ros.callback_guard import CallbackGuard
from wave_stereo_ros.ros.frame_stats import FrameStats
from wave_stereo_ros.ros.latest_slot import LatestSlot
from wave_stereo_ros.ros.package_logging import forward_package_logs, stop_forwarding
from wave_stereo_ros.ros.parameters import (
    PARAMETER_DEFAULTS,
    PARAMETERS,
    cross_check,
    engine_arguments,
)


def test_slot_keeps_only_the_newest_item_and_counts_the_replaced_ones():
    slot = LatestSlot()
    for item in range(5):
        slot.put(item)
    assert slot.take(timeout=0.1) == 4
    assert slot.dropped == 4
    assert slot.take(timeout=0.05) is None
    slot.put('next')
    assert slot.take(timeout=0.1) == 'next'
    assert slot.dropped == 4


def test_slot_wakes_a_waiting_worker_on_put_and_on_close():
    slot = LatestSlot()
    taken = []
    worker = threading.Thread(target=lambda: taken.extend([slot.take(), slot.take()]))
    worker.start()
    time.sleep(0.05)
    slot.put('set')
    time.sleep(0.05)
    slot.close()
    worker.join(2.0)
    assert not worker.is_alive()
    assert taken == ['set', None]
    slot.put('late')
    assert slot.take(timeout=0.01) is None


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_stats_rate_percentiles_and_last_error():
    clock = FakeClock()
    stats = FrameStats(window=10, clock=clock)
    assert stats.rate_hz() == 0.0 and stats.latency_percentiles_ms() == {}
    for latency in range(1, 21):  # 20 frames at 4 Hz; the window keeps the last 10
        stats.record_frame(float(latency))
        clock.now += 0.25
    assert stats.processed == 20
    assert stats.rate_hz() == pytest.approx(4.0)
    percentiles = stats.latency_percentiles_ms()
    assert percentiles['p50'] == pytest.approx(15.5)
    assert percentiles['p99'] == pytest.approx(19.91)
    assert stats.seconds_since_error() is None
    stats.record_skip('encoding', 'left: unsupported encoding')
    clock.now += 3.0
    assert (stats.skipped, stats.last_error) == (1, 'left: unsupported encoding')
    assert stats.seconds_since_error() == pytest.approx(3.0)
    stats.record_rejection('stamp', 'left/image_rect: header.stamp.sec is -1')
    stats.record_skip('encoding', "right: unsupported encoding '32FC1'")
    assert (stats.skipped, stats.rejected) == (2, 1)
    assert stats.problems_by_kind() == {'encoding': 2, 'stamp': 1}
    assert stats.last_error == "right: unsupported encoding '32FC1'"
    assert stats.seconds_since_error() == pytest.approx(0.0)


def test_parameter_table_matches_the_issue_list():
    assert [spec.name for spec in PARAMETERS] == [
        'weights', 'device', 'precision', 'backend', 'backend_device', 'iterations',
        'max_disparity', 'pgcp_every', 'upsample_mode', 'network_scale', 'scale_upsampling',
        'engine_failures_before_rebuild', 'warmup_width', 'warmup_height', 'approximate_sync',
        'slop', 'queue_size',
        'future_stamp_tolerance', 'reliable_qos', 'image_transport',
        'publish_point_cloud', 'point_cloud.use_color', 'point_cloud.min_depth',
        'point_cloud.max_depth', 'point_cloud.decimation', 'depth.encoding',
        'confidence_threshold']
    iterations = next(spec for spec in PARAMETERS if spec.name == 'iterations').descriptor()
    assert (iterations.integer_range[0].from_value, iterations.integer_range[0].to_value) == (
        1, 32)
    scale = next(spec for spec in PARAMETERS if spec.name == 'network_scale').descriptor()
    assert (scale.floating_point_range[0].from_value, scale.floating_point_range[0].to_value) == (
        0.05, 1.0)
    backend = next(spec for spec in PARAMETERS if spec.name == 'backend').descriptor()
    assert backend.additional_constraints == 'one of: auto, torch, onnxruntime, openvino'
    assert PARAMETER_DEFAULTS['iterations'] == 8 and PARAMETER_DEFAULTS['pgcp_every'] == 3


def test_every_setting_is_one_parameter_with_its_default_help_and_limits():
    from wave_stereo_ros import settings

    names = [spec.name for spec in PARAMETERS]
    assert sorted(names) == sorted(settings.SETTINGS) and len(set(names)) == len(names)
    for spec in PARAMETERS:
        setting = settings.SETTINGS[spec.name]
        assert (spec.default, spec.description, spec.value_range, spec.choices) == (
            setting.default, setting.help, setting.limits, setting.choices), spec.name
    assert PARAMETER_DEFAULTS == settings.DEFAULTS


def test_cross_check_and_engine_arguments():
    assert cross_check(PARAMETER_DEFAULTS) is None
    reason = cross_check({**PARAMETER_DEFAULTS, 'point_cloud.min_depth': 5.0,
                          'point_cloud.max_depth': 5.0})
    assert 'min_depth (5.0) must be smaller than point_cloud.max_depth (5.0)' in reason
    assert cross_check({**PARAMETER_DEFAULTS, 'backend': 'tensorflow'}) == (
        "backend must be one of auto, torch, onnxruntime, openvino, got 'tensorflow'")
    assert engine_arguments(PARAMETER_DEFAULTS) == {
        'weights': '', 'device': 'auto', 'precision': 'auto', 'backend': 'auto',
        'backend_device': '', 'iterations': 8, 'max_disparity': 192, 'pgcp_every': 3,
        'upsample_mode': 'consistency_guided', 'network_scale': 1.0,
        'scale_upsampling': 'bilinear'}


def test_command_line_flags_come_from_the_same_table_with_its_ranges(capsys):
    import argparse

    from wave_stereo_ros import settings

    parser = argparse.ArgumentParser()
    settings.add_arguments(parser, settings.ENGINE + settings.SYNC + settings.OUTPUT)
    args = parser.parse_args(['--iterations', '4', '--network-scale', '0.5',
                              '--backend', 'openvino', '--max-depth', '20'])
    values = settings.chosen(args, settings.ENGINE + settings.OUTPUT)
    assert values == {**{name: PARAMETER_DEFAULTS[name] for name in values}, 'iterations': 4,
                      'network_scale': 0.5, 'backend': 'openvino', 'point_cloud.max_depth': 20.0}
    for argv, text in ((['--iterations', '99'], 'iterations must be in 1..32, got 99'),
                       (['--network-scale', 'half'], "expected float, got 'half'"),
                       (['--backend', 'tf'], 'backend must be one of auto, torch, onnxruntime')):
        with pytest.raises(SystemExit):
            parser.parse_args(argv)
        assert text in capsys.readouterr().err


class ListLogger:
    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(text)


def test_callback_guard_counts_per_kind_logs_each_kind_once_and_returns_the_fallback():
    logger = ListLogger()
    guard = CallbackGuard(logger)

    def callback(value):
        if value < 0:
            raise ValueError(f'negative {value}')
        if value == 0:
            raise ZeroDivisionError('zero')
        return value * 2

    guarded = guard.wrap('probe', callback, lambda error: f'fallback after {error}')
    assert guarded(4) == 8
    assert guard.total == 0 and guard.last_error == ''
    assert [guarded(-1), guarded(-2), guarded(0)] == [
        'fallback after negative -1', 'fallback after negative -2', 'fallback after zero']
    assert guard.total == 3
    assert guard.by_kind() == {'probe: ValueError': 2, 'probe: ZeroDivisionError': 1}
    assert guard.last_error == 'probe: ZeroDivisionError: zero'
    assert len(logger.lines) == 2  # one traceback per kind
    assert 'Traceback' in logger.lines[0] and 'negative -1' in logger.lines[0]
    assert 'ZeroDivisionError: zero' in logger.lines[1]
    assert guard.wrap('quiet', callback)(-3) is None  # the default fallback


def test_raw_taken_images_decode_as_views_with_a_synchronizer_ready_stamp():
    import numpy as np
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CompressedImage, Image

    from wave_stereo_ros.pipeline.errors import MESSAGE, InputError
    from wave_stereo_ros.pipeline.image_codec import decode_image
    from wave_stereo_ros.ros.stereo_inputs import RAW_TAKEN, image_from_cdr

    pixels = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    sent = Image(height=4, width=5, encoding='rgb8', step=15, data=pixels.tobytes())
    sent.header.stamp.sec, sent.header.stamp.nanosec = 12, 345
    sent.header.frame_id = 'left_optical'
    raw = serialize_message(sent)
    received = image_from_cdr(raw, RAW_TAKEN[Image], 'left/image_rect')
    # message_filters' TimeSynchronizer calls rclpy's Time.from_msg, which takes only this type.
    assert received.header.stamp == Time(sec=12, nanosec=345)
    assert received.header.frame_id == 'left_optical'
    assert np.shares_memory(received.data, np.frombuffer(raw, np.uint8))  # no copy
    np.testing.assert_array_equal(decode_image(received), pixels)

    compressed = CompressedImage(format='jpeg', data=b'\xff\xd8')
    assert image_from_cdr(serialize_message(compressed), RAW_TAKEN[CompressedImage],
                          'left/image_rect/compressed').format == 'jpeg'
    with pytest.raises(InputError, match=r'left/image_rect: the 20-byte message does not '
                                         r'decode as sensor_msgs/msg/Image') as error:
        image_from_cdr(raw[:20], RAW_TAKEN[Image], 'left/image_rect')
    assert error.value.kind == MESSAGE


@pytest.mark.parametrize('events', [True, False], ids=['events executor', 'fallback'])
def test_the_executor_runs_callbacks_idles_without_spinning_and_stops_at_shutdown(
        monkeypatch, events):
    """The events executor's own spin() holds a core at 100 % while idle (rclpy 7.1.6)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from wave_stereo_ros.ros import executor as executor_module

    if not events:
        monkeypatch.setattr(executor_module, 'EventsExecutor', None)
    elif executor_module.EventsExecutor is None:
        pytest.skip('this rclpy has no events executor')
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = executor_module.BackgroundSpinner(context)
    assert isinstance(spinner.executor, SingleThreadedExecutor) != events
    node = spinner.add(Node('executor_probe', context=context))
    ticks = []
    node.create_timer(0.05, lambda: ticks.append(time.monotonic()))
    try:
        time.sleep(0.3)
        busy_from, idle_from = time.process_time(), time.monotonic()
        time.sleep(1.0)
        busy = (time.process_time() - busy_from) / (time.monotonic() - idle_from)
    finally:
        spinner.stop(join_timeout_s=3.0)
    assert not spinner.thread.is_alive()  # the shutdown ended the loop
    assert not context.ok() and not list(node.timers)  # then the node was destroyed
    assert len(ticks) >= 15  # 20 Hz for 1.3 s
    assert busy < 0.5  # a busy-waiting spin would hold one core: 1.0


def test_the_executor_falls_back_where_stderr_is_no_file(monkeypatch):
    import io

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from wave_stereo_ros.ros.executor import create_executor

    monkeypatch.setattr('sys.stderr', io.StringIO())
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        assert isinstance(create_executor(context), SingleThreadedExecutor)
    finally:
        rclpy.try_shutdown(context=context)


class RecordingRosLogger:
    """Stands in for a node's rclpy logger: keeps (severity, message) pairs."""

    def __init__(self):
        self.lines = []

    def info(self, message):
        self.lines.append(('info', message))

    def warning(self, message):
        self.lines.append(('warning', message))

    def error(self, message):
        self.lines.append(('error', message))


def test_the_packages_python_logs_reach_the_ros_log_until_forwarding_stops():
    ros_logger = RecordingRosLogger()
    handler = forward_package_logs(ros_logger)
    engine_log = logging.getLogger('wave_stereo_ros.inference.engine')
    try:
        engine_log.info('backend auto: openvino on the CPU')
        engine_log.warning('running with seeded random weights')
        engine_log.error('export failed')
        logging.getLogger('elsewhere').warning('not ours')
    finally:
        stop_forwarding(handler)
    engine_log.info('after the node is gone')
    assert ros_logger.lines == [('info', 'backend auto: openvino on the CPU'),
                                ('warning', 'running with seeded random weights'),
                                ('error', 'export failed')]
