"""Builders for every message the pipeline publishes, as rosbags dataclasses.

Disparity convention: the engine returns raw disparity d = xL − xR in pixels, NaN where
invalid. Published DisparityImages carry d' = d − (cx_left − cx_right), as
stereo_image_proc does, so that Z = f·T/d' holds for consumers; min_disparity,
max_disparity and the invalid value are in the same d' units.
"""

from concurrent.futures import Executor
from dataclasses import dataclass

import cv2
import numpy as np

from ..settings import check
from .camera_model import StereoCamera
from .image_codec import image_message
from .masks import fill_where, in_range
from .row_bands import row_bands
from .typestore import (
    CAMERA_INFO,
    DISPARITY_IMAGE,
    INFERENCE_INFO,
    POINT_CLOUD2,
    message_class,
    payload_array,
)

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


def valid_window(valid: np.ndarray):
    """Bounding box of a uint8 validity mask's non-zero pixels as a RegionOfInterest.

    All zero when no pixel is valid.
    """
    x, y, width, height = cv2.boundingRect(valid)
    return message_class('sensor_msgs/msg/RegionOfInterest')(
        x_offset=x, y_offset=y, height=height, width=width, do_rectify=False)


def _point_fields(with_color: bool):
    field = message_class('sensor_msgs/msg/PointField')
    names = ('x', 'y', 'z', 'rgb') if with_color else ('x', 'y', 'z')
    return [field(name=name, offset=4 * index, datatype=field.FLOAT32, count=1)
            for index, name in enumerate(names)]


def _turbo_rgb_with_black_top():
    """Turbo as a 256-entry RGB table for cv2.applyColorMap, its last entry black for invalid."""
    table = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None],
                              cv2.COLORMAP_TURBO)[..., ::-1].copy()
    table[INVALID_COLOR_INDEX] = 0
    return table


INVALID_COLOR_INDEX = 255
"""Valid disparities map to turbo's entries 0..254; this one is black."""
_COLOR_TABLE = _turbo_rgb_with_black_top()


class FramePlanes:
    """The pixels of one frame's disparity, depth, color and cloud, built band by band.

    :meth:`build` works through the frame in bands of rows (pipeline/row_bands.py). For each
    band it subtracts the cx offset from the raw disparity once, giving d', makes one range
    test of d' (the validity mask) and fills the invalid pixels; then, while the band is in
    the core's cache, it computes the band's depth from that d' and mask and its color from
    d'. So every output shares one read of the disparity, one subtraction and one range
    test (why: docs/performance.md). It also copies the band of the engine's confidence,
    given one, so that it too is framed in place. Given a pool, it builds the bands on two
    threads (NumPy and OpenCV release the interpreter lock). :meth:`build_cloud` then makes
    the cloud from the depth.

    The planes share one validity. A pixel is valid where its raw disparity lies in the
    search range; its depth and cloud point also need d' > 0 and a depth within
    [min_depth, max_depth], and are NaN otherwise. In the DisparityImage an invalid pixel is
    min_disparity − 1, below the valid range, as the message definition asks; in the color
    image (turbo, near = warm) it is black.

    Without a `camera` only the disparity's validity and color are built, with no cx offset
    (raw disparity, as evaluation pictures want); depth and cloud need one.
    The planes lie where serialized_view() frames them in place (typestore.payload_array).
    """

    def __init__(self, disparity: np.ndarray, search_range: DisparityRange,
                 camera: StereoCamera | None = None, *, depth: bool = False,
                 color: bool = False, point_cloud: bool = False,
                 rgb: np.ndarray | None = None, decimation: int = 1, min_depth: float = 0.0,
                 max_depth: float = float('inf'), confidence: np.ndarray | None = None):
        if camera is None and (depth or point_cloud):
            raise ValueError('depth and point cloud need the stereo camera')
        self.camera = camera
        self._raw = disparity
        cx_offset = camera.cx_offset if camera is not None else 0.0
        self._cx_offset = np.float32(cx_offset)
        self.min_disparity = search_range.minimum - cx_offset
        self.max_disparity = search_range.maximum - cx_offset
        self._color_scale = (INVALID_COLOR_INDEX - 1) / max(
            search_range.maximum - search_range.minimum, 1e-6)
        self._depth_limits = (min_depth, max_depth)
        shape = disparity.shape
        self.image = payload_array(shape, np.float32)
        self.valid = np.empty(shape, np.uint8)
        self.depth = payload_array(shape, np.float32) if depth or point_cloud else None
        self.color = payload_array((*shape, 3), np.uint8) if color else None
        self._engine_confidence = confidence
        self.confidence = None if confidence is None else payload_array(shape, np.float32)
        self.cloud = None
        if point_cloud:
            # An organised cloud of every decimation-th row and column.
            rows, cols = (-(-size // decimation) for size in shape)
            self._rays = camera.rays((rows, cols), decimation)
            self._rgb = rgb
            self._decimation = decimation
            self.cloud = payload_array((rows, cols, 3 if rgb is None else 4), np.float32)

    def _bands(self) -> list:
        """Row bands of the frame (see row_bands)."""
        return row_bands(self._raw.shape[0], self._raw.shape[1] * 4)

    def build(self, pool: Executor | None = None) -> None:
        """Build the disparity, depth, color and confidence planes; with a `pool`, on two threads.

        The pool's thread builds every other band while this one builds the rest.
        """
        bands = self._bands()
        if pool is None:
            self._build_bands(bands)
            return
        other_bands = pool.submit(self._build_bands, bands[1::2])
        self._build_bands(bands[::2])
        other_bands.result()

    def _build_bands(self, bands) -> None:
        for band in bands:
            image = np.subtract(self._raw[band], self._cx_offset, out=self.image[band])
            valid = in_range(image, self.min_disparity, self.max_disparity,
                             out=self.valid[band])
            invalid = cv2.bitwise_not(valid)
            fill_where(image, invalid, np.float32(self.min_disparity - 1.0))
            if self.depth is not None:
                # Invalid pixels hold min_disparity − 1 now; `valid` makes their depth NaN.
                self.camera.depth_from_disparity(image, *self._depth_limits,
                                                 out=self.depth[band], valid=valid)
            if self.color is not None:
                # Rounds and saturates to uint8 (valid d' >= min_disparity, so the absolute
                # value is moot); OR with 255 makes invalid pixels INVALID_COLOR_INDEX.
                index = cv2.convertScaleAbs(image, alpha=self._color_scale,
                                            beta=-self.min_disparity * self._color_scale)
                cv2.bitwise_or(index, invalid, dst=index)
                cv2.applyColorMap(index, _COLOR_TABLE, dst=self.color[band])
            if self.confidence is not None:
                np.copyto(self.confidence[band], self._engine_confidence[band])

    def build_cloud(self) -> None:
        """Build the cloud's points from the depth, which :meth:`build` must have finished."""
        for band in self._bands():
            self._build_cloud_rows(band)

    def _build_cloud_rows(self, band: slice) -> None:
        """Write the cloud points of the decimated rows that fall in `band`."""
        step = self._decimation
        first = -(-band.start // step) * step
        if first >= band.stop:
            return
        rows = slice(first // step, -(-band.stop // step))
        z = self.depth[first:band.stop:step, ::step]
        x_per_z, y_per_z = self._rays
        planes = [z * x_per_z[None, :], z * y_per_z[rows, None], z]
        if self._rgb is not None:
            # The packed float 0x00RRGGBB is, as little-endian bytes, B, G, R, 0.
            rgb = np.ascontiguousarray(self._rgb[first:band.stop:step, ::step])
            bgr0 = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGRA).view(np.uint32)[..., 0]
            np.bitwise_and(bgr0, np.uint32(0x00FFFFFF), out=bgr0)
            planes.append(bgr0.view(np.float32))
        cv2.merge(planes, dst=self.cloud[rows])  # interleaves x, y, z(, rgb) in one pass

    def disparity_message(self, msg_header):
        """Return the stereo_msgs/DisparityImage of d' (it needs the camera: f and T)."""
        return message_class(DISPARITY_IMAGE)(
            header=msg_header, image=image_message(msg_header, self.image, '32FC1'),
            f=self.camera.fx, t=self.camera.baseline, valid_window=valid_window(self.valid),
            min_disparity=float(self.min_disparity), max_disparity=float(self.max_disparity),
            delta_d=DELTA_D)

    def cloud_message(self, msg_header):
        """Return the organised sensor_msgs/PointCloud2 in the left optical frame.

        x right, y down, z forward, in metres if the baseline is; invalid points are NaN, so
        is_dense is false. With `rgb` (the left H×W×3 uint8 image) each point has a packed
        float32 0x00RRGGBB color.
        """
        rows, cols, channels = self.cloud.shape
        point_step = 4 * channels
        return message_class(POINT_CLOUD2)(
            header=msg_header, height=rows, width=cols, fields=_point_fields(channels == 4),
            is_bigendian=False, point_step=point_step, row_step=point_step * cols,
            data=self.cloud.reshape(-1).view(np.uint8), is_dense=False)

    def color_message(self, msg_header):
        """Return the colorized disparity as an rgb8 image for rqt/rviz."""
        return image_message(msg_header, self.color, 'rgb8')

    def confidence_message(self, msg_header):
        """Return the engine's [0, 1] confidence as a 32FC1 image."""
        return image_message(msg_header, self.confidence, '32FC1')


def disparity_image(msg_header, disparity: np.ndarray, camera: StereoCamera,
                    search_range: DisparityRange):
    """Build the stereo_msgs/DisparityImage alone for raw disparity (NaN = invalid)."""
    planes = FramePlanes(disparity, search_range, camera)
    planes.build()
    return planes.disparity_message(msg_header)


def color_image(msg_header, disparity: np.ndarray, search_range: DisparityRange):
    """Colorize raw disparity alone (turbo, near = warm) as rgb8; invalid is black."""
    planes = FramePlanes(disparity, search_range, color=True)
    planes.build()
    return planes.color_message(msg_header)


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


def depth_image(msg_header, depth: np.ndarray, encoding: str):
    """Build a REP 118 depth image (left camera, input size) from a FramePlanes' ``depth``.

    Invalid pixels (NaN) stay NaN in 32FC1 (metres, if the baseline is) and are 0 in 16UC1
    (millimetres, where depths beyond 65.535 m are invalid too).
    """
    check('depth.encoding', encoding)  # one of settings.DEPTH_ENCODINGS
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
