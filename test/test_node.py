"""stereo_node over real loopback DDS.

The node under test runs in its own rclpy context and executor thread, with an injected
engine; the test's publisher node (`stereo_source`) and subscriber node (`stereo_sink`) live
in a second context, so every message crosses DDS between two participants (the harness is
``helpers.node_harness``). The engine is a deterministic winner-take-all matcher: on the
synthetic pair of ``helpers.stereo_messages`` it recovers the known disparity exactly, so the
published numbers can be checked against the geometry. One test runs the real StereoEngine
with seeded random weights (the bundled file hidden), where only shapes and settings matter.
"""

import logging
import time

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from helpers.engines import StubFactory
from helpers.node_harness import RELIABLE, SYNCHRONIZERS, TIMEOUT, Harness, synchronizer
from helpers.rclpy_harness import wait_until
from helpers.stereo_messages import (
    BAND_DISPARITY,
    BASELINE,
    CX_LEFT,
    CX_RIGHT,
    CY,
    FX,
    HEIGHT,
    WIDTH,
    camera_info,
    cloud_array,
    disparity_array,
    image_msg,
    stereo_set,
    synthetic_pair,
)
from rclpy.qos import ReliabilityPolicy

from wave_stereo_ros.ros import stereo_node

MAX_DISPARITY = 16


@pytest.fixture(scope='module', params=sorted(SYNCHRONIZERS))
def harness(request):
    with synchronizer(request.param) as implementation:
        harness = Harness(max_disparity=MAX_DISPARITY)
        assert harness.sink.diagnostics()['synchronizer'] == implementation
        yield harness
        harness.close()


# Tests ---------------------------------------------------------------------------------

def test_known_pair_gives_disparity_and_cloud_with_the_right_geometry(harness):
    left, right, truth = synthetic_pair()
    stamp, disparity = harness.frame()
    assert disparity.header.stamp == stamp
    assert disparity.header.frame_id == 'left_optical'
    assert disparity.f == pytest.approx(FX)
    assert disparity.t == pytest.approx(BASELINE)
    offset = CX_LEFT - CX_RIGHT
    assert disparity.min_disparity == pytest.approx(0.0 - offset)
    assert disparity.max_disparity == pytest.approx(MAX_DISPARITY - offset)
    assert disparity.delta_d > 0
    assert (disparity.image.height, disparity.image.width) == (HEIGHT, WIDTH)
    assert disparity.image.header.stamp == stamp

    values = disparity_array(disparity)
    valid = np.isfinite(truth)
    np.testing.assert_allclose(values[valid], truth[valid] - offset)
    assert np.all(values[~valid] < disparity.min_disparity)
    window = disparity.valid_window
    first_valid_column = min(BAND_DISPARITY)
    assert (window.x_offset, window.y_offset) == (first_valid_column, 0)
    assert (window.width, window.height) == (WIDTH - first_valid_column, HEIGHT)

    cloud = harness.sink.wait_stamped('points2', stamp)
    assert cloud.header.frame_id == 'left_optical'
    assert (cloud.height, cloud.width) == (HEIGHT, WIDTH)
    assert [field.name for field in cloud.fields] == ['x', 'y', 'z', 'rgb']
    assert cloud.is_dense is False
    points = cloud_array(cloud)
    np.testing.assert_array_equal(np.isnan(points['z']), ~valid)
    for u, v in ((20, 5), (63, 0), (40, 40), (10, 47)):
        d = truth[v, u] - offset
        z = FX * BASELINE / d
        assert points['z'][v, u] == pytest.approx(z, rel=1e-5)
        assert points['x'][v, u] == pytest.approx((u - CX_LEFT) * z / FX, rel=1e-5)
        assert points['y'][v, u] == pytest.approx((v - CY) * z / FX, rel=1e-5)
        packed = points['rgb'][v, u:u + 1].view(np.uint32)[0]
        r, g, b = left[v, u]
        assert packed == (int(r) << 16) | (int(g) << 8) | int(b)

    depth = harness.sink.wait_stamped('depth', stamp)
    assert (depth.encoding, depth.height, depth.width, depth.header.frame_id) == (
        '32FC1', HEIGHT, WIDTH, 'left_optical')
    metres = np.frombuffer(bytes(depth.data), np.float32).reshape(HEIGHT, WIDTH)
    np.testing.assert_array_equal(metres[valid], points['z'][valid])  # REP 118: m, NaN
    assert np.isnan(metres[~valid]).all()
    depth_info = harness.sink.wait_stamped('depth/camera_info', stamp)
    assert depth_info.header == depth.header
    assert list(depth_info.p) == list(camera_info(stamp).p)

    info = harness.sink.wait_stamped('stereo_node/inference_info', stamp)
    assert (info.network_height, info.network_width) == (HEIGHT, WIDTH)
    assert info.iterations == 8 and info.pgcp_injections == 3
    assert info.device == 'stub' and info.precision == 'fp32'
    assert info.total_ms >= info.inference_ms > 0

    color = harness.sink.wait_stamped('disparity/color', stamp)
    assert (color.encoding, color.height, color.width) == ('rgb8', HEIGHT, WIDTH)
    confidence = harness.sink.wait_stamped('confidence', stamp)
    assert confidence.encoding == '32FC1'
    conf = np.frombuffer(bytes(confidence.data), np.float32).reshape(HEIGHT, WIDTH)
    np.testing.assert_allclose(conf[valid], 1.0)


def test_default_qos_is_sensor_data_and_reliable_qos_resubscribes(harness):
    def input_reliability():
        infos = harness.source.node.get_subscriptions_info_by_topic('left/image_rect')
        return {info.qos_profile.reliability for info in infos}

    assert input_reliability() == {ReliabilityPolicy.BEST_EFFORT}
    for info in harness.sink.node.get_publishers_info_by_topic('disparity'):
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    harness.set_ok(reliable_qos=True)
    wait_until(lambda: input_reliability() == {ReliabilityPolicy.RELIABLE},
               what='reliable subscriptions')
    harness.frame()


def test_out_of_range_and_inconsistent_parameters_are_rejected_and_change_nothing(harness):
    for name, value, reason in (('iterations', 33, 'out of range'),
                                ('iterations', 0, 'out of range'),
                                ('point_cloud.decimation', 0, 'out of range'),
                                ('confidence_threshold', 1.5, 'out of range'),
                                ('point_cloud.min_depth', 500.0, 'max_depth'),
                                ('upsample_mode', 'bicubic', 'upsample_mode'),
                                ('backend', 'tensorflow', 'backend must be one of'),
                                ('iterations', 'eight', 'type')):
        before = harness.get(name)
        result = harness.set(**{name: value})[0]
        assert not result.successful, name
        assert reason in result.reason, result.reason
        assert harness.get(name) == before
    assert harness.factory.current.settings['iterations'] == 8
    assert len(harness.factory.engines) == 1


def test_live_iterations_change_applies_to_the_next_frame(harness):
    stamp, _ = harness.frame()
    assert harness.sink.wait_stamped('stereo_node/inference_info', stamp).iterations == 8
    harness.set_ok(iterations=4)
    assert harness.get('iterations') == 4
    stamp, _ = harness.frame()
    info = harness.sink.wait_stamped('stereo_node/inference_info', stamp)
    assert (info.iterations, info.pgcp_injections) == (4, 2)
    harness.set_ok(iterations=8)


def test_precision_change_builds_a_new_engine_while_the_old_one_serves(harness):
    engines = len(harness.factory.engines)
    harness.factory.gate.clear()  # the build waits until the test lets it finish
    try:
        harness.set_ok(precision='bf16')  # returns at once: the build runs on its own thread
        wait_until(lambda: harness.factory.waiting, what='the engine build to start')
        refused = harness.set(precision='fp16')[0]
        assert not refused.successful and 'still being built' in refused.reason
        harness.set_ok(iterations=5)  # run-time settings still apply, and reach the new one
        stamp, _ = harness.frame()
        info = harness.sink.wait_stamped('stereo_node/inference_info', stamp)
        assert (info.precision, info.iterations) == ('fp32', 5)  # the old engine serves
        assert 'building an engine' in harness.sink.diagnostics()['engine_state']
    finally:
        harness.factory.gate.set()
    wait_until(lambda: harness.node.engine_state == 'ready', what='the new engine')
    assert len(harness.factory.engines) == engines + 1
    assert harness.factory.current.settings['max_disparity'] == MAX_DISPARITY
    stamp, _ = harness.frame()
    info = harness.sink.wait_stamped('stereo_node/inference_info', stamp)
    assert (info.precision, info.iterations) == ('bf16', 5)
    harness.set_ok(precision='fp32', iterations=8)
    wait_until(lambda: harness.node.engine_state == 'ready', what='the fp32 engine')


def test_a_failed_engine_build_keeps_the_old_engine_and_sets_the_parameter_back(harness):
    engines, serving = len(harness.factory.engines), harness.factory.current
    frames = serving.frames
    harness.set_ok(device='tpu')  # accepted; the build then fails on its own thread
    wait_until(lambda: harness.get('device') == 'auto', what='device to be set back')
    status = harness.sink.diagnostics(lambda v: 'build failed' in v['engine_state'])
    assert "device 'tpu' is not supported" in status['engine_state']
    stamp, _ = harness.frame()
    assert harness.sink.wait_stamped('stereo_node/inference_info', stamp).device == 'stub'
    assert len(harness.factory.engines) == engines and serving.frames > frames  # it served


class WarmUpFailures(StubFactory):
    """StubFactory whose engines fail every inference while ``failing`` is set."""

    failing = False

    def __call__(self, **arguments):
        engine = super().__call__(**arguments)
        if self.failing:
            engine.error = RuntimeError('injected: out of memory')
        return engine


def test_each_engine_is_warmed_up_at_the_camera_size_before_it_serves():
    factory = WarmUpFailures()
    harness = Harness(factory, namespace='/warm', reliable_qos=True,
                      max_disparity=MAX_DISPARITY, warmup_width=96, warmup_height=40)
    try:
        first = factory.current
        wait_until(lambda: first.sizes == [(40, 96)], what='the start-up warm-up')
        harness.frame()
        assert first.sizes == [(40, 96), (HEIGHT, WIDTH)]
        harness.set_ok(precision='bf16')  # a new engine: warmed up before it is swapped in
        wait_until(lambda: harness.node.engine_state == 'ready', what='the bf16 engine')
        second = factory.current
        assert second is not first and second.sizes == [(40, 96)]
        stamp, _ = harness.frame()
        assert harness.sink.wait_stamped('stereo_node/inference_info', stamp).precision == 'bf16'
        assert second.sizes == [(40, 96), (HEIGHT, WIDTH)]
        refused = harness.set(warmup_width=0)[0]
        assert not refused.successful
        assert 'warmup_width (0) and warmup_height (40)' in refused.reason
        # An engine whose warm-up fails is not swapped in; the previous one keeps serving.
        factory.failing = True
        harness.set_ok(precision='fp32')
        wait_until(lambda: harness.get('precision') == 'bf16', what='precision to be set back')
        status = harness.sink.diagnostics(lambda v: 'build failed' in v['engine_state'])
        assert 'warm-up at 96x40 failed (RuntimeError: injected: out of memory)' in (
            status['engine_state'])
        stamp, _ = harness.frame()
        assert harness.sink.wait_stamped('stereo_node/inference_info', stamp).precision == 'bf16'
    finally:
        harness.close()


def test_parameters_return_while_an_inference_is_running(harness):
    engine = harness.factory.current
    engine.gate.clear()
    try:
        stamp = harness.send()
        wait_until(lambda: engine.inferring, what='an inference to start')
        for name, value in (('iterations', 3), ('max_disparity', 32), ('pgcp_every', 2),
                            ('point_cloud.decimation', 2)):
            harness.set_ok(**{name: value})
            assert engine.inferring, f'{name} waited for the frame to finish'
    finally:
        engine.gate.set()
    harness.sink.wait_stamped('disparity', stamp)
    stamp, _ = harness.frame()  # the next frame has the new settings
    info = harness.sink.wait_stamped('stereo_node/inference_info', stamp)
    assert (info.iterations, info.pgcp_injections) == (3, 2)
    cloud = harness.sink.wait_stamped('points2', stamp)
    assert (cloud.height, cloud.width) == (HEIGHT // 2, WIDTH // 2)
    harness.set_ok(iterations=8, max_disparity=MAX_DISPARITY, pgcp_every=3,
                   **{'point_cloud.decimation': 1})


def test_compressed_image_transport_is_decoded_and_a_corrupt_payload_skipped(harness):
    from sensor_msgs.msg import CompressedImage

    namespace = harness.node.get_namespace()
    publishers = [harness.source.node.create_publisher(
        CompressedImage, f'{namespace}/{side}/image_rect/compressed', RELIABLE)
        for side in ('left', 'right')]
    harness.set_ok(image_transport='compressed')
    wait_until(lambda: all(p.get_subscription_count() for p in publishers),
               what='the node to subscribe to the compressed topics')
    left, right, truth = synthetic_pair()

    def png(array, stamp, data=None):
        ok, encoded = cv2.imencode('.png', cv2.cvtColor(array, cv2.COLOR_RGB2BGR))
        msg = CompressedImage(format='rgb8; png compressed bgr8',
                              data=encoded.tobytes() if data is None else data)
        msg.header.stamp, msg.header.frame_id = stamp, 'left_optical'
        return msg

    def send(left_msg, right_msg, stamp):
        publishers[0].publish(left_msg)
        publishers[1].publish(right_msg)
        harness.source.publish([None, None, camera_info(stamp), camera_info(stamp, right=True)])

    try:
        deadline = time.monotonic() + TIMEOUT
        while True:
            stamp = harness.source.stamp()
            send(png(left, stamp), png(right, stamp), stamp)
            try:
                disparity = harness.sink.wait_stamped('disparity', stamp, timeout=1.0)
                break
            except AssertionError:
                assert time.monotonic() < deadline, 'no answer over compressed transport'
        valid = np.isfinite(truth)  # png is lossless: the same disparity as raw images
        np.testing.assert_allclose(disparity_array(disparity)[valid],
                                   truth[valid] - (CX_LEFT - CX_RIGHT))
        skipped = int(harness.sink.diagnostics().get('skipped.payload', 0))
        stamp = harness.source.stamp()
        truncated = png(left, stamp).data[:40]
        send(png(left, stamp, data=bytes(truncated)), png(right, stamp), stamp)
        status = harness.sink.diagnostics(
            lambda v: int(v.get('skipped.payload', 0)) > skipped, since=time.time() - 0.5)
        assert 'left: the png payload (40 bytes) does not decode' in status['last_error']
    finally:
        harness.set_ok(image_transport='raw')
        harness.wait_connected()
    harness.frame()


def test_decimation_confidence_threshold_and_depth_limits(harness):
    harness.set_ok(**{'point_cloud.decimation': 2})
    stamp, _ = harness.frame()
    cloud = harness.sink.wait_stamped('points2', stamp)
    assert (cloud.height, cloud.width) == (HEIGHT // 2, WIDTH // 2)
    _, _, truth = synthetic_pair()
    points = cloud_array(cloud)
    np.testing.assert_array_equal(np.isnan(points['z']), np.isnan(truth[::2, ::2]))

    # Depth 5 m (top band) is beyond max_depth 2 m: only the bottom band (1.25 m) remains.
    harness.set_ok(**{'point_cloud.max_depth': 2.0, 'point_cloud.use_color': False})
    stamp, _ = harness.frame()
    points = cloud_array(harness.sink.wait_stamped('points2', stamp))
    assert 'rgb' not in points
    assert np.all(np.isnan(points['z'][:HEIGHT // 4]))
    assert np.all(np.isfinite(points['z'][HEIGHT // 4:, 5:]))

    # Pixels whose confidence is below the threshold are published as invalid.
    engine = harness.factory.current
    engine.confidence = np.ones((HEIGHT, WIDTH), np.float32)
    engine.confidence[:, 20:40] = 0.3
    harness.set_ok(confidence_threshold=0.5)
    try:
        _, disparity = harness.frame()
    finally:
        engine.confidence = None
    values = disparity_array(disparity)
    expected = truth - (CX_LEFT - CX_RIGHT)
    expected[:, 20:40] = np.nan
    valid = np.isfinite(expected)
    np.testing.assert_array_equal(values[valid], expected[valid])
    assert np.all(values[~valid] < disparity.min_disparity)
    harness.set_ok(confidence_threshold=0.0)
    harness.set_ok(**{'point_cloud.decimation': 1, 'point_cloud.max_depth': 100.0,
                      'point_cloud.use_color': True, 'confidence_threshold': 0.0})


def test_expensive_outputs_only_with_subscribers_or_when_enabled(harness, monkeypatch):
    built = {'cloud plane': 0, 'color plane': 0, 'confidence plane': 0, 'depth_image': 0}
    original_depth_image = stereo_node.outputs.depth_image

    def counting_depth_image(*args, **kwargs):
        built['depth_image'] += 1
        return original_depth_image(*args, **kwargs)

    monkeypatch.setattr(stereo_node.outputs, 'depth_image', counting_depth_image)

    class CountingPlanes(stereo_node.outputs.FramePlanes):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built['cloud plane'] += self.cloud is not None
            built['color plane'] += self.color is not None
            built['confidence plane'] += self.confidence is not None

    monkeypatch.setattr(stereo_node.outputs, 'FramePlanes', CountingPlanes)
    stamp, _ = harness.frame()
    for topic in ('depth', 'points2'):
        harness.sink.wait_stamped(topic, stamp)
    assert all(count >= 1 for count in built.values()), built

    for topic in ('points2', 'depth', 'disparity/color', 'confidence'):
        harness.sink.unsubscribe(topic)
    wait_until(lambda: not any(harness.subscriptions_matched(topic) for topic in
                               ('points2', 'depth', 'disparity/color', 'confidence')),
               what='the node to see the unsubscriptions')
    built.update({name: 0 for name in built})
    depth_infos = len(harness.sink.messages('depth/camera_info'))
    harness.frame()
    assert built == {'cloud plane': 0, 'color plane': 0, 'confidence plane': 0,
                     'depth_image': 0}

    harness.sink.subscribe('depth')
    harness.set_ok(**{'depth.encoding': '16UC1'})
    wait_until(lambda: harness.subscriptions_matched('depth') > 0, what='resubscription')
    barrier = harness.barrier('depth/camera_info')
    # The camera_info of a depth image comes only beside one: none for the frame without.
    harness.assert_only_barrier_answered('depth/camera_info', depth_infos, barrier)
    depth = harness.sink.wait_stamped('depth', barrier[-1])
    assert (depth.encoding, depth.step) == ('16UC1', 2 * WIDTH)
    millimetres = np.frombuffer(bytes(depth.data), np.uint16).reshape(HEIGHT, WIDTH)
    assert millimetres[0, 20] == round(1000 * FX * BASELINE / (4 - (CX_LEFT - CX_RIGHT)))
    assert millimetres[0, 0] == 0  # no disparity there: invalid
    assert harness.set(**{'depth.encoding': '8UC1'})[0].reason == (
        "depth.encoding must be one of 32FC1, 16UC1, got '8UC1'")
    harness.set_ok(**{'depth.encoding': '32FC1'})

    harness.sink.subscribe('points2')
    wait_until(lambda: harness.subscriptions_matched('points2') > 0, what='resubscription')
    harness.set_ok(publish_point_cloud=False)
    clouds = len(harness.sink.messages('points2'))
    harness.frame()
    assert built['cloud plane'] == 0
    harness.set_ok(publish_point_cloud=True)
    harness.assert_only_barrier_answered('points2', clouds, harness.barrier('points2'))
    for topic in ('disparity/color', 'confidence'):
        harness.sink.subscribe(topic)


def bad_encoding(stamp):
    left, right, _ = synthetic_pair()
    messages = stereo_set(stamp, left, right)
    for msg in messages[:2]:
        msg.encoding = 'yuv422'
    return messages


def truncated_data(stamp):
    messages = stereo_set(stamp)
    messages[1].data = bytes(messages[1].data)[:-10]
    return messages


def size_mismatch(stamp):
    left, right, _ = synthetic_pair()
    messages = stereo_set(stamp, left, right)
    messages[1] = image_msg(np.ascontiguousarray(right[:, :-8]), stamp)
    return messages


def encoding_mismatch(stamp):
    left, right, _ = synthetic_pair()
    messages = stereo_set(stamp, left, right)
    messages[1] = image_msg(np.ascontiguousarray(right[..., ::-1]), stamp, encoding='bgr8')
    return messages


def info_size_mismatch(stamp):
    messages = stereo_set(stamp)
    messages[2] = camera_info(stamp, WIDTH * 2, HEIGHT * 2)
    messages[3] = camera_info(stamp, WIDTH * 2, HEIGHT * 2, right=True)
    return messages


def zero_projection(stamp):
    messages = stereo_set(stamp)
    messages[3].p = [0.0] * 12
    return messages


def negative_baseline(stamp):
    messages = stereo_set(stamp)
    messages[3] = camera_info(stamp, right=True, baseline=-BASELINE)
    return messages


def calibration_entry(side, field, index, value):
    """Make sets whose `side` camera_info has `value` at `field`[index]."""
    def build(stamp):
        messages = stereo_set(stamp)
        info = messages[2 if side == 'left' else 3]
        values = list(getattr(info, field))
        values[index] = value
        setattr(info, field, values)
        return messages
    build.__name__ = f'{side}_{field}{index}_{value}'
    return build


NAN, INF = float('nan'), float('inf')


@pytest.mark.parametrize('make, text', [
    (calibration_entry('left', 'p', 0, NAN), 'left camera_info P[0] is nan'),
    (calibration_entry('left', 'p', 0, INF), 'left camera_info P[0] is inf'),
    (calibration_entry('left', 'p', 2, INF), 'left camera_info P[2] is inf'),
    (calibration_entry('right', 'p', 2, -INF), 'right camera_info P[2] is -inf'),
    (calibration_entry('right', 'p', 3, -INF), 'right camera_info P[3] is -inf'),
    (calibration_entry('left', 'p', 5, NAN), 'left camera_info P[5] is nan'),
    (calibration_entry('left', 'p', 6, INF), 'left camera_info P[6] is inf'),
    (calibration_entry('right', 'k', 4, NAN), 'right camera_info K[4] is nan'),
    (calibration_entry('left', 'r', 8, -INF), 'left camera_info R[8] is -inf'),
    (calibration_entry('right', 'p', 2, 1e300), 'cx_left - cx_right = -1e+300'),
    (calibration_entry('right', 'p', 3, -1e300), 'T (baseline) = 1e+298'),
    (bad_encoding, 'unsupported encoding'),
    (truncated_data, 'step × height'),
    (size_mismatch, 'left image is 64x48 but right is 56x48'),
    (encoding_mismatch, "'rgb8' but right is 'bgr8'"),
    (info_size_mismatch, 'camera_info says 128x96'),
    (zero_projection, 'all-zero P'),
    (negative_baseline, 'non-positive baseline'),
])
def test_malformed_input_is_skipped_and_the_node_keeps_answering(harness, make, text):
    skipped_before = harness.node.skipped_frames
    answers = len(harness.sink.messages('disparity'))
    sent_at = time.time()
    harness.send(messages=make)
    status = harness.sink.diagnostics(
        lambda values: int(values['skipped_frames']) > skipped_before, since=sent_at)
    assert int(status['skipped_frames']) == skipped_before + 1
    assert text in status['last_error'], status['last_error']
    assert status['level'] == DiagnosticStatus.WARN  # while the error is recent
    harness.assert_only_barrier_answered('disparity', answers, harness.barrier())


def test_engine_errors_such_as_cuda_out_of_memory_skip_the_frame(harness):
    torch = pytest.importorskip('torch')
    engine = harness.factory.current
    engine.error = torch.cuda.OutOfMemoryError('CUDA out of memory. Tried to allocate 2.00 GiB')
    answers = len(harness.sink.messages('disparity'))
    sent_at = time.time()
    harness.send()
    status = harness.sink.diagnostics(
        lambda values: 'OutOfMemoryError' in values['last_error'], since=sent_at)
    assert 'CUDA out of memory' in status['last_error']
    engine.error = None
    harness.assert_only_barrier_answered('disparity', answers, harness.barrier())


def test_engine_result_of_the_wrong_size_is_skipped(harness):
    engine = harness.factory.current
    engine.crop_result = True
    answers = len(harness.sink.messages('disparity'))
    sent_at = time.time()
    try:
        harness.send()
        status = harness.sink.diagnostics(
            lambda values: 'engine returned' in values['last_error'], since=sent_at)
    finally:
        engine.crop_result = False
    assert '(47, 64) disparity for a (48, 64) image' in status['last_error']
    harness.assert_only_barrier_answered('disparity', answers, harness.barrier())


def test_resolution_change_mid_stream_is_followed(harness):
    left, right, truth = synthetic_pair(32, 40, seed=3)
    _, disparity = harness.frame(left=left, right=right)
    assert (disparity.image.height, disparity.image.width) == (32, 40)
    values = disparity_array(disparity)
    valid = np.isfinite(truth)
    np.testing.assert_allclose(values[valid], truth[valid] - (CX_LEFT - CX_RIGHT))
    stamp, disparity = harness.frame()
    assert (disparity.image.height, disparity.image.width) == (HEIGHT, WIDTH)
    cloud = harness.sink.wait_stamped('points2', stamp)
    assert (cloud.height, cloud.width) == (HEIGHT, WIDTH)


def test_exact_sync_with_stamps_that_never_match_publishes_nothing(harness):
    def skewed(stamp):
        messages = stereo_set(stamp)
        messages[1].header.stamp = Time(sec=stamp.sec + 1, nanosec=stamp.nanosec)
        return messages

    unpaired = harness.sink.diagnostics().get('unpaired_messages')
    processed = harness.node.processed_frames
    answers = len(harness.sink.messages('disparity'))
    for _ in range(15):
        harness.send(messages=skewed)
        time.sleep(0.01)
    harness.assert_only_barrier_answered('disparity', answers, harness.barrier())
    answered = harness.sink.stamps_after('disparity', answers)
    assert harness.node.processed_frames - processed == len(answered)  # the barrier's alone
    if unpaired is not None:  # our synchronizer also reports what it threw away
        # 15 never-matching messages per input against queues of 10: 5 per input pushed out.
        status = harness.sink.diagnostics()
        assert int(status['unpaired_messages']) >= int(unpaired) + 4 * 5


def test_approximate_sync_pairs_within_slop_only(harness):
    def jittered(offset_ns):
        def build(stamp):
            messages = stereo_set(stamp)
            for index, msg in enumerate(messages):
                sec, nanosec = divmod(stamp.sec * 10**9 + stamp.nanosec + index * offset_ns,
                                      10**9)
                msg.header.stamp = Time(sec=sec, nanosec=nanosec)
            return messages
        return build

    harness.set_ok(approximate_sync=True, slop=0.01)
    harness.wait_connected()
    stamp, disparity = harness.frame(messages=jittered(2_000_000))  # spread 6 ms < 10 ms
    assert disparity.header.stamp == stamp  # the left image's stamp
    processed = harness.node.processed_frames
    answers = len(harness.sink.messages('disparity'))
    for _ in range(5):  # inputs 25 ms apart, sets 100 ms apart: no 4 stamps within 10 ms
        harness.send(messages=jittered(25_000_000))
        time.sleep(0.1)
    # The barrier's sets have 4 equal stamps, 100 ms after the last of those above.
    harness.assert_only_barrier_answered('disparity', answers, harness.barrier())
    answered = harness.sink.stamps_after('disparity', answers)
    assert harness.node.processed_frames - processed == len(answered)  # the barrier's alone
    harness.set_ok(approximate_sync=False)
    harness.wait_connected()
    harness.frame()


def test_overload_drops_stale_sets_keeps_latency_bounded_and_reports_drops(harness):
    harness.set_ok(reliable_qos=True)
    harness.wait_connected()
    harness.frame()
    engine = harness.factory.current
    engine.delay_s = 0.15
    dropped_before = harness.node.dropped_frames
    processed_before = harness.node.processed_frames
    stamps = []
    try:
        for _ in range(30):  # 100 Hz against ~6 Hz of inference
            stamps.append(harness.send())
            time.sleep(0.01)
        harness.sink.wait_stamped('stereo_node/inference_info', stamps[-1])
    finally:
        engine.delay_s = 0.0
    node = harness.node
    wait_until(lambda: (node.processed_frames - processed_before)
               + (node.dropped_frames - dropped_before) == len(stamps),
               timeout=5.0, what='every set to be either processed or dropped')
    processed = node.processed_frames - processed_before
    dropped = node.dropped_frames - dropped_before
    assert dropped >= len(stamps) // 2
    arrivals = {}
    with harness.sink.lock:
        for arrived, msg in harness.sink.received['disparity']:
            arrivals[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = arrived
    latencies = [arrivals[(s.sec, s.nanosec)] - (s.sec + s.nanosec * 1e-9)
                 for s in stamps if (s.sec, s.nanosec) in arrivals]
    assert len(latencies) == processed
    # A queue would make the last set wait ~30 x 0.15 s; the slot keeps it near 2 x 0.15 s.
    assert max(latencies) < 1.5, latencies
    info = harness.sink.wait_stamped('stereo_node/inference_info', stamps[-1])
    assert info.dropped_frames == harness.node.dropped_frames
    status = harness.sink.diagnostics()
    assert int(status['dropped_frames']) == harness.node.dropped_frames
    assert float(status['latency_p99_ms']) < 1500.0
    assert float(status['rate_hz']) > 0.0
    assert status['device'] == 'stub'


def test_real_engine_with_random_weights_runs_in_the_node(monkeypatch, tmp_path, caplog,
                                                          auto_choice_on_cpu):
    inference = pytest.importorskip('wave_stereo_ros.inference')
    if not hasattr(inference, 'StereoEngine'):
        pytest.fail('wave_stereo_ros.inference.StereoEngine is missing')
    # As on a checkout without the bundled file, so weights='' falls back to random ones.
    monkeypatch.setattr(inference.engine, 'DEFAULT_WEIGHTS', tmp_path / 'absent.pth')
    caplog.set_level(logging.INFO, logger='wave_stereo_ros.inference.engine')

    def random_engine(**arguments):
        return inference.StereoEngine(**arguments, allow_random_weights=True)

    harness = Harness(random_engine, namespace='/real', device='cpu', iterations=2,
                      max_disparity=64)
    try:
        assert 'running with seeded random weights' in caplog.text
        left, right, _ = synthetic_pair(64, 96)
        stamp, disparity = harness.frame(left=left, right=right, timeout=60.0)
        assert (disparity.image.height, disparity.image.width) == (64, 96)
        info = harness.sink.wait_stamped('stereo_node/inference_info', stamp)
        # backend and precision are left at auto: the node runs what this machine reports.
        chosen = auto_choice_on_cpu
        assert (info.iterations, info.device, info.precision) == (2, chosen.device,
                                                                  chosen.precision)
        assert chosen.reason in caplog.text  # the engine logs why (the node's log: startup test)
        assert (info.network_height, info.network_width) == (64, 96)
        harness.set_ok(iterations=1)
        stamp, _ = harness.frame(left=left, right=right, timeout=60.0)
        assert harness.sink.wait_stamped('stereo_node/inference_info', stamp).iterations == 1
    finally:
        harness.close()
