"""Validity masks and fills for whole frames, with OpenCV's single-pass kernels.

NumPy needs two comparisons and an ``&`` for a range test, and ``copyto(where=)`` for a
masked fill; OpenCV does each in one pass, which is faster at frame sizes (timings in
docs/performance.md).
"""

import functools

import cv2
import numpy as np


def in_range(values: np.ndarray, low: float, high: float, out=None) -> np.ndarray:
    """Return a uint8 mask, 255 where low <= value <= high, 0 elsewhere (NaN included).

    ``out``, if given, is a C-contiguous uint8 array of the shape of `values` to write it in.
    """
    return cv2.inRange(values, float(low), float(high), dst=out)


@functools.lru_cache(maxsize=8)
def _constant(shape, dtype: str, value_bytes: bytes) -> np.ndarray:
    """Return a read-only array of one value, kept for the next frame of its size.

    The value is keyed by its bytes, as NaN never equals itself.
    """
    array = np.full(shape, np.frombuffer(value_bytes, dtype)[0], dtype)
    array.flags.writeable = False
    return array


def fill_invalid(image: np.ndarray, valid: np.ndarray, value) -> np.ndarray:
    """Set `image` to `value` where the uint8 mask `valid` is 0, in place; return it."""
    return fill_where(image, cv2.bitwise_not(valid), value)


def fill_where(image: np.ndarray, mask: np.ndarray, value) -> np.ndarray:
    """Set `image` to `value` where the uint8 mask `mask` is non-zero, in place; return it."""
    value_bytes = np.asarray(value, image.dtype).tobytes()
    constant = _constant(image.shape, image.dtype.str, value_bytes)
    return cv2.copyTo(constant, mask, image)
