"""Stereo error metrics in the dataset's raw convention (d = xL − xR), per frame and in total.

Pixels evaluated: finite ground truth, inside the optional mask (non-occluded, region of
interest). Holes — predictions that are NaN/inf — follow Middlebury's evaldisp rules:

- ``epe`` (mean absolute error, px) averages over evaluated pixels that *have* a prediction;
- ``bad1``/``bad2``/``bad3`` (% with error > 1/2/3 px) and ``d1`` (KITTI: error > 3 px and
  > 5 % of |d_gt|) count every hole as an error;
- ``density`` (%) is the fraction of evaluated pixels with a prediction, so holes are visible.

Totals weight every pixel equally (sums over all frames, then ratios), as KITTI's devkit does.
"""

from dataclasses import asdict, dataclass
from typing import Iterable, Optional

import numpy as np

BAD_THRESHOLDS = (1.0, 2.0, 3.0)
D1_ABSOLUTE_PX = 3.0
D1_RELATIVE = 0.05


@dataclass
class ErrorCounts:
    """Sums from which every metric follows; adding two of them pools their pixels."""

    pixels: int = 0
    predicted: int = 0
    error_sum: float = 0.0
    bad1: int = 0
    bad2: int = 0
    bad3: int = 0
    d1: int = 0

    def __add__(self, other: "ErrorCounts") -> "ErrorCounts":
        """Pool the pixels of two frames (or regions)."""
        return ErrorCounts(*(a + b for a, b in zip(asdict(self).values(), asdict(other).values())))

    def metrics(self) -> dict:
        """Return epe (px), bad1/bad2/bad3/d1/density (%), pixels; NaN where undefined."""
        def percent(count):
            return 100.0 * count / self.pixels if self.pixels else float("nan")
        return {
            "epe": self.error_sum / self.predicted if self.predicted else float("nan"),
            "bad1": percent(self.bad1),
            "bad2": percent(self.bad2),
            "bad3": percent(self.bad3),
            "d1": percent(self.d1),
            "density": percent(self.predicted),
            "pixels": self.pixels,
        }


def error_counts(prediction: np.ndarray, ground_truth: np.ndarray,
                 mask: Optional[np.ndarray] = None) -> ErrorCounts:
    """Count errors of raw disparity (NaN = hole) against ground truth (NaN = unknown)."""
    if prediction.shape != ground_truth.shape:
        raise ValueError(f"prediction is {prediction.shape} but ground truth is "
                         f"{ground_truth.shape}; both must be the same H×W.")
    evaluated = np.isfinite(ground_truth)
    if mask is not None:
        if mask.shape != ground_truth.shape:
            raise ValueError(f"mask is {mask.shape} but ground truth is {ground_truth.shape}.")
        evaluated &= mask
    gt = ground_truth[evaluated].astype(np.float64)
    predicted_values = prediction[evaluated].astype(np.float64)
    has_prediction = np.isfinite(predicted_values)
    error = np.where(has_prediction, np.abs(predicted_values - gt), np.inf)
    counts = {f"bad{int(t)}": int(np.count_nonzero(error > t)) for t in BAD_THRESHOLDS}
    d1 = np.count_nonzero((error > D1_ABSOLUTE_PX) & (error > D1_RELATIVE * np.abs(gt)))
    return ErrorCounts(
        pixels=int(gt.size), predicted=int(np.count_nonzero(has_prediction)),
        error_sum=float(error[has_prediction].sum()), d1=int(d1), **counts)


def total(counts: Iterable[ErrorCounts]) -> ErrorCounts:
    """Pool the pixels of many frames."""
    return sum(counts, ErrorCounts())
