"""sensor_msgs/Image to numpy and back, for rclpy and rosbags messages alike.

Both message flavours expose the same attributes (height, width, encoding, step,
is_bigendian, data), so one decoder serves the node and the offline tools.
"""

import cv2
import numpy as np

from .errors import ENCODING, IMAGE_LAYOUT, InputError
from .typestore import message_class

# encoding -> (channels, bytes per channel, OpenCV conversion to RGB or None when already RGB)
_LAYOUTS = {
    'mono8': (1, 1, cv2.COLOR_GRAY2RGB),
    '8UC1': (1, 1, cv2.COLOR_GRAY2RGB),
    'mono16': (1, 2, cv2.COLOR_GRAY2RGB),
    '16UC1': (1, 2, cv2.COLOR_GRAY2RGB),
    'rgb8': (3, 1, None),
    'bgr8': (3, 1, cv2.COLOR_BGR2RGB),
    '8UC3': (3, 1, cv2.COLOR_BGR2RGB),
    'rgba8': (4, 1, cv2.COLOR_RGBA2RGB),
    'bgra8': (4, 1, cv2.COLOR_BGRA2RGB),
    '8UC4': (4, 1, cv2.COLOR_BGRA2RGB),
}
SUPPORTED_ENCODINGS = tuple(_LAYOUTS)


def decode_image(msg, name: str = 'image') -> np.ndarray:
    """Return the image as contiguous H×W×3 uint8 RGB.

    The array is always a new, writable one (never a view of the message's buffer), so
    callers may hand it to torch.from_numpy or modify it.

    Row padding (`step`) and byte order are honoured. 16-bit mono is mapped onto 8 bits by
    value/257 (full range), and mono is replicated to three channels because the network
    and the coloured point cloud both take RGB. OpenCV's 8UC3/8UC4 are read as BGR(A),
    its native order. `name` ("left", "right") only labels the error message.
    """
    encoding = msg.encoding
    if encoding not in _LAYOUTS:
        raise InputError(
            f'{name}: unsupported encoding {encoding!r}; publish one of '
            f'{", ".join(SUPPORTED_ENCODINGS)} (e.g. debayer with image_proc first)', ENCODING)
    channels, depth, to_rgb = _LAYOUTS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise InputError(f'{name}: empty image ({width}x{height})', IMAGE_LAYOUT)
    row_bytes = width * channels * depth
    if step < row_bytes:
        raise InputError(
            f'{name}: step {step} is shorter than one row of {width} {encoding} pixels '
            f'({row_bytes} bytes); fix the publisher\'s step field', IMAGE_LAYOUT)
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size != step * height:
        raise InputError(
            f'{name}: data holds {data.size} bytes but step × height = {step} × {height} = '
            f'{step * height}; the message is truncated or its step/height are wrong',
            IMAGE_LAYOUT)
    rows = data.reshape(height, step)[:, :row_bytes]
    if depth == 2:
        dtype = np.dtype('>u2' if msg.is_bigendian else '<u2')
        mono16 = rows.copy().view(dtype).reshape(height, width)
        pixels = (mono16.astype(np.uint32) // 257).astype(np.uint8)
    else:
        pixels = rows.reshape(height, width, channels)
    if to_rgb is None:
        return pixels.copy()
    return cv2.cvtColor(pixels, to_rgb)


def image_message(header, array: np.ndarray, encoding: str):
    """Wrap a numpy image (H×W or H×W×C, little-endian) into a rosbags sensor_msgs/Image."""
    array = np.ascontiguousarray(array)
    height, width = array.shape[:2]
    return message_class('sensor_msgs/msg/Image')(
        header=header, height=height, width=width, encoding=encoding, is_bigendian=0,
        step=array.nbytes // height, data=array.reshape(-1).view(np.uint8))
