"""One synchronised stereo set (two images, two camera_infos) into engine inputs and back."""

import numpy as np

from .camera_model import StereoCamera
from .errors import InputError
from .image_codec import decode_image


def decode_stereo_set(left_image, right_image, left_info, right_info):
    """Return (left RGB, right RGB, StereoCamera), refusing inconsistent sets with InputError."""
    if left_image.encoding != right_image.encoding:
        raise InputError(
            f'left image is {left_image.encoding!r} but right is {right_image.encoding!r}; '
            'publish both rectified images in the same encoding')
    left = decode_image(left_image, 'left')
    right = decode_image(right_image, 'right')
    if left.shape != right.shape:
        raise InputError(
            f'left image is {left.shape[1]}x{left.shape[0]} but right is '
            f'{right.shape[1]}x{right.shape[0]}; rectify both to the same size')
    camera = StereoCamera.from_camera_infos(left_info, right_info)
    camera.check_image_size(left.shape[1], left.shape[0])
    return left, right, camera


def thresholded_disparity(result, confidence_threshold: float) -> np.ndarray:
    """Return the engine's disparity with pixels below `confidence_threshold` set to NaN."""
    if confidence_threshold <= 0.0:
        return result.disparity
    return np.where(result.confidence >= confidence_threshold, result.disparity,
                    np.float32(np.nan))
