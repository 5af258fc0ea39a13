"""Seeded streams of malformed stereo inputs, for fuzzing stereo_node over DDS.

`FuzzInputs(seed).item()` returns the next `FuzzItem`: the rclpy messages to publish on the
node's four inputs (by index into stereo_inputs.INPUTS) and whether the node must answer them.
Valid sets come between the malformed ones; every malformed item has a stamp of its own, so it
can never complete a valid set. The test suite sends a few thousand of these, and
scripts/fuzz_node.py tens of thousands.
"""

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, List, Tuple

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image

NANOSECONDS_PER_SECOND = 1_000_000_000
FOCAL_PX, BASELINE_M = 100.0, 0.1
MAX_SHIFT_PX = 12


@dataclass
class FuzzItem:
    """One step of a fuzz stream."""

    kind: str
    messages: List[Tuple[int, Any]]
    answered: bool
    """True for a valid set, which the node must answer with this stamp."""
    stamp: Time


def _stamp(nanoseconds: int) -> Time:
    sec, nanosec = divmod(nanoseconds, NANOSECONDS_PER_SECOND)
    return Time(sec=sec, nanosec=nanosec)


def rclpy_image(array: np.ndarray, stamp: Time, encoding: str, frame_id: str) -> Image:
    """Wrap `array` (H×W or H×W×C) in an Image with unpadded rows."""
    msg = Image(height=array.shape[0], width=array.shape[1], encoding=encoding,
                step=array.nbytes // array.shape[0], data=array.tobytes())
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    return msg


def camera_info_message(stamp: Time, width: int, height: int, right: bool) -> CameraInfo:
    """Return the fuzz camera's rectified CameraInfo (cx 1 px apart, baseline 0.1 m)."""
    cx, cy = (width - 1) / 2 - (1.0 if right else 0.0), (height - 1) / 2
    msg = CameraInfo(width=width, height=height, distortion_model='plumb_bob',
                     d=[0.0] * 5, k=[FOCAL_PX, 0.0, cx, 0.0, FOCAL_PX, cy, 0.0, 0.0, 1.0],
                     r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                     p=[FOCAL_PX, 0.0, cx, -FOCAL_PX * BASELINE_M if right else 0.0,
                        0.0, FOCAL_PX, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    msg.header.stamp = stamp
    msg.header.frame_id = 'right_optical' if right else 'left_optical'
    return msg


class FuzzInputs:
    """Alternates valid sets with `malformed_per_valid` malformed items drawn at random."""

    def __init__(self, seed: int, height: int = 48, width: int = 64,
                 malformed_per_valid: int = 3, clock_ns: Callable[[], int] = time.time_ns):
        """Draw from `seed`; stamps come from `clock_ns` (the receiving node's clock)."""
        self._rng = np.random.default_rng(seed)
        self._height, self._width = height, width
        self._malformed_per_valid = malformed_per_valid
        self._clock_ns = clock_ns
        self._sequence = 0
        self._items = 0
        self._cases = [getattr(self, name) for name in sorted(dir(self))
                       if name.startswith('_case_')]

    def item(self) -> FuzzItem:
        """Return the next item: a valid set after every `malformed_per_valid` malformed ones."""
        self._items += 1
        if self._items % (self._malformed_per_valid + 1) == 0:
            return self.valid()
        case = self._cases[self._rng.integers(len(self._cases))]
        stamp = self._fresh_stamp()
        kind, messages = case(stamp)
        return FuzzItem(kind, messages, False, stamp)

    def valid(self) -> FuzzItem:
        """Return a consistent set: a random texture and its view shifted by 0..12 px.

        It comes in one of the unusual but legal forms too: bgr8, big-endian mono16, an
        8-bit image flagged big-endian, or an odd frame_id.
        """
        stamp = self._fresh_stamp()
        variant = self._pick(['rgb8', 'rgb8', 'bgr8', 'mono16 big-endian', 'is_bigendian 8-bit',
                              'odd frame_id'])
        frame_id = (self._pick(['', 'ü' * 50, 'x' * 10_000, ' ', '/leading/slash'])
                    if variant == 'odd frame_id' else 'left_optical')
        messages = self._set(stamp, frame_id)
        if variant == 'bgr8':
            for msg in messages[:2]:
                msg.encoding = 'bgr8'
        elif variant == 'mono16 big-endian':
            for index in range(2):
                gray = np.frombuffer(bytes(messages[index].data), np.uint8).reshape(
                    self._height, self._width, 3)[..., 0].astype('>u2') * 257
                messages[index] = rclpy_image(gray, stamp, 'mono16',
                                                messages[index].header.frame_id)
                messages[index].is_bigendian = 1
        elif variant == 'is_bigendian 8-bit':
            messages[0].is_bigendian = messages[1].is_bigendian = 1
        return FuzzItem(f'valid ({variant})', list(enumerate(messages)), True, stamp)

    # Building blocks -------------------------------------------------------------------

    def _fresh_stamp(self) -> Time:
        """Return a present stamp that no other item has."""
        self._sequence += 1
        return _stamp(self._clock_ns() + self._sequence)

    def _pair(self, height=None, width=None):
        height, width = height or self._height, width or self._width
        shift = int(self._rng.integers(0, MAX_SHIFT_PX + 1))
        wide = self._rng.integers(0, 256, (height, width + shift, 3), dtype=np.uint8)
        return (np.ascontiguousarray(wide[:, shift:]), np.ascontiguousarray(wide[:, :width]))

    def _set(self, stamp, frame_id='left_optical'):
        left, right = self._pair()
        height, width = left.shape[:2]
        return [rclpy_image(left, stamp, 'rgb8', frame_id),
                rclpy_image(right, stamp, 'rgb8', 'right_optical'),
                camera_info_message(stamp, width, height, right=False),
                camera_info_message(stamp, width, height, right=True)]

    def _pick(self, options):
        return options[self._rng.integers(len(options))]

    def _side(self) -> int:
        return int(self._rng.integers(2))

    # Malformed cases: each returns (kind, [(input index, message), ...]) ----------------

    def _case_unsupported_encoding(self, stamp):
        messages = self._set(stamp)
        encoding = self._pick(['yuv422', 'bayer_rggb8', '32FC1', '16SC3', '', 'RGB8', 'ünïcode'])
        for msg in messages[:2]:
            msg.encoding = encoding
        return f'encoding {encoding!r}', list(enumerate(messages))

    def _case_float_image_with_nan_and_inf(self, stamp):
        messages = self._set(stamp)
        values = self._rng.random((self._height, self._width), dtype=np.float32)
        values.reshape(-1)[::7] = np.nan
        values.reshape(-1)[::11] = np.inf
        for index in range(2):
            messages[index] = rclpy_image(values, stamp, '32FC1', 'left_optical')
        return 'float image with NaN/inf', list(enumerate(messages))

    def _case_encoding_mismatch(self, stamp):
        messages = self._set(stamp)
        messages[1].encoding = 'bgr8'
        return 'left/right encoding mismatch', list(enumerate(messages))

    def _case_bad_step(self, stamp):
        messages = self._set(stamp)
        msg = messages[self._side()]
        msg.step = int(self._pick([0, 1, msg.step - 1, msg.step + 3, 2**31]))
        return 'step', list(enumerate(messages))

    def _case_bad_data_length(self, stamp):
        messages = self._set(stamp)
        msg = messages[self._side()]
        data = bytes(msg.data)
        msg.data = self._pick([data[:-1], data + b'\0', b'', data[:len(data) // 2]])
        return 'data length', list(enumerate(messages))

    def _case_bad_dimensions(self, stamp):
        messages = self._set(stamp)
        msg = messages[self._side()]
        msg.height, msg.width = self._pick([(0, 0), (0, msg.width), (2**31, 2**31),
                                            (msg.height * 2, msg.width)])
        return 'dimensions', list(enumerate(messages))

    def _case_left_right_size_mismatch(self, stamp):
        messages = self._set(stamp)
        right = self._pair(self._height, self._width - 8)[1]
        messages[1] = rclpy_image(right, stamp, 'rgb8', 'right_optical')
        return 'left/right size mismatch', list(enumerate(messages))

    def _case_image_camera_info_mismatch(self, stamp):
        messages = self._set(stamp)
        for index, right in ((2, False), (3, True)):
            messages[index] = camera_info_message(stamp, self._width * 2, self._height, right)
        return 'image/camera_info size mismatch', list(enumerate(messages))

    def _case_left_right_camera_info_mismatch(self, stamp):
        messages = self._set(stamp)
        messages[3].width = self._width + 1
        return 'left/right camera_info size mismatch', list(enumerate(messages))

    def _case_non_finite_calibration(self, stamp):
        messages = self._set(stamp)
        info = messages[2 + self._side()]
        field = self._pick(['k', 'p', 'r', 'd'])
        values = list(getattr(info, field))
        index = int(self._rng.integers(len(values)))
        values[index] = float(self._pick([math.nan, math.inf, -math.inf]))
        setattr(info, field, values)
        return f'non-finite {field.upper()}[{index}]', list(enumerate(messages))

    def _case_bad_projection(self, stamp):
        messages = self._set(stamp)
        info = messages[2 + self._side()]
        p = list(info.p)
        choice = self._pick(['zero', 'fx<=0', 'fy<=0', 'baseline<=0', 'huge', 'tiny fx'])
        if choice == 'zero':
            p = [0.0] * 12
        elif choice == 'fx<=0':
            p[0] = float(self._pick([0.0, -FOCAL_PX]))
        elif choice == 'fy<=0':
            p[5] = -FOCAL_PX
        elif choice == 'baseline<=0':
            messages[3].p = [*messages[3].p[:3], FOCAL_PX * BASELINE_M, *messages[3].p[4:]]
        elif choice == 'huge':
            p[2] = 1e300
        else:
            p[0] = 1e-300
        if choice != 'baseline<=0':
            info.p = p
        return f'projection {choice}', list(enumerate(messages))

    def _case_cameras_disagree(self, stamp):
        messages = self._set(stamp)
        p = list(messages[3].p)
        p[5] *= 1.5  # fy
        messages[3].p = p
        return 'left/right fy disagree', list(enumerate(messages))

    def _case_invalid_stamp(self, stamp):
        messages = self._set(stamp)
        msg = messages[int(self._rng.integers(4))]
        msg.header.stamp = self._pick([Time(sec=-1, nanosec=0), Time(sec=-2**31, nanosec=5),
                                       Time(sec=stamp.sec, nanosec=NANOSECONDS_PER_SECOND),
                                       Time(sec=stamp.sec, nanosec=2**32 - 1)])
        return 'invalid stamp', list(enumerate(messages))

    def _case_future_burst(self, stamp):
        index = int(self._rng.integers(4))
        ahead_s = int(self._pick([15, 86_400, 2**31 - 1 - stamp.sec]))
        burst = []
        for offset in range(10):
            messages = self._set(_stamp((stamp.sec + ahead_s) * NANOSECONDS_PER_SECOND + offset))
            burst.append((index, messages[index]))
        return f'lone future burst +{ahead_s} s', burst

    def _case_past_burst(self, stamp):
        index = int(self._rng.integers(4))
        burst = []
        for offset in range(10):
            past = _stamp(max(0, (stamp.sec - 3600) * NANOSECONDS_PER_SECOND) + offset)
            burst.append((index, self._set(past)[index]))
        return 'lone past burst', burst

    def _case_duplicate_stamps(self, stamp):
        messages = self._set(stamp)
        missing = int(self._rng.integers(4))
        present = [index for index in range(4) if index != missing]
        repeated = self._pick(present)
        return 'duplicate stamps, one input missing', [
            (index, messages[index]) for index in present] + [
            (repeated, self._set(stamp)[repeated])]

    def _case_lone_message(self, stamp):
        index = int(self._rng.integers(4))
        return 'lone message', [(index, self._set(stamp)[index])]

    def _case_odd_frame_id_with_nan_k(self, stamp):
        frame_id = self._pick(['', 'ü' * 50, 'x' * 10_000])
        messages = self._set(stamp, frame_id=frame_id)
        messages[2].k = [math.nan] * 9
        return 'odd frame_id with NaN K', list(enumerate(messages))
