"""Textured stereo pairs with a constant known disparity, and their ground truth."""

import cv2
import numpy as np

SHIFT_PX = 8  # disparity of the shifted pairs below (raw d = xL − xR)


def shifted_pair(seed, height=64, width=96, shift=SHIFT_PX):
    """Return a smooth random texture seen with disparity ``shift`` everywhere, and its GT.

    The left view's first ``shift`` columns have no match in the right view: unknown GT.
    """
    rng = np.random.default_rng(seed)
    wide = cv2.GaussianBlur(rng.integers(0, 256, (height, width + shift, 3)).astype(np.float32),
                            (0, 0), 1.0)
    wide = (255 * (wide - wide.min()) / (wide.max() - wide.min())).astype(np.uint8)
    gt = np.full((height, width), float(shift), np.float32)
    gt[:, :shift] = np.nan
    return np.ascontiguousarray(wide[:, :width]), np.ascontiguousarray(wide[:, shift:]), gt
