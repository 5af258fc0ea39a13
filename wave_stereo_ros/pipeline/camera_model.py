"""The rectified stereo camera model, from a pair of sensor_msgs/CameraInfo.

It follows image_geometry's StereoCameraModel: f, cx, cy from the left projection matrix and
the baseline T = −P_right[0,3] / P_right[0,0]; the published (cx-adjusted) disparity d'
reprojects to Z = fx·T/d', X = (u−cx)·Z/fx, Y = (v−cy)·Z/fy in the left optical frame.

Every number that reaches a published message is checked here: a camera_info with a NaN or
infinite entry, or one whose values overflow the messages' float32 fields, is refused with
the field and camera named, so no output can carry a non-finite f, T or disparity range.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import CALIBRATION, IMAGE_SIZE, InputError
from .masks import fill_invalid, in_range

_RELATIVE_TOLERANCE = 1e-3
_MATRIX_FIELDS = {'k': 9, 'r': 9, 'p': 12}


def _check_finite(info, side: str) -> None:
    """Refuse missing, mis-sized or non-finite K, R, P and D entries, naming the first."""
    for field, size in (*_MATRIX_FIELDS.items(), ('d', None)):
        values = np.asarray(getattr(info, field), dtype=np.float64).reshape(-1)
        if size is not None and values.size != size:
            raise InputError(f'{side} camera_info {field.upper()} has {values.size} entries, '
                             f'not {size}', CALIBRATION)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise InputError(
                f'{side} camera_info {field.upper()}[{bad[0]}] is {values[bad[0]]}: every '
                'calibration entry must be finite; republish the calibration', CALIBRATION)


def _projection(info, side: str) -> np.ndarray:
    _check_finite(info, side)
    projection = np.asarray(info.p, dtype=np.float64).reshape(3, 4)
    if not np.any(projection):
        raise InputError(
            f'{side} camera_info has an all-zero P: the camera is not calibrated; '
            'calibrate it (camera_calibration) and publish rectified camera_info', CALIBRATION)
    if projection[0, 0] <= 0 or projection[1, 1] <= 0:
        raise InputError(f'{side} camera_info P has non-positive focal length '
                         f'(fx={projection[0, 0]}, fy={projection[1, 1]})', CALIBRATION)
    return projection


def _check_representable(values: dict) -> None:
    """Refuse calibrations whose derived values overflow float32 (the messages' type)."""
    with np.errstate(over='ignore'):
        for label, value in values.items():
            if not np.isfinite(np.float32(value)):
                raise InputError(
                    f'camera_info gives {label} = {value:g}, which does not fit the output '
                    'messages\' float32 fields; check the units of P', CALIBRATION)


@dataclass(frozen=True)
class StereoCamera:
    """Intrinsics and baseline of a rectified pair, checked for consistency."""

    width: int
    height: int
    fx: float
    fy: float
    cx_left: float
    cx_right: float
    cy: float
    baseline: float

    @classmethod
    def from_camera_infos(cls, left_info, right_info) -> 'StereoCamera':
        """Build the model, raising InputError for missing or inconsistent calibration."""
        left, right = _projection(left_info, 'left'), _projection(right_info, 'right')
        sizes = (int(left_info.width), int(left_info.height),
                 int(right_info.width), int(right_info.height))
        if sizes[:2] != sizes[2:]:
            raise InputError(
                f'left camera_info is {sizes[0]}x{sizes[1]} but right is {sizes[2]}x{sizes[3]}; '
                'both must describe the same rectified resolution', IMAGE_SIZE)
        if min(sizes) <= 0:
            raise InputError(f'camera_info has no image size ({sizes[0]}x{sizes[1]}); '
                             'set width and height in the calibration', CALIBRATION)
        for label, (a, b) in {'fx': (left[0, 0], right[0, 0]), 'fy': (left[1, 1], right[1, 1]),
                              'cy': (left[1, 2], right[1, 2])}.items():
            if abs(a - b) > _RELATIVE_TOLERANCE * max(abs(a), abs(b), 1.0):
                raise InputError(
                    f'left and right camera_info disagree on {label} ({a} vs {b}): the pair '
                    'is not rectified together; publish the rectified P of one stereo '
                    'calibration', CALIBRATION)
        with np.errstate(over='ignore', divide='ignore'):
            baseline = -right[0, 3] / right[0, 0]
        if not (np.isfinite(baseline) and baseline > 0):
            raise InputError(
                f'non-positive baseline T = -P_right[0,3]/P_right[0,0] = {baseline:g}: '
                'right camera_info P[0,3] must be -fx*baseline (check that left and right '
                'are not swapped)', CALIBRATION)
        camera = cls(width=sizes[0], height=sizes[1], fx=float(left[0, 0]),
                     fy=float(left[1, 1]), cx_left=float(left[0, 2]),
                     cx_right=float(right[0, 2]), cy=float(left[1, 2]),
                     baseline=float(baseline))
        with np.errstate(over='ignore', divide='ignore'):
            _check_representable({
                'f (left fx)': camera.fx, 'T (baseline)': camera.baseline,
                'cx_left - cx_right': camera.cx_offset, 'fx*T': camera.fx * camera.baseline,
                '(width + |cx|)/fx': (camera.width + abs(camera.cx_left)) / camera.fx,
                '(height + |cy|)/fy': (camera.height + abs(camera.cy)) / camera.fy})
        return camera

    def check_image_size(self, width: int, height: int) -> None:
        """Refuse images whose size differs from the calibration's."""
        if (width, height) != (self.width, self.height):
            raise InputError(
                f'image is {width}x{height} but camera_info says {self.width}x{self.height}; '
                'publish camera_info that matches the rectified images', IMAGE_SIZE)

    @property
    def cx_offset(self) -> float:
        """cx_left − cx_right, subtracted from raw disparity as stereo_image_proc does."""
        return self.cx_left - self.cx_right

    def depth_from_disparity(self, adjusted_disparity: np.ndarray, min_depth: float = 0.0,
                             max_depth: float = float('inf'), out=None,
                             valid=None) -> np.ndarray:
        """Depth z = fx·T/d' of every pixel, float32, in the baseline's unit (into `out`).

        A pixel with a non-positive or non-finite disparity, a depth that is infinite or
        outside [min_depth, max_depth], or a 0 in the uint8 mask `valid` (if given: the
        disparity's own validity), is NaN.
        """
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            depth = np.divide(np.float32(self.fx * self.baseline), adjusted_disparity,
                              out=out, dtype=np.float32)
        # fx·T > 0, so a positive disparity is a positive depth: the smallest positive float32
        # bound drops d' <= 0, and the largest the infinite depth of a tiny disparity.
        finite = np.finfo(np.float32)
        depth_valid = in_range(depth, max(min_depth, float(finite.tiny)),
                               min(max_depth, float(finite.max)))
        if valid is not None:
            cv2.bitwise_and(depth_valid, valid, dst=depth_valid)
        return fill_invalid(depth, depth_valid, np.nan)

    def rays(self, shape, stride: int = 1):
        """Return x/z per column and y/z per row, float32, of every stride-th pixel.

        `shape` is (rows, cols) of the strided grid. A point is x = z·(u−cx)/fx,
        y = z·(v−cy)/fy, so a NaN z (an invalid pixel) makes the whole point NaN.
        """
        rows, cols = shape
        u = np.arange(0, cols * stride, stride, dtype=np.float64)
        v = np.arange(0, rows * stride, stride, dtype=np.float64)
        return (((u - self.cx_left) / self.fx).astype(np.float32),
                ((v - self.cy) / self.fy).astype(np.float32))
