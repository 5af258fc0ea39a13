"""sensor_msgs/Image and CompressedImage to numpy and back, for rclpy and rosbags alike.

Both message flavours expose the same attributes (height, width, encoding, step,
is_bigendian, data; format, data), so one decoder serves the node and the offline tools.
CompressedImage is what image_transport's `compressed` plugin publishes on
`<image topic>/compressed`: jpeg or png bytes, and a format such as
"bgr8; jpeg compressed bgr8" (the original encoding; the codec; the channel order it was
compressed in), or just "jpeg"/"png" from older publishers.
"""

import cv2
import numpy as np

from .errors import ENCODING, IMAGE_LAYOUT, PAYLOAD, InputError
from .typestore import COMPRESSED_IMAGE, IMAGE, message_class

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
COMPRESSED_CODECS = ('jpeg', 'png')
_COMPRESSED_CHANNEL_ORDERS = {'bgr8': True, 'bgra8': True, 'rgb8': False, 'rgba8': False}
"""Color encodings after "compressed": True when the codec stored the channels as BGR."""


def parse_compressed_format(text: str):
    """Split a CompressedImage format into (original encoding, codec, stored as BGR).

    "rgb8; jpeg compressed bgr8" gives ('rgb8', 'jpeg', True); "png" gives ('', 'png', True),
    OpenCV's order, which is what image_transport writes.
    """
    original, _, compression = text.rpartition(';') if ';' in text else ('', '', text)
    words = compression.split()
    codec = words[0].lower() if words else ''
    if codec not in COMPRESSED_CODECS:
        raise ValueError(f'format {text!r} names no codec of {COMPRESSED_CODECS}')
    stored = words[2] if len(words) >= 3 and words[1] == 'compressed' else 'bgr8'
    return original.strip(), codec, _COMPRESSED_CHANNEL_ORDERS.get(stored, True)


def _decode_compressed(msg, name: str) -> np.ndarray:
    try:
        _, codec, stored_bgr = parse_compressed_format(str(msg.format))
    except ValueError as error:
        raise InputError(f'{name}: compressed image {error}; publish jpeg or png '
                         '(image_transport\'s compressed plugin)', ENCODING) from None
    data = np.frombuffer(msg.data, dtype=np.uint8)
    pixels = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if pixels is None:
        raise InputError(f'{name}: the {codec} payload ({data.size} bytes) does not decode; '
                         'it is truncated or corrupt', PAYLOAD)
    if pixels.dtype == np.uint16:
        pixels = (pixels.astype(np.uint32) // 257).astype(np.uint8)
    if pixels.ndim == 2:
        return cv2.cvtColor(pixels, cv2.COLOR_GRAY2RGB)
    if pixels.shape[2] == 4:
        return cv2.cvtColor(pixels, cv2.COLOR_BGRA2RGB if stored_bgr else cv2.COLOR_RGBA2RGB)
    return cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB) if stored_bgr else pixels


def decode_image(msg, name: str = 'image') -> np.ndarray:
    """Return the image (an Image or a CompressedImage) as contiguous H×W×3 uint8 RGB.

    An rgb8 image without row padding needs no conversion: the array is then a view of the
    message's pixels (read-only when its buffer is, as a raw-taken or bagged message's is),
    which spares a copy of both images per frame. Every other image gives a new array.
    Copy the result before writing to it. (StereoEngine pads its inputs into new arrays.)

    Row padding (`step`) and byte order are honoured. 16-bit mono is mapped onto 8 bits by
    value/257 (full range), and mono is replicated to three channels because the network
    and the colored point cloud both take RGB. OpenCV's 8UC3/8UC4 are read as BGR(A),
    its native order. `name` ("left", "right") only labels the error message.
    """
    if hasattr(msg, 'format'):
        return _decode_compressed(msg, name)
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
        return np.ascontiguousarray(pixels)  # copies only padded rows
    return cv2.cvtColor(pixels, to_rgb)


def compressed_image_message(header, rgb: np.ndarray, codec: str):
    """Compress an H×W×3 uint8 RGB image as image_transport's compressed plugin does."""
    if codec not in COMPRESSED_CODECS:
        raise ValueError(f'codec must be one of {COMPRESSED_CODECS}, got {codec!r}')
    ok, data = cv2.imencode('.jpg' if codec == 'jpeg' else '.png',
                            cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f'OpenCV could not {codec}-encode a {rgb.shape} image')
    return message_class(COMPRESSED_IMAGE)(
        header=header, format=f'rgb8; {codec} compressed bgr8', data=data.reshape(-1))


def image_message(header, array: np.ndarray, encoding: str):
    """Wrap a numpy image (H×W or H×W×C, little-endian) into a rosbags sensor_msgs/Image."""
    array = np.ascontiguousarray(array)
    height, width = array.shape[:2]
    return message_class(IMAGE)(
        header=header, height=height, width=width, encoding=encoding, is_bigendian=0,
        step=array.nbytes // height, data=array.reshape(-1).view(np.uint8))
