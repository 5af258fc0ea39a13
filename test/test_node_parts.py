"""The node's pure-Python parts: newest-set handoff, frame statistics, parameter table."""

import threading
import time

import pytest

from wave_stereo_ros.ros.frame_stats import FrameStats
from wave_stereo_ros.ros.latest_slot import LatestSlot
from wave_stereo_ros.ros.parameters import DEFAULTS, PARAMETERS, cross_check, engine_arguments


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
    stats.record_skip('left: unsupported encoding')
    clock.now += 3.0
    assert (stats.skipped, stats.last_error) == (1, 'left: unsupported encoding')
    assert stats.seconds_since_error() == pytest.approx(3.0)


def test_parameter_table_matches_the_issue_list():
    assert [spec.name for spec in PARAMETERS] == [
        'weights', 'device', 'precision', 'iterations', 'max_disparity', 'pgcp_every',
        'upsample_mode', 'approximate_sync', 'slop', 'queue_size', 'reliable_qos',
        'publish_point_cloud', 'point_cloud.use_color', 'point_cloud.min_depth',
        'point_cloud.max_depth', 'point_cloud.decimation', 'confidence_threshold']
    iterations = next(spec for spec in PARAMETERS if spec.name == 'iterations').descriptor()
    assert (iterations.integer_range[0].from_value, iterations.integer_range[0].to_value) == (
        1, 32)
    assert DEFAULTS['iterations'] == 8 and DEFAULTS['pgcp_every'] == 3


def test_cross_check_and_engine_arguments():
    assert cross_check(DEFAULTS) is None
    reason = cross_check({**DEFAULTS, 'point_cloud.min_depth': 5.0, 'point_cloud.max_depth': 5.0})
    assert 'min_depth (5.0) must be smaller than point_cloud.max_depth (5.0)' in reason
    assert engine_arguments(DEFAULTS) == {
        'weights': '', 'device': 'auto', 'precision': 'fp32', 'iterations': 8,
        'max_disparity': 192, 'pgcp_every': 3, 'upsample_mode': 'consistency_guided'}


class FakeMessageFilters:
    """Records how StereoInputs drives message_filters' documented Jazzy API."""

    def __init__(self):
        self.calls = []
        fake = self

        class Subscriber:
            def __init__(self, node, msg_type, topic, *, qos_profile):
                fake.calls.append(('Subscriber', topic, qos_profile.reliability,
                                   qos_profile.depth))
                self.sub = node.create_subscription(msg_type, topic, lambda msg: None,
                                                    qos_profile)

        class TimeSynchronizer:
            def __init__(self, filters, queue_size):
                fake.calls.append(('TimeSynchronizer', len(filters), queue_size))

            def registerCallback(self, callback):  # noqa: N802 (message_filters' name)
                fake.callback = callback

        class ApproximateTimeSynchronizer(TimeSynchronizer):
            def __init__(self, filters, queue_size, slop):
                fake.calls.append(('ApproximateTimeSynchronizer', len(filters), queue_size,
                                   slop))

        self.Subscriber = Subscriber
        self.TimeSynchronizer = TimeSynchronizer
        self.ApproximateTimeSynchronizer = ApproximateTimeSynchronizer


@pytest.mark.parametrize('approximate', [False, True])
def test_message_filters_is_used_with_its_jazzy_api_when_importable(monkeypatch, approximate):
    rclpy = pytest.importorskip('rclpy')
    from rclpy.qos import ReliabilityPolicy

    from wave_stereo_ros.ros import stereo_inputs

    fake = FakeMessageFilters()
    monkeypatch.setattr(stereo_inputs, 'message_filters', fake)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('inputs_probe', context=context)
    try:
        received = []
        inputs = stereo_inputs.StereoInputs(
            node, lambda *msgs: received.append(msgs), approximate=approximate, slop=0.02,
            queue_size=7, reliable=True)
        assert inputs.implementation == 'message_filters'
        assert inputs.unpaired_messages() is None
        assert fake.calls[:4] == [('Subscriber', topic, ReliabilityPolicy.RELIABLE, 7)
                                  for topic, _ in stereo_inputs.INPUTS]
        expected = (('ApproximateTimeSynchronizer', 4, 7, 0.02) if approximate
                    else ('TimeSynchronizer', 4, 7))
        assert fake.calls[4] == expected
        fake.callback('l', 'r', 'li', 'ri')
        assert received == [('l', 'r', 'li', 'ri')]
        assert len(list(node.subscriptions)) == 4
        inputs.destroy()
        assert not list(node.subscriptions)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
