"""stereo_node against hostile input streams, with both synchronizers, over real DDS.

Stamps that ROS time cannot hold, bursts of unpaired future, past and duplicate stamps, a clock
that goes back under use_sim_time, callbacks that raise, and a seeded fuzz stream of a few
thousand malformed messages: the node must never end, stall or publish a non-finite field, and
must answer every valid set that follows. An engine that keeps failing is rebuilt.
"""

import math
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from helpers.engines import StubFactory
from helpers.node_harness import SYNCHRONIZERS, Harness, synchronizer
from helpers.rclpy_harness import wait_until
from helpers.stereo_messages import camera_info, cloud_array, disparity_array, stereo_set
from rcl_interfaces.msg import Log
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from wave_stereo_ros.ros import stereo_node
from wave_stereo_ros.ros.stereo_inputs import INPUTS
from wave_stereo_ros.tools.fuzz_inputs import FuzzInputs

SEC = 1_000_000_000
ANSWER_S = 2.0  # "the next valid set is answered within a second or two"
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module', params=sorted(SYNCHRONIZERS))
def harness(request):
    with synchronizer(request.param):
        harness = Harness(namespace=f'/robust_{request.param}', reliable_qos=True,
                          max_disparity=16)
        yield harness
        harness.close()


def at(nanoseconds):
    sec, nanosec = divmod(nanoseconds, SEC)
    return Time(sec=sec, nanosec=nanosec)


def publish(harness, indexed_messages):
    for index, msg in indexed_messages:
        harness.source.publishers[index].publish(msg)


def answered_within(harness, stamp, timeout=ANSWER_S):
    return harness.sink.wait_stamped('disparity', stamp, timeout=timeout)


def diagnostics_after(harness, predicate):
    return harness.sink.diagnostics(predicate, since=time.time())


def counts(harness, *keys):
    """Return the node's counters `keys` as /diagnostics publishes them from now on."""
    status = diagnostics_after(harness, lambda values: True)
    return tuple(int(status[key]) for key in keys)


@pytest.mark.parametrize('index', range(4))
@pytest.mark.parametrize('bad_stamp', [Time(sec=-1, nanosec=0), Time(sec=5, nanosec=SEC)],
                         ids=['negative sec', 'nanosec 1e9'])
def test_a_stamp_ros_time_cannot_hold_is_rejected_on_any_input(harness, index, bad_stamp):
    rejected, callback_errors = counts(harness, 'rejected_messages', 'callback_errors')
    messages = stereo_set(harness.source.stamp())
    messages[index].header.stamp = bad_stamp
    publish(harness, enumerate(messages))
    status = diagnostics_after(harness, lambda v: int(v['rejected_messages']) > rejected)
    assert int(status['rejected_messages']) == rejected + 1
    assert status['last_error'].startswith(f'{INPUTS[index][0]}: header.stamp.')
    assert int(status['skipped.stamp']) >= 1
    assert int(status['callback_errors']) == callback_errors
    stamp = harness.source.stamp()
    publish(harness, enumerate(stereo_set(stamp)))
    answered_within(harness, stamp)


@pytest.mark.parametrize('index', range(4))
@pytest.mark.parametrize('ahead_s', [15, 86_400])
def test_a_burst_of_lone_future_stamps_does_not_stall_pairing(harness, index, ahead_s):
    queue_size = harness.get('queue_size')
    burst_at, now_ns = time.time(), time.time_ns()
    for offset in range(2 * queue_size):
        future = stereo_set(at(now_ns + ahead_s * SEC + offset))
        harness.source.publishers[index].publish(future[index])
    stamp = harness.source.stamp()
    publish(harness, enumerate(stereo_set(stamp)))
    answered_within(harness, stamp)  # the very next set
    harness.sink.diagnostics(lambda v: 'ahead of this node\'s clock' in v['last_error'],
                             since=burst_at)


@pytest.mark.parametrize('kind', ['near future', 'past', 'duplicate'])
def test_other_unpaired_bursts_delay_pairing_by_at_most_the_tolerance(harness, kind):
    now_ns = time.time_ns()
    offsets = {'near future': 500_000_000, 'past': -3600 * SEC, 'duplicate': 0}[kind]
    queue_size = harness.get('queue_size')
    for index in range(4):
        for offset in range(queue_size + 2):
            stamp = at(now_ns + offsets + (0 if kind == 'duplicate' else offset))
            harness.source.publishers[index].publish(stereo_set(stamp)[index])
            if index == 3 and offset == 0:
                break  # leave the duplicate-stamped sets incomplete
    deadline = time.monotonic() + ANSWER_S
    while True:  # valid sets at 20 Hz until one is answered
        stamp = harness.source.stamp()
        publish(harness, enumerate(stereo_set(stamp)))
        try:
            answered_within(harness, stamp, timeout=0.05)
            break
        except AssertionError:
            assert time.monotonic() < deadline, f'no valid set answered {ANSWER_S} s after {kind}'


def test_the_clock_going_back_under_sim_time_empties_the_synchronizer():
    with synchronizer('fallback' if np.random.default_rng().integers(2) else 'message_filters'):
        harness = Harness(namespace='/sim_time', reliable_qos=True, max_disparity=16,
                          use_sim_time=True)
    try:
        clock = harness.source.node.create_publisher(Clock, '/clock', 10)

        def set_clock(nanoseconds):
            deadline = time.monotonic() + 10.0
            while harness.node.get_clock().now().nanoseconds != nanoseconds:
                assert time.monotonic() < deadline, 'the node never took the /clock time'
                clock.publish(Clock(clock=at(nanoseconds)))
                time.sleep(0.02)

        late = 2_000_000 * SEC
        set_clock(late)
        publish(harness, enumerate(stereo_set(at(late))))
        answered_within(harness, at(late))
        for offset in range(1, 12):  # lone left images fill the queue, admitted at `late`
            harness.source.publishers[0].publish(stereo_set(at(late + offset))[0])
        time.sleep(0.3)
        early = late - 100 * SEC  # the simulation restarted, or the bag looped
        set_clock(early)
        publish(harness, enumerate(stereo_set(at(early))))
        answered_within(harness, at(early))
        # (/diagnostics is stamped with sim time here and its timer runs on the sim clock,
        # which the test holds still, so read the node's counters directly)
        assert harness.node._inputs.resets == 1
        assert harness.node._guard.total == 0
    finally:
        harness.close()


def test_callbacks_that_raise_are_counted_and_the_node_keeps_running(harness, monkeypatch):
    errors_before, = counts(harness, 'callback_errors')
    slot = harness.node._slot  # no public way to make the synchronizer's hand-off fail
    original_put = slot.put
    calls = []

    def put_failing_once(item):
        calls.append(item)
        if len(calls) == 1:
            raise RuntimeError('injected hand-off failure')
        original_put(item)

    monkeypatch.setattr(slot, 'put', put_failing_once)
    first = harness.source.stamp()
    publish(harness, enumerate(stereo_set(first)))
    status = diagnostics_after(harness, lambda v: int(v['callback_errors']) > errors_before)
    assert 'synchronizer hand-off: RuntimeError: injected hand-off failure' in (
        status['last_callback_error'])
    stamp = harness.source.stamp()  # the synchronizer's lock was released: it still pairs
    publish(harness, enumerate(stereo_set(stamp)))
    answered_within(harness, stamp)
    assert harness.sink.stamped('disparity', first) is None

    def broken_cross_check(settings):
        raise KeyError('injected')

    monkeypatch.setattr(stereo_node, 'cross_check', broken_cross_check)
    result, = harness.set(iterations=5)
    assert not result.successful and 'internal error (KeyError' in result.reason
    monkeypatch.undo()
    harness.set_ok(iterations=4)
    status = diagnostics_after(harness, lambda v: int(v['callback_errors']) >= errors_before + 2)
    assert int(status['callback_errors']) == errors_before + 2


def test_a_flood_of_rejected_sets_logs_one_line_per_kind(harness):
    lines = []
    rosout = harness.sink.node.create_subscription(Log, '/rosout', lines.append, RELIABLE)
    try:
        time.sleep(stereo_node.ERROR_LOG_PERIOD_S)  # earlier tests' reports have aged out
        by_kind = {key[len('skipped.'):]: int(value) for key, value
                   in diagnostics_after(harness, lambda values: True).items()
                   if key.startswith('skipped.')}
        started = time.monotonic()
        for width in range(20, 120):  # 100 distinct texts of one kind
            stamp = harness.source.stamp()
            messages = stereo_set(stamp)
            messages[2] = camera_info(stamp, width=width)
            messages[3] = camera_info(stamp, width=width, right=True)
            publish(harness, enumerate(messages))
            time.sleep(0.005)  # ~150 sets/s: a flood the worker and DDS queues keep up with
        for value in np.linspace(1.0, 2.0, 50):  # and 50 of another
            stamp = harness.source.stamp()
            messages = stereo_set(stamp)
            messages[2].k = [math.nan * value] + list(messages[2].k[1:])
            publish(harness, enumerate(messages))
            time.sleep(0.005)
        flood_s = time.monotonic() - started
        def grew(kind, least):
            return lambda v: int(v.get(f'skipped.{kind}', 0)) - by_kind.get(kind, 0) >= least

        # Sets may also be dropped by the worker or lost by KEEP_LAST DDS queues in a flood.
        harness.sink.diagnostics(grew('image_size', 60))
        harness.sink.diagnostics(grew('calibration', 30))
        # A barrier: a set with a problem of a third kind, logged at once. The node has one
        # reliable /rosout writer, so once its line is in, every line logged before it is too.
        barrier = stereo_set(harness.source.stamp())
        for msg in barrier[:2]:
            msg.encoding = 'yuv422'
        publish(harness, enumerate(barrier))
        wait_until(lambda: any('unsupported encoding' in line.msg for line in list(lines)),
                   what='the barrier\'s line on /rosout')
        ours = [line.msg for line in list(lines)
                if line.name.endswith('stereo_node') and 'skipping frame' in line.msg
                and 'unsupported encoding' not in line.msg]
        periods = math.ceil(flood_s / stereo_node.ERROR_LOG_PERIOD_S) + 1
        assert 2 <= len(ours) <= 2 * periods, ours
        assert sum('camera_info says' in line for line in ours) <= periods
        assert sum('K[0] is nan' in line for line in ours) <= periods
    finally:
        harness.sink.node.destroy_subscription(rosout)


def check_outputs_are_finite_and_consistent(harness, stamp, min_depth, max_depth):
    disparity_msg = answered_within(harness, stamp)
    for value in (disparity_msg.f, disparity_msg.t, disparity_msg.min_disparity,
                  disparity_msg.max_disparity):
        assert math.isfinite(value), disparity_msg
    cloud_msg = harness.sink.wait_stamped('points2', stamp, timeout=ANSWER_S)
    disparity = disparity_array(disparity_msg)
    with np.errstate(divide='ignore', invalid='ignore'):
        depth = disparity_msg.f * disparity_msg.t / disparity
        expected = ((disparity >= disparity_msg.min_disparity)
                    & (disparity <= disparity_msg.max_disparity) & (disparity > 0)
                    & (depth >= min_depth) & (depth <= max_depth))
    cloud = cloud_array(cloud_msg)
    finite = np.isfinite(cloud['x']) & np.isfinite(cloud['y']) & np.isfinite(cloud['z'])
    np.testing.assert_array_equal(finite, expected)
    np.testing.assert_allclose(cloud['z'][finite], depth[finite], rtol=1e-5)


def test_fuzz_stream_of_malformed_messages_never_breaks_the_node(harness):
    fuzz = FuzzInputs(seed=2026, height=48, width=64)
    depth_limits = harness.get('point_cloud.min_depth'), harness.get('point_cloud.max_depth')
    rejected, callback_errors = counts(harness, 'rejected_messages', 'callback_errors')
    answers = len(harness.sink.messages('disparity'))
    malformed_messages, valid_stamps = 0, []
    while malformed_messages < 2000:
        item = fuzz.item()
        publish(harness, item.messages)
        if item.answered:
            check_outputs_are_finite_and_consistent(harness, item.stamp, *depth_limits)
            valid_stamps.append(item.stamp)
        else:
            malformed_messages += len(item.messages)
    assert len(valid_stamps) >= 120
    barrier = harness.barrier()
    # Each valid set answered once, in order, then the barrier's: no malformed one answered.
    assert harness.sink.stamps_after('disparity', answers)[:len(valid_stamps)] == valid_stamps
    harness.assert_only_barrier_answered('disparity', answers + len(valid_stamps), barrier)
    status = harness.sink.diagnostics()
    assert int(status['callback_errors']) == callback_errors, status['last_callback_error']
    assert int(status['rejected_messages']) > rejected
    for kind in ('encoding', 'image_layout', 'image_size', 'calibration', 'stamp'):
        assert int(status[f'skipped.{kind}']) > 0, kind
    assert all(math.isfinite(msg.f) and math.isfinite(msg.t) and math.isfinite(msg.min_disparity)
               and math.isfinite(msg.max_disparity) for msg in harness.sink.messages('disparity'))


class RebuildFactory(StubFactory):
    """A StubFactory that notes the thread of every build and refuses builds on demand."""

    def __init__(self):
        super().__init__()
        self.threads = []
        self.refusal = None

    def __call__(self, **arguments):
        self.threads.append(threading.current_thread().name)
        if self.refusal is not None:
            raise self.refusal
        return super().__call__(**arguments)


def engine_status(harness, predicate, since):
    """Return the node's first /diagnostics status after `since` that satisfies `predicate`.

    It has the status's level and message, and its values as a dict.
    """
    def matching():
        for msg in harness.sink.messages('/diagnostics'):
            status = msg.status[0]
            if (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 > since
                    and status.name.startswith('/rebuild/stereo_node:')):
                status = SimpleNamespace(
                    level=status.level, message=status.message,
                    values={value.key: value.value for value in status.values})
                if predicate(status):
                    return status
        return None

    return wait_until(matching, what='matching diagnostics')


def fail_frames(harness, count):
    """Send `count` sets, one at a time, each of which the engine fails."""
    for _ in range(count):
        failed = harness.node.skipped_frames  # failed inferences are all it skips here
        harness.send()
        wait_until(lambda: harness.node.skipped_frames > failed,
                   what='the failed frame to be counted')


def test_an_engine_that_keeps_failing_is_rebuilt_and_the_node_recovers(monkeypatch):
    k = 2
    monkeypatch.setattr(stereo_node, 'RECENT_ERROR_S', 1.0)  # WARN gives way to OK soon
    factory = RebuildFactory()
    harness = Harness(factory, namespace='/rebuild', reliable_qos=True, max_disparity=16,
                      engine_failures_before_rebuild=k)
    lines = []
    rosout = harness.sink.node.create_subscription(Log, '/rosout', lines.append, RELIABLE)
    try:
        for value in (0, 1001):
            result, = harness.set(engine_failures_before_rebuild=value)
            assert not result.successful and 'out of range' in result.reason
        harness.frame()
        broken = factory.current
        broken.error = RuntimeError('injected: device lost')
        factory.gate.clear()  # the rebuild waits, so that the test sees it under way
        since = time.time()
        fail_frames(harness, k)
        wait_until(lambda: factory.waiting, what='the rebuild to start')
        assert factory.threads == ['MainThread', 'stereo_engine_builder']
        status = engine_status(harness, lambda s: s.level == DiagnosticStatus.ERROR, since)
        assert f'failed {k} times in a row and is being rebuilt' in status.message
        assert 'RuntimeError): injected: device lost' in status.message
        assert status.values['consecutive_engine_failures'] == str(k)
        assert status.values['engine_rebuilds'] == '1'
        assert status.values['skipped.inference'] == str(k)
        assert status.values['engine_state'].startswith('rebuilding the engine')
        logged = wait_until(lambda: [line.msg for line in lines if line.level == Log.ERROR
                                     and 'rebuilding it' in line.msg], what='the error log')
        assert f'failed {k} times in a row' in logged[0] and 'backend' in logged[0]

        since = time.time()
        fail_frames(harness, 1)  # while the rebuild runs: no second one
        assert factory.threads == ['MainThread', 'stereo_engine_builder']
        status = engine_status(harness, lambda s: s.level == DiagnosticStatus.ERROR, since)
        assert status.values['consecutive_engine_failures'] == str(k + 1)
        factory.gate.set()
        # 'ready' comes once the new engine serves.
        wait_until(lambda: harness.node.engine_state == 'ready', what='the rebuilt engine')
        assert len(factory.engines) == 2 and factory.current is not broken

        since = time.time()
        harness.frame()  # the rebuilt engine answers
        status = engine_status(harness, lambda s: s.level != DiagnosticStatus.ERROR, since)
        assert status.values['consecutive_engine_failures'] == '0'
        status = engine_status(harness, lambda s: s.level == DiagnosticStatus.OK, since)
        assert status.message == 'running' and status.values['engine_rebuilds'] == '1'

        # A rebuild that fails keeps the failing engine; the next k failures try again.
        rebuilt = factory.current
        rebuilt.error = RuntimeError('injected: device lost again')
        factory.refusal = RuntimeError('injected: no device')
        since = time.time()
        fail_frames(harness, k)
        # The message names engine_state only once no build is under way.
        status = engine_status(harness, lambda s: 'build failed' in s.message, since)
        assert len(factory.threads) == 3 and factory.current is rebuilt  # no engine to swap in
        assert status.level == DiagnosticStatus.ERROR
        assert 'injected: no device' in status.values['engine_state']
        factory.refusal = None
        fail_frames(harness, k - 1)
        assert len(factory.threads) == 3
        fail_frames(harness, 1)
        wait_until(lambda: harness.node.engine_state == 'ready', what='the third engine')
        assert len(factory.engines) == 3 and factory.current is not rebuilt
        since = time.time()
        harness.frame()
        status = engine_status(harness, lambda s: s.values['engine_state'] == 'ready', since)
        assert status.values['engine_rebuilds'] == '3'
    finally:
        harness.sink.node.destroy_subscription(rosout)
        harness.close()
