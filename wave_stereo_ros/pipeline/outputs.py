"""Builders for every message the pipeline publishes, as rosbags dataclasses.

Disparity convention: the engine returns raw disparity d = xL − xR in pixels, NaN where
invalid. Published DisparityImages carry d' = d − (cx_left − cx_right), as
stereo_image_proc does, so that Z = f·T/d' holds for consumers; min_disparity,
max_disparity and the invalid value are in the same d' units.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .camera_model import StereoCamera
from .image_codec import image_message
from .masks import fill_invalid, in_range
from .row_bands import row_bands
from .typestore import CAMERA_INFO, INFERENCE_INFO, message_class, payload_array

DELTA_D = 1.0 / 16.0
"""Disparity step reported in DisparityImage.delta_d.

The network regresses continuous disparity; 1/16 px is stereo_image_proc's sub-pixel step,
so consumers that derive depth resolution from delta_d behave as they do with it.
"""


def header(stamp_sec: int, stamp_nanosec: int, frame_id: str):
    """Return a rosbags std_msgs/Header."""
    time = message_class('builtin_interfaces/msg/Time')(sec=int(stamp_sec),
                                                         nanosec=int(stamp_nanosec))
    return message_class('std_msgs/msg/Header')(stamp=time, frame_id=str(frame_id))


def copy_header(source):
    """Copy any header-like object (rclpy or rosbags) into a rosbags Header."""
    return header(source.stamp.sec, source.stamp.nanosec, source.frame_id)


@dataclass(frozen=True)
class DisparityRange:
    """Raw disparity search range [minimum, maximum] in pixels (d = xL − xR)."""

    minimum: float
    maximum: float


def adjusted_disparity(disparity: np.ndarray, camera: StereoCamera, out=None) -> np.ndarray:
    """Raw disparity to the published d' = d − (cx_left − cx_right)."""
    return np.subtract(disparity, np.float32(camera.cx_offset), out=out, dtype=np.float32)


def valid_window(valid: np.ndarray):
    """Bounding box of a uint8 validity mask's non-zero pixels as a RegionOfInterest.

    All zero when no pixel is valid.
    """
    x, y, width, height = cv2.boundingRect(valid)
    return message_class('sensor_msgs/msg/RegionOfInterest')(
        x_offset=x, y_offset=y, height=height, width=width, do_rectify=False)


def disparity_image(msg_header, disparity: np.ndarray, camera: StereoCamera,
                    search_range: DisparityRange):
    """Build the stereo_msgs/DisparityImage for raw disparity `disparity` (NaN = invalid).

    Pixels outside the search range count as invalid too; invalid pixels are written as
    min_disparity − 1, below the valid range, as the message definition asks.
    """
    image = payload_array(disparity.shape, np.float32)
    valid = np.empty(disparity.shape, np.uint8)
    min_disparity = search_range.minimum - camera.cx_offset
    max_disparity = search_range.maximum - camera.cx_offset
    invalid = np.float32(min_disparity - 1.0)
    for band in _bands(disparity):
        adjusted_disparity(disparity[band], camera, out=image[band])
        in_range(image[band], min_disparity, max_disparity, out=valid[band])
        fill_invalid(image[band], valid[band], invalid)
    window = valid_window(valid)
    return message_class('stereo_msgs/msg/DisparityImage')(
        header=msg_header, image=image_message(msg_header, image, '32FC1'),
        f=camera.fx, t=camera.baseline, valid_window=window,
        min_disparity=float(min_disparity), max_disparity=float(max_disparity),
        delta_d=DELTA_D)


def _bands(plane: np.ndarray) -> list:
    """Row bands of a float32 plane's shape (see row_bands)."""
    return row_bands(plane.shape[0], plane.shape[1] * 4)


def _point_fields(with_color: bool):
    field = message_class('sensor_msgs/msg/PointField')
    names = ('x', 'y', 'z', 'rgb') if with_color else ('x', 'y', 'z')
    return [field(name=name, offset=4 * index, datatype=field.FLOAT32, count=1)
            for index, name in enumerate(names)]


def frame_depth(disparity: np.ndarray, camera: StereoCamera, *, min_depth: float = 0.0,
                max_depth: float = float('inf')) -> np.ndarray:
    """Return the left view's depth z = f·T/d' for raw disparity, NaN where invalid.

    A pixel whose disparity is invalid or whose depth is outside [min_depth, max_depth] is
    NaN. The depth image and the point cloud share it, so a frame computes it once.
    """
    depth = payload_array(disparity.shape, np.float32)
    for band in _bands(disparity):
        camera.depth_from_disparity(adjusted_disparity(disparity[band], camera), min_depth,
                                    max_depth, out=depth[band])
    return depth


def point_cloud(msg_header, depth: np.ndarray, camera: StereoCamera, *,
                rgb: np.ndarray | None = None, decimation: int = 1):
    """Build an organised sensor_msgs/PointCloud2 in the left optical frame.

    `depth` is :func:`frame_depth`. The cloud is (H/decimation)×(W/decimation), x right,
    y down, z forward, in metres if the baseline is; its invalid points are NaN, so is_dense
    is false. With `rgb` (the left H×W×3 uint8 image) each point gets a packed float32
    0x00RRGGBB colour.
    """
    z = depth[::decimation, ::decimation]
    x_per_z, y_per_z = camera.rays(z.shape, decimation)
    if rgb is not None:
        rgb = rgb[::decimation, ::decimation]
    # Built where serialized_view() frames it in place.
    cloud = payload_array((*z.shape, 3 if rgb is None else 4), np.float32)
    for band in _bands(z):
        z_band = z[band]
        planes = [z_band * x_per_z[None, :], z_band * y_per_z[band, None], z_band]
        if rgb is not None:
            # The packed float 0x00RRGGBB is, as little-endian bytes, B, G, R, 0.
            bgr0 = cv2.cvtColor(np.ascontiguousarray(rgb[band]),
                                cv2.COLOR_RGB2BGRA).view(np.uint32)[..., 0]
            np.bitwise_and(bgr0, np.uint32(0x00FFFFFF), out=bgr0)
            planes.append(bgr0.view(np.float32))
        cv2.merge(planes, dst=cloud[band])  # interleaves x, y, z(, rgb) in one pass
    rows, cols = cloud.shape[:2]
    point_step = 4 * cloud.shape[2]
    return message_class('sensor_msgs/msg/PointCloud2')(
        header=msg_header, height=rows, width=cols, fields=_point_fields(rgb is not None),
        is_bigendian=False, point_step=point_step, row_step=point_step * cols,
        data=cloud.reshape(-1).view(np.uint8), is_dense=False)


def _turbo_rgb_with_black_top():
    """Turbo as a 256-entry RGB table for cv2.applyColorMap, its last entry black for invalid."""
    table = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None],
                              cv2.COLORMAP_TURBO)[..., ::-1].copy()
    table[INVALID_COLOUR_INDEX] = 0
    return table


INVALID_COLOUR_INDEX = 255
"""Valid disparities map to turbo's entries 0..254; this one is black."""
_COLOUR_TABLE = _turbo_rgb_with_black_top()


def color_image(msg_header, disparity: np.ndarray, search_range: DisparityRange):
    """Colourise raw disparity (turbo, near = warm) as rgb8 for rqt/rviz; invalid is black."""
    low, high = search_range.minimum, search_range.maximum
    scale = (INVALID_COLOUR_INDEX - 1) / max(high - low, 1e-6)
    rgb = payload_array((*disparity.shape, 3), np.uint8)
    for band in _bands(disparity):
        # Rounds and saturates to uint8; valid values are >= low, so the absolute value is moot.
        index = cv2.convertScaleAbs(disparity[band], alpha=scale, beta=-low * scale)
        # Invalid pixels: OR with 255 is INVALID_COLOUR_INDEX.
        cv2.bitwise_or(index, cv2.bitwise_not(in_range(disparity[band], low, high)), dst=index)
        cv2.applyColorMap(index, _COLOUR_TABLE, dst=rgb[band])
    return image_message(msg_header, rgb, 'rgb8')


def confidence_image(msg_header, confidence: np.ndarray):
    """Wrap the engine's [0, 1] confidence as a 32FC1 image."""
    return image_message(msg_header, confidence.astype(np.float32, copy=False), '32FC1')


def inference_info(msg_header, result, *, decode_ms: float, point_cloud_ms: float,
                   total_ms: float, dropped_frames: int):
    """Build the StereoInferenceInfo that accompanies one DisparityImage.

    `result` is the engine's StereoResult; its timings_ms['total'] is the inference time.
    """
    network_height, network_width = result.network_size
    return message_class(INFERENCE_INFO)(
        header=msg_header, network_width=int(network_width), network_height=int(network_height),
        scale=float(result.scale), iterations=int(result.iterations),
        pgcp_injections=int(result.pgcp_injections), device=str(result.device),
        precision=str(result.precision), decode_ms=float(decode_ms),
        inference_ms=float(result.timings_ms.get('total', 0.0)),
        point_cloud_ms=float(point_cloud_ms), total_ms=float(total_ms),
        dropped_frames=int(dropped_frames))


DEPTH_ENCODINGS = ('32FC1', '16UC1')
"""REP 118 depth images: metres as float with NaN invalid, or millimetres with 0 invalid."""


def depth_image(msg_header, depth: np.ndarray, encoding: str):
    """Build a REP 118 depth image (left camera, input size) from :func:`frame_depth`.

    Invalid pixels (NaN) stay NaN in 32FC1 (metres, if the baseline is) and are 0 in 16UC1
    (millimetres, where depths beyond 65.535 m are invalid too).
    """
    if encoding not in DEPTH_ENCODINGS:
        raise ValueError(f'depth encoding must be one of {DEPTH_ENCODINGS}, got {encoding!r}')
    if encoding == '32FC1':
        return image_message(msg_header, depth, '32FC1')
    with np.errstate(invalid='ignore'):
        millimetres = np.rint(depth * 1000.0)
        valid = millimetres <= np.iinfo(np.uint16).max
    return image_message(msg_header, np.where(valid, millimetres, 0).astype(np.uint16), '16UC1')


def camera_info_copy(msg_header, info):
    """Copy a CameraInfo (rclpy or rosbags) into a rosbags one with ``msg_header``.

    depth/camera_info is the left camera's: depth images are registered to the left view.
    """
    roi = info.roi
    return message_class(CAMERA_INFO)(
        header=msg_header, height=int(info.height), width=int(info.width),
        distortion_model=str(info.distortion_model), d=np.asarray(info.d, np.float64),
        k=np.asarray(info.k, np.float64), r=np.asarray(info.r, np.float64),
        p=np.asarray(info.p, np.float64), binning_x=int(info.binning_x),
        binning_y=int(info.binning_y),
        roi=message_class('sensor_msgs/msg/RegionOfInterest')(
            x_offset=int(roi.x_offset), y_offset=int(roi.y_offset), height=int(roi.height),
            width=int(roi.width), do_rectify=bool(roi.do_rectify)))
