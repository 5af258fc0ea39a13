"""The shared message layer: decoding, camera model and the published messages."""

import numpy as np
import pytest

from wave_stereo_ros.pipeline import outputs
from wave_stereo_ros.pipeline.camera_model import StereoCamera
from wave_stereo_ros.pipeline.errors import InputError
from wave_stereo_ros.pipeline.image_codec import decode_image, image_message
from wave_stereo_ros.pipeline.typestore import deserialize, message_class, serialize

FX, FY, CX, CY, BASELINE = 500.0, 480.0, 320.0, 240.0, 0.1
WIDTH, HEIGHT = 640, 480


def camera_info(cx=CX, tx=0.0, fx=FX, width=WIDTH, height=HEIGHT):
    info = message_class('sensor_msgs/msg/CameraInfo')
    return info(header=outputs.header(1, 2, 'left_optical'), height=height, width=width,
                distortion_model='plumb_bob', d=np.zeros(5), k=np.zeros(9), r=np.eye(3).ravel(),
                p=np.array([fx, 0, cx, tx, 0, FY, CY, 0, 0, 0, 1, 0], dtype=np.float64),
                binning_x=0, binning_y=0,
                roi=message_class('sensor_msgs/msg/RegionOfInterest')(
                    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def stereo_camera(cx_right=CX):
    return StereoCamera.from_camera_infos(camera_info(), camera_info(cx=cx_right,
                                                                     tx=-FX * BASELINE))


SEARCH = outputs.DisparityRange(0.0, 192.0)


def built_planes(disparity, camera, search=SEARCH, **options):
    """Every band of a frame's planes, built on this thread."""
    planes = outputs.FramePlanes(disparity, search, camera, **options)
    planes.build()
    if planes.cloud is not None:
        planes.build_cloud()
    return planes


class RawImage:
    """A duck-typed sensor_msgs/Image such as rclpy delivers (bytes-like data)."""

    def __init__(self, data, height, width, encoding, step, is_bigendian=0):
        self.data, self.height, self.width = data, height, width
        self.encoding, self.step, self.is_bigendian = encoding, step, is_bigendian


RGB = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)


@pytest.mark.parametrize('encoding, channels', [
    ('rgb8', RGB), ('bgr8', RGB[..., ::-1]),
    ('rgba8', np.concatenate([RGB, np.full((2, 3, 1), 9, np.uint8)], axis=2)),
    ('bgra8', np.concatenate([RGB[..., ::-1], np.full((2, 3, 1), 9, np.uint8)], axis=2))])
def test_color_encodings_decode_to_rgb_with_row_padding(encoding, channels):
    padded = np.zeros((2, channels.shape[1] * channels.shape[2] + 5), np.uint8)
    padded[:, :channels[0].size] = channels.reshape(2, -1)
    msg = RawImage(padded.tobytes(), 2, 3, encoding, padded.shape[1])
    np.testing.assert_array_equal(decode_image(msg), RGB)


def test_mono_encodings_replicate_and_honour_byte_order():
    mono8 = np.array([[0, 128, 255]], np.uint8)
    decoded = decode_image(RawImage(mono8.tobytes(), 1, 3, 'mono8', 3))
    np.testing.assert_array_equal(decoded, np.repeat(mono8[..., None], 3, axis=2))
    values = np.array([[0, 257 * 100, 65535]], np.uint16)
    for dtype, big in (('<u2', 0), ('>u2', 1)):
        msg = RawImage(values.astype(dtype).tobytes(), 1, 3, 'mono16', 6, big)
        np.testing.assert_array_equal(decode_image(msg)[0, :, 0], [0, 100, 255])


def test_rgb8_without_row_padding_decodes_to_a_view_of_the_message():
    msg = RawImage(RGB.tobytes(), 2, 3, 'rgb8', 9)
    decoded = decode_image(msg)
    np.testing.assert_array_equal(decoded, RGB)
    assert np.shares_memory(decoded, np.frombuffer(msg.data, np.uint8))
    padded = RawImage(np.pad(RGB.reshape(2, 9), ((0, 0), (0, 3))).tobytes(), 2, 3, 'rgb8', 12)
    decoded = decode_image(padded)
    np.testing.assert_array_equal(decoded, RGB)
    assert decoded.flags.c_contiguous
    assert not np.shares_memory(decoded, np.frombuffer(padded.data, np.uint8))


@pytest.mark.parametrize('msg, fragment', [
    (RawImage(b'\0' * 12, 2, 2, 'bayer_rggb8', 6), 'unsupported encoding'),
    (RawImage(b'\0' * 11, 2, 2, 'rgb8', 6), 'truncated'),
    (RawImage(b'\0' * 8, 2, 2, 'rgb8', 4), 'step 4 is shorter'),
    (RawImage(b'', 0, 2, 'rgb8', 6), 'empty image')])
def test_malformed_images_raise_input_errors(msg, fragment):
    with pytest.raises(InputError, match=fragment):
        decode_image(msg, 'left')


def test_camera_model_reads_baseline_and_validates():
    camera = stereo_camera()
    assert (camera.fx, camera.fy, camera.cx_left, camera.cy) == (FX, FY, CX, CY)
    assert camera.baseline == pytest.approx(BASELINE)
    with pytest.raises(InputError, match='all-zero P'):
        zero = camera_info()
        zero.p = np.zeros(12)
        StereoCamera.from_camera_infos(zero, camera_info(tx=-50.0))
    with pytest.raises(InputError, match='non-positive baseline'):
        StereoCamera.from_camera_infos(camera_info(), camera_info(tx=+50.0))
    with pytest.raises(InputError, match='disagree on fx'):
        StereoCamera.from_camera_infos(camera_info(), camera_info(fx=600.0, tx=-60.0))
    with pytest.raises(InputError, match='320x240'):
        StereoCamera.from_camera_infos(camera_info(), camera_info(tx=-50.0, width=320, height=240))
    with pytest.raises(InputError, match='camera_info says 640x480'):
        camera.check_image_size(320, 240)


def test_back_projection_of_known_pixels_with_cx_offset():
    camera = stereo_camera(cx_right=CX - 10.0)
    disparity = np.full((HEIGHT, WIDTH), np.nan, np.float32)
    disparity[140, 420] = 60.0  # raw; adjusted by the 10 px cx offset it is 50
    disparity[300, 100] = 35.0  # adjusted 25 -> Z = 2 m
    cloud = built_planes(disparity, camera, point_cloud=True).cloud_message(
        outputs.header(0, 0, 'left_optical'))
    points = np.frombuffer(cloud.data, np.float32).reshape(HEIGHT, WIDTH, 3)
    np.testing.assert_allclose(points[140, 420], [100 * 1.0 / FX, -100 * 1.0 / FY, 1.0],
                               rtol=1e-5)
    np.testing.assert_allclose(points[300, 100], [-220 * 2.0 / FX, 60 * 2.0 / FY, 2.0], rtol=1e-5)
    assert np.isnan(points).any(axis=2).sum() == HEIGHT * WIDTH - 2
    assert (cloud.height, cloud.width, cloud.point_step, cloud.is_dense) == (HEIGHT, WIDTH, 12,
                                                                             False)
    assert cloud.header.frame_id == 'left_optical'


def test_point_cloud_decimation_depth_limits_and_color():
    camera = stereo_camera()
    disparity = np.full((HEIGHT, WIDTH), 50.0, np.float32)  # Z = 1 m everywhere
    disparity[:, :WIDTH // 2] = 10.0  # Z = 5 m on the left half
    rgb = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    rgb[...] = (0x12, 0x34, 0x56)
    cloud = built_planes(disparity, camera, point_cloud=True, rgb=rgb, decimation=4,
                         max_depth=3.0).cloud_message(outputs.header(0, 0, 'f'))
    assert (cloud.height, cloud.width, cloud.point_step) == (HEIGHT // 4, WIDTH // 4, 16)
    assert [f.name for f in cloud.fields] == ['x', 'y', 'z', 'rgb']
    points = np.frombuffer(cloud.data, np.float32).reshape(HEIGHT // 4, WIDTH // 4, 4)
    assert np.isnan(points[:, :WIDTH // 8, 2]).all()
    np.testing.assert_allclose(points[:, WIDTH // 8:, 2], 1.0)
    np.testing.assert_array_equal(points[..., 3].view(np.uint32), 0x123456)
    # decimated pixel (row 10, col 100) is image pixel (40, 400)
    np.testing.assert_allclose(points[10, 100, :2], [(400 - CX) / FX, (40 - CY) / FY], rtol=1e-5)


def test_disparity_image_fields_and_invalid_marking():
    camera = stereo_camera(cx_right=CX - 4.0)
    disparity = np.full((HEIGHT, WIDTH), np.nan, np.float32)
    disparity[10:20, 30:50] = 100.0
    disparity[15, 40] = 300.0  # beyond the search range: invalid
    msg = outputs.disparity_image(outputs.header(5, 6, 'left_optical'), disparity, camera,
                                  outputs.DisparityRange(0.0, 192.0))
    assert (msg.f, msg.t) == (FX, pytest.approx(BASELINE))
    assert (msg.min_disparity, msg.max_disparity) == (-4.0, 188.0)
    assert msg.image.encoding == '32FC1' and msg.image.step == WIDTH * 4
    image = msg.image.data.view(np.float32).reshape(HEIGHT, WIDTH)
    assert image[12, 33] == 96.0
    assert image[15, 40] < msg.min_disparity and image[0, 0] < msg.min_disparity
    roi = msg.valid_window
    assert (roi.x_offset, roi.y_offset, roi.width, roi.height) == (30, 10, 20, 10)


def test_messages_round_trip_through_cdr_and_rclpy():
    serialization = pytest.importorskip('rclpy.serialization')
    from sensor_msgs.msg import PointCloud2
    camera = stereo_camera()
    disparity = np.full((4, 6), 50.0, np.float32)
    small = StereoCamera(**{**camera.__dict__, 'width': 6, 'height': 4})
    cloud = built_planes(disparity, small, point_cloud=True).cloud_message(
        outputs.header(7, 8, 'cam'))
    raw = serialize(cloud)
    assert np.array_equal(deserialize(raw, 'sensor_msgs/msg/PointCloud2').data, cloud.data)
    received = serialization.deserialize_message(raw, PointCloud2)
    assert (received.header.stamp.sec, received.header.frame_id) == (7, 'cam')
    assert bytes(received.data) == cloud.data.tobytes()
    assert [f.name for f in received.fields] == ['x', 'y', 'z']


def test_color_and_confidence_images():
    disparity = np.array([[0.0, 96.0, np.nan]], np.float32)
    color = outputs.color_image(outputs.header(0, 0, 'f'), disparity,
                                 outputs.DisparityRange(0.0, 192.0))
    rgb = color.data.reshape(1, 3, 3)
    assert color.encoding == 'rgb8' and rgb[0, 2].tolist() == [0, 0, 0]
    assert rgb[0, 0].tolist() != rgb[0, 1].tolist()
    planes = built_planes(np.array([[5.0, 6.0]], np.float32), stereo_camera(),
                          confidence=np.array([[0.25, 1.0]], np.float64))
    confidence = planes.confidence_message(outputs.header(0, 0, 'f'))
    assert confidence.encoding == '32FC1'
    assert confidence.data.view(np.float32).tolist() == [0.25, 1.0]


def test_image_message_round_trip():
    image = np.random.default_rng(0).integers(0, 255, (5, 7, 3), dtype=np.uint8)
    msg = image_message(outputs.header(0, 0, 'f'), image, 'rgb8')
    np.testing.assert_array_equal(decode_image(deserialize(serialize(msg),
                                                           'sensor_msgs/msg/Image')), image)


def test_inference_info_matches_the_generated_interface():
    serialization = pytest.importorskip('rclpy.serialization')
    generated = pytest.importorskip('wave_stereo_ros.msg')
    import json

    from ament_index_python.packages import get_package_share_directory

    from wave_stereo_ros.inference.result import StereoResult
    from wave_stereo_ros.pipeline.typestore import INFERENCE_INFO, typestore

    share = get_package_share_directory('wave_stereo_ros')
    with open(f'{share}/msg/StereoInferenceInfo.json') as description:
        rosidl_hash = json.load(description)['type_hashes'][0]['hash_string']
    assert typestore().hash_rihs01(INFERENCE_INFO) == rosidl_hash

    result = StereoResult(disparity=np.zeros((2, 2), np.float32),
                          confidence=np.ones((2, 2), np.float32), network_size=(96, 160),
                          scale=0.5, iterations=8, pgcp_injections=3, device='cpu',
                          precision='fp32', timings_ms={'total': 12.5})
    info = outputs.inference_info(outputs.header(3, 4, 'left'), result, decode_ms=1.5,
                                  point_cloud_ms=2.5, total_ms=20.0, dropped_frames=7)
    received = serialization.deserialize_message(serialize(info),
                                                 generated.StereoInferenceInfo)
    assert (received.network_width, received.network_height, received.scale) == (160, 96, 0.5)
    assert (received.iterations, received.pgcp_injections) == (8, 3)
    assert (received.device, received.precision) == ('cpu', 'fp32')
    assert (received.inference_ms, received.total_ms, received.dropped_frames) == (12.5, 20.0, 7)
    assert received.header.stamp.sec == 3


@pytest.mark.parametrize('text, expected', [
    ('bgr8; jpeg compressed bgr8', ('bgr8', 'jpeg', True)),
    ('rgb8; png compressed rgb8', ('rgb8', 'png', False)),
    ('mono16; png compressed ', ('mono16', 'png', True)),
    ('jpeg', ('', 'jpeg', True)),
])
def test_compressed_formats_parse_as_image_transport_writes_them(text, expected):
    from wave_stereo_ros.pipeline.image_codec import parse_compressed_format

    assert parse_compressed_format(text) == expected


def compressed(data, format_text):
    from types import SimpleNamespace

    return SimpleNamespace(format=format_text, data=np.asarray(data, np.uint8).reshape(-1))


def test_compressed_png_and_jpeg_decode_to_rgb_in_8_and_16_bit():
    import cv2

    from wave_stereo_ros.pipeline.image_codec import compressed_image_message, decode_image
    from wave_stereo_ros.pipeline.outputs import header

    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    png = compressed_image_message(header(1, 2, 'cam'), rgb, 'png')
    assert png.format == 'rgb8; png compressed bgr8'
    np.testing.assert_array_equal(decode_image(png), rgb)  # lossless, channel order kept
    smooth = np.repeat(np.linspace(0, 255, 30, dtype=np.uint8)[None, :, None], 20, 0)
    jpeg = compressed_image_message(header(1, 2, 'cam'), np.repeat(smooth, 3, 2), 'jpeg')
    assert np.abs(decode_image(jpeg).astype(int) - smooth).max() <= 3
    stored_rgb = compressed(cv2.imencode('.png', rgb)[1], 'rgb8; png compressed rgb8')
    np.testing.assert_array_equal(decode_image(stored_rgb), rgb)  # RGB bytes kept as RGB
    mono16 = (rgb[..., 0].astype(np.uint16) * 257)
    decoded = decode_image(compressed(cv2.imencode('.png', mono16)[1], 'mono16; png compressed'))
    np.testing.assert_array_equal(decoded, np.repeat(rgb[..., :1], 3, 2))


@pytest.mark.parametrize('format_text, data, text, kind', [
    ('bgr8; jpeg compressed bgr8', b'\xff\xd8\xff\xe0 truncated', 'does not decode', 'payload'),
    ('bgr8; jpeg compressed bgr8', b'', 'does not decode', 'payload'),
    ('bgr8; tiff compressed bgr8', b'II*\x00', 'names no codec of', 'encoding'),
])
def test_corrupt_or_unknown_compressed_images_are_refused_by_kind(format_text, data, text, kind):
    from wave_stereo_ros.pipeline.image_codec import decode_image

    with pytest.raises(InputError, match=text) as refused:
        decode_image(compressed(np.frombuffer(data, np.uint8), format_text), 'left')
    assert refused.value.kind == kind and str(refused.value).startswith('left: ')


def test_the_type_store_is_built_on_first_use_not_at_import():
    import subprocess
    import sys

    code = (
        "from wave_stereo_ros.pipeline import typestore\n"
        "def missing(name):\n"
        "    raise FileNotFoundError(name + '.msg not found')\n"
        "typestore._message_definition = missing\n"
        "from wave_stereo_ros.pipeline import bagio, image_codec, outputs, stereo_set, sync\n"
        "print('imported')\n"
        "typestore.message_class('sensor_msgs/msg/Image')\n")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.stdout.strip() == 'imported', result.stderr
    assert 'FileNotFoundError: StereoInferenceInfo.msg not found' in result.stderr


@pytest.mark.parametrize('frame_id', ['', 'l', 'left_optical_frame', 'f' * 5000])
@pytest.mark.parametrize('height,width', [(1, 1), (3, 5), (4, 6), (7, 3)])
def test_fast_serialisation_equals_rosbags_own(frame_id, height, width):
    """The pixels framed in place, or spliced in, give rosbags' very bytes."""
    from wave_stereo_ros.pipeline import typestore
    camera = stereo_camera()
    small = StereoCamera(**{**camera.__dict__, 'width': width, 'height': height})
    rng = np.random.default_rng(height * width)
    disparity = rng.uniform(1.0, 80.0, (height, width)).astype(np.float32)
    msg_header = outputs.header(3, 4, frame_id)
    planes = built_planes(disparity, small, outputs.DisparityRange(0.0, 64.0), color=True,
                          point_cloud=True,
                          rgb=rng.integers(0, 255, (height, width, 3), dtype=np.uint8))
    depth = planes.depth
    built_in_place = [planes.disparity_message(msg_header),
                      outputs.depth_image(msg_header, depth, '32FC1'),
                      planes.cloud_message(msg_header), planes.color_message(msg_header)]
    copied = [image_message(msg_header, rng.integers(0, 255, (height, width), dtype=np.uint8),
                            'mono8'),
              outputs.depth_image(msg_header, depth, '16UC1')]
    fits = len(frame_id) < typestore.HEAD_ROOM
    for index, message in enumerate(built_in_place + copied):
        expected = bytes(typestore.typestore().serialize_cdr(message, message.__msgtype__))
        assert serialize(message) == expected
        view = typestore.serialized_view(message)
        assert bytes(view) == expected
        pixels = (message.image if hasattr(message, 'image') else message).data
        # Only pixels built in a payload_array, under a head that fits its room, are not copied.
        assert np.shares_memory(np.frombuffer(view, np.uint8), pixels) == (
            fits and index < len(built_in_place))


def test_a_slice_of_a_payload_array_is_copied_not_framed():
    from wave_stereo_ros.pipeline import typestore
    pixels = typestore.payload_array((4, 6), np.float32)
    pixels[:] = np.arange(24, dtype=np.float32).reshape(4, 6)
    message = image_message(outputs.header(1, 2, 'f'), pixels[1:], '32FC1')
    view = typestore.serialized_view(message)
    assert bytes(view) == bytes(typestore.typestore().serialize_cdr(message, message.__msgtype__))
    assert not np.shares_memory(np.frombuffer(view, np.uint8), pixels)


def test_process_tuning_sets_the_allocator_and_opencv_threads():
    import cv2

    from wave_stereo_ros.pipeline import process_tuning
    threads = cv2.getNumThreads()
    try:
        # This package's machines run glibc, where mallopt accepts both thresholds.
        assert process_tuning.tune_for_frame_pipeline() is True
        assert cv2.getNumThreads() == 1
    finally:
        cv2.setNumThreads(threads)


def test_range_masks_and_fills_match_numpys_semantics():
    from wave_stereo_ros.pipeline.masks import fill_invalid, in_range
    values = np.array([[np.nan, -1.0, 0.0, 2.5], [3.0, np.inf, 1.0, -np.inf]], np.float32)
    valid = in_range(values, 0.0, 3.0)
    with np.errstate(invalid='ignore'):
        expected = (values >= 0.0) & (values <= 3.0)  # NaN compares false
    assert valid.dtype == np.uint8 and np.array_equal(valid == 255, expected)
    for value in (np.nan, -1.0, -2.0):  # each value its own constant, NaN included
        filled = fill_invalid(values.copy(), valid, value)
        np.testing.assert_array_equal(filled, np.where(expected, values, np.float32(value)))
    into = np.full(values.shape, 7, np.uint8)
    assert in_range(values, 0.0, 3.0, out=into) is into and np.array_equal(into, valid)
    index = np.array([[3, 7], [9, 254]], np.uint8)
    assert fill_invalid(index, np.array([[255, 0], [0, 255]], np.uint8), 255).tolist() == [
        [3, 255], [255, 254]]


@pytest.mark.parametrize('rows, row_bytes', [(720, 5120), (1, 5120), (7, 10**7), (481, 2564)])
def test_row_bands_cover_every_row_once_in_cache_sized_bands(rows, row_bytes):
    from wave_stereo_ros.pipeline.row_bands import BAND_BYTES, row_bands
    bands = row_bands(rows, row_bytes)
    assert np.concatenate([np.arange(rows)[band] for band in bands]).tolist() == list(range(rows))
    largest = max(band.stop - band.start for band in bands)
    assert largest == 1 if row_bytes > BAND_BYTES else largest * row_bytes <= BAND_BYTES


def test_planes_built_in_bands_and_on_two_threads_equal_the_whole_frame_at_once(monkeypatch):
    """Band edges must not show, nor which thread built a band: the same bytes either way."""
    from concurrent.futures import ThreadPoolExecutor

    from wave_stereo_ros.pipeline import row_bands
    height, width = 97, 131  # bands of 3 rows below, with a short last one
    camera = StereoCamera(**{**stereo_camera(cx_right=CX - 7.0).__dict__, 'width': width,
                             'height': height})
    rng = np.random.default_rng(3)
    disparity = rng.uniform(-20.0, 260.0, (height, width)).astype(np.float32)
    disparity[rng.random((height, width)) < 0.2] = np.nan
    rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    confidence = rng.uniform(0.0, 1.0, (height, width)).astype(np.float32)
    header = outputs.header(1, 2, 'left_optical')

    def build(pool=None):
        built = []
        for color in (rgb, None):
            for decimation in (1, 3):
                planes = outputs.FramePlanes(
                    disparity, SEARCH, camera, depth=True, color=True, point_cloud=True,
                    rgb=color, decimation=decimation, min_depth=0.3, max_depth=4.0,
                    confidence=confidence)
                planes.build(pool)
                planes.build_cloud()
                message = planes.disparity_message(header)
                built += [message.image.data.tobytes(), message.valid_window,
                          planes.depth.tobytes(), planes.color.tobytes(),
                          planes.confidence.tobytes(),
                          np.asarray(planes.cloud_message(header).data).tobytes()]
        return built

    monkeypatch.setattr(row_bands, 'BAND_BYTES', 3 * width * 4)
    assert len(row_bands.row_bands(height, width * 4)) == 33
    in_bands = build()
    with ThreadPoolExecutor(max_workers=1) as pool:
        assert build(pool) == in_bands
    monkeypatch.setattr(row_bands, 'BAND_BYTES', 10**9)
    assert build() == in_bands


def test_depth_cloud_and_color_share_the_disparity_images_validity():
    """Invalid in the DisparityImage (outside the search range, or NaN) is invalid everywhere.

    Depth and cloud points also drop d' <= 0 and depths outside the limits.
    """
    camera = stereo_camera(cx_right=CX - 4.0)  # d' = d − 4
    disparity = np.full((HEIGHT, WIDTH), 54.0, np.float32)  # d' 50: Z = 1 m
    disparity[0, :10] = 200.0  # beyond max_disparity 192 (Z would be 0.26 m)
    disparity[1, :10] = -1.0  # below min_disparity 0
    disparity[2, :10] = np.nan
    disparity[3, :10] = 2.0  # a valid disparity whose d' is −2: no depth
    disparity[4, :10] = 14.0  # d' 10: Z = 5 m, beyond max_depth
    planes = built_planes(disparity, camera, depth=True, color=True, point_cloud=True,
                          max_depth=3.0)
    image = planes.disparity_message(outputs.header(0, 0, 'f')).image.data.view(
        np.float32).reshape(HEIGHT, WIDTH)
    valid = image >= planes.min_disparity
    assert not valid[:3, :10].any() and valid[3:].all() and valid[:, 10:].all()
    assert (image[:3, :10] == planes.min_disparity - 1.0).all()
    depth_valid = np.isfinite(planes.depth)
    assert not depth_valid[:5, :10].any() and depth_valid[5:].all()
    np.testing.assert_allclose(planes.depth[depth_valid], 1.0, rtol=1e-6)
    points = planes.cloud.reshape(HEIGHT, WIDTH, 3)
    np.testing.assert_array_equal(np.isfinite(points).all(axis=2), depth_valid)
    black = (planes.color == 0).all(axis=2)
    np.testing.assert_array_equal(black, ~valid)


def test_codecs_are_generated_when_prepared_not_on_first_use():
    import subprocess
    import sys
    script = (
        'from wave_stereo_ros.pipeline import typestore as t\n'
        'assert t.POINT_CLOUD2 not in t.typestore().cache\n'
        't.prepare_codecs([t.POINT_CLOUD2, t.DISPARITY_IMAGE])\n'
        'assert {t.POINT_CLOUD2, t.DISPARITY_IMAGE, t.IMAGE} <= set(t.typestore().cache)\n'
        'assert t.CAMERA_INFO not in t.typestore().cache\n')
    subprocess.run([sys.executable, '-c', script], check=True)


def test_freezing_start_up_objects_keeps_collecting_later_garbage():
    import subprocess
    import sys
    script = (
        'import gc, weakref\n'
        'from wave_stereo_ros.pipeline.process_tuning import freeze_startup_objects\n'
        'frozen = freeze_startup_objects()\n'
        'assert frozen == gc.get_freeze_count() > 1000, frozen\n'
        'class Node: pass\n'
        'a, b = Node(), Node(); a.other, b.other = b, a; alive = weakref.ref(a)\n'
        'del a, b\n'
        'assert alive() is not None\n'
        'gc.collect()\n'
        'assert alive() is None\n'
        'assert gc.get_freeze_count() == frozen\n')
    subprocess.run([sys.executable, '-c', script], check=True)


def test_output_settings_default_to_the_settings_and_build_from_them():
    from wave_stereo_ros.pipeline.stereo_set import OutputSettings
    from wave_stereo_ros.settings import DEFAULTS

    default = OutputSettings()
    assert (default.max_depth, default.min_depth, default.depth_encoding) == (
        DEFAULTS['point_cloud.max_depth'], DEFAULTS['point_cloud.min_depth'],
        DEFAULTS['depth.encoding'])
    built = OutputSettings.from_settings(
        {**DEFAULTS, 'point_cloud.max_depth': 20.0, 'publish_point_cloud': False}, depth=True)
    assert (built.max_depth, built.point_cloud, built.depth) == (20.0, False, True)
    with pytest.raises(ValueError, match="depth.encoding must be one of 32FC1, 16UC1"):
        outputs.depth_image(outputs.header(0, 0, 'f'), np.zeros((2, 2), np.float32), '8UC1')
