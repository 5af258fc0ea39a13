"""The node tests' synthetic scene as ROS messages, and decoders of the node's outputs.

``synthetic_pair`` is a random texture whose right view is the left shifted by 4 px (top half)
and 10 px (bottom half), seen by cameras with the calibration below: the cx offset of 2 px is
subtracted from the published disparity.
"""

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

HEIGHT, WIDTH = 48, 64
FX = 100.0
BASELINE = 0.1
CX_LEFT, CX_RIGHT, CY = 31.5, 29.5, 23.5  # cx offset 2 px, subtracted from published d
BAND_DISPARITY = (4, 10)  # raw disparity of the top and bottom half


def synthetic_pair(height=HEIGHT, width=WIDTH, seed=0):
    """Random texture whose right view is the left shifted by a per-band disparity."""
    rng = np.random.default_rng(seed)
    left = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    truth = np.full((height, width), np.nan, dtype=np.float32)
    for row in range(height):
        d = BAND_DISPARITY[0] if row < height // 2 else BAND_DISPARITY[1]
        right[row, :width - d] = left[row, d:]
        truth[row, d:] = d
    return left, right, truth


def image_msg(array, stamp, encoding='rgb8', frame_id='left_optical'):
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = array.shape[:2]
    msg.encoding = encoding
    msg.step = array.nbytes // array.shape[0]
    msg.data = array.tobytes()
    return msg


def camera_info(stamp, width=WIDTH, height=HEIGHT, right=False, baseline=BASELINE):
    msg = CameraInfo()
    msg.header.stamp = stamp
    msg.header.frame_id = 'right_optical' if right else 'left_optical'
    msg.width, msg.height = width, height
    cx = CX_RIGHT if right else CX_LEFT
    msg.k = [FX, 0.0, cx, 0.0, FX, CY, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [FX, 0.0, cx, -FX * baseline if right else 0.0, 0.0, FX, CY, 0.0, 0.0, 0.0, 1.0,
             0.0]
    return msg


def stereo_set(stamp, left=None, right=None):
    if left is None:
        left, right, _ = synthetic_pair()
    return [image_msg(left, stamp), image_msg(right, stamp, frame_id='right_optical'),
            camera_info(stamp, left.shape[1], left.shape[0]),
            camera_info(stamp, left.shape[1], left.shape[0], right=True)]


def disparity_array(msg):
    image = msg.image
    assert image.encoding == '32FC1'
    rows = np.frombuffer(bytes(image.data), dtype=np.uint8).reshape(image.height, image.step)
    return rows[:, :image.width * 4].copy().view(np.float32)


def cloud_array(msg):
    offsets = {field.name: field.offset for field in msg.fields}
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.row_step)
    floats = raw[:, :msg.width * msg.point_step].copy().view(np.float32)
    floats = floats.reshape(msg.height, msg.width, msg.point_step // 4)
    return {name: floats[..., offset // 4] for name, offset in offsets.items()}
