"""The rectified stereo camera model, from a pair of sensor_msgs/CameraInfo.

It follows image_geometry's StereoCameraModel: f, cx, cy from the left projection matrix,
the baseline T = −P_right[0,3] / P_right[0,0], and a reprojection matrix Q that turns the
published (cx-adjusted) disparity into 3-D points in the left optical frame.
"""

from dataclasses import dataclass

import numpy as np

from .errors import InputError

_RELATIVE_TOLERANCE = 1e-3


def _projection(info, side: str) -> np.ndarray:
    projection = np.asarray(info.p, dtype=np.float64).reshape(3, 4)
    if not np.any(projection):
        raise InputError(
            f'{side} camera_info has an all-zero P: the camera is not calibrated; '
            'calibrate it (camera_calibration) and publish rectified camera_info')
    if projection[0, 0] <= 0 or projection[1, 1] <= 0:
        raise InputError(f'{side} camera_info P has non-positive focal length '
                         f'(fx={projection[0, 0]}, fy={projection[1, 1]})')
    return projection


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
                'both must describe the same rectified resolution')
        if min(sizes) <= 0:
            raise InputError(f'camera_info has no image size ({sizes[0]}x{sizes[1]}); '
                             'set width and height in the calibration')
        for label, (a, b) in {'fx': (left[0, 0], right[0, 0]), 'fy': (left[1, 1], right[1, 1]),
                              'cy': (left[1, 2], right[1, 2])}.items():
            if abs(a - b) > _RELATIVE_TOLERANCE * max(abs(a), abs(b), 1.0):
                raise InputError(
                    f'left and right camera_info disagree on {label} ({a} vs {b}): the pair '
                    'is not rectified together; publish the rectified P of one stereo calibration')
        baseline = -right[0, 3] / right[0, 0]
        if not baseline > 0:
            raise InputError(
                f'non-positive baseline T = -P_right[0,3]/P_right[0,0] = {baseline:g}: '
                'right camera_info P[0,3] must be -fx*baseline (check that left and right '
                'are not swapped)')
        return cls(width=sizes[0], height=sizes[1], fx=float(left[0, 0]), fy=float(left[1, 1]),
                   cx_left=float(left[0, 2]), cx_right=float(right[0, 2]), cy=float(left[1, 2]),
                   baseline=float(baseline))

    def check_image_size(self, width: int, height: int) -> None:
        """Refuse images whose size differs from the calibration's."""
        if (width, height) != (self.width, self.height):
            raise InputError(
                f'image is {width}x{height} but camera_info says {self.width}x{self.height}; '
                'publish camera_info that matches the rectified images')

    @property
    def cx_offset(self) -> float:
        """cx_left − cx_right, subtracted from raw disparity as stereo_image_proc does."""
        return self.cx_left - self.cx_right

    @property
    def q_matrix(self) -> np.ndarray:
        """Reprojection matrix: [X Y Z W]ᵀ = Q · [u v d' 1]ᵀ for the published disparity d'.

        Since d' already carries the cx offset, Z = fx·T/d', X = (u−cx)·Z/fx, Y = (v−cy)·Z/fy.
        """
        fx, fy, t = self.fx, self.fy, self.baseline
        return np.array([[fy * t, 0.0, 0.0, -self.cx_left * fy * t],
                         [0.0, fx * t, 0.0, -self.cy * fx * t],
                         [0.0, 0.0, 0.0, fx * fy * t],
                         [0.0, 0.0, fy, 0.0]])

    def points_from_disparity(self, adjusted_disparity: np.ndarray, stride: int = 1,
                              channels: int = 3, min_depth: float = 0.0,
                              max_depth: float = float('inf')) -> np.ndarray:
        """Reproject every `stride`-th pixel to an (h, w, channels) float32 array, x, y, z first.

        x, y, z are in the baseline's unit; extra channels are left for the caller (a point
        cloud's colour) so the cloud needs no second copy. Pixels with a non-positive or
        non-finite disparity, or a depth outside [min_depth, max_depth], come out as NaN.
        With W = Q[3,2]·d', z = Q[2,3]/W and x = (Q[0,0]·u + Q[0,3])/W = (Q[0,0]·u + Q[0,3])·z /
        Q[2,3] (y likewise): one division serves all three coordinates, and NaN in z carries
        over to x and y.
        """
        disparity = adjusted_disparity[::stride, ::stride]
        rows, cols = disparity.shape
        q = self.q_matrix
        u = np.arange(0, cols * stride, stride, dtype=np.float64)
        v = np.arange(0, rows * stride, stride, dtype=np.float64)
        x_per_z = ((q[0, 0] * u + q[0, 3]) / q[2, 3]).astype(np.float32)
        y_per_z = ((q[1, 1] * v + q[1, 3]) / q[2, 3]).astype(np.float32)
        points = np.empty((rows, cols, channels), dtype=np.float32)
        depth = points[..., 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            np.divide(np.float32(q[2, 3] / q[3, 2]), disparity, out=depth)
            depth[~((disparity > 0) & (depth >= min_depth) & (depth <= max_depth))] = np.nan
        np.multiply(x_per_z[None, :], depth, out=points[..., 0])
        np.multiply(y_per_z[:, None], depth, out=points[..., 1])
        return points
