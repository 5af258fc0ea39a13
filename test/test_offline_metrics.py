"""Metrics against errors constructed by hand, including holes and the pooled totals."""

import numpy as np
import pytest

from wave_stereo_ros.offline.metrics import error_counts, total


def test_constructed_errors_give_exact_metrics():
    gt = np.full((2, 5), 40.0, np.float32)
    gt[1, 4] = np.nan                              # unknown: not scored
    errors = np.array([[0.0, 0.5, 1.5, 2.5, 3.5],
                       [-4.0, 1.0, np.nan, 2.0, 9.0]], np.float32)
    prediction = gt + errors                       # one hole at [1, 2]
    metrics = error_counts(prediction, gt).metrics()
    # Scored: 9 pixels, 8 predicted; |errors| 0, .5, 1.5, 2.5, 3.5, 4, 1, 2 sum to 15.
    assert metrics["pixels"] == 9
    assert metrics["epe"] == pytest.approx(15.0 / 8)
    assert metrics["density"] == pytest.approx(100 * 8 / 9)
    # > 1 px: 1.5, 2.5, 3.5, 4, 2 and the hole (1.0 is not > 1).
    assert metrics["bad1"] == pytest.approx(100 * 6 / 9)
    assert metrics["bad2"] == pytest.approx(100 * 4 / 9)  # 2.5, 3.5, 4, hole
    assert metrics["bad3"] == pytest.approx(100 * 3 / 9)  # 3.5, 4, hole
    # D1: > 3 px and > 5 % of 40 = 2 px: the same three.
    assert metrics["d1"] == pytest.approx(100 * 3 / 9)


def test_d1_uses_the_relative_threshold():
    gt = np.array([[100.0, 100.0, 10.0]], np.float32)
    prediction = gt + np.array([[4.0, 6.0, 3.5]], np.float32)
    # 4 px on 100 is 4 % (not D1), 6 px is 6 % (D1), 3.5 px on 10 is 35 % (D1).
    assert error_counts(prediction, gt).metrics()["d1"] == pytest.approx(100 * 2 / 3)


def test_mask_restricts_and_totals_weight_pixels():
    gt = np.zeros((1, 4), np.float32) + 10
    first = error_counts(gt + np.array([[0, 0, 5, 5]], np.float32), gt,
                         np.array([[True, True, True, False]]))
    second = error_counts(np.full((1, 2), 12.0, np.float32), np.full((1, 2), 10.0, np.float32))
    assert first.metrics()["bad3"] == pytest.approx(100 / 3)
    pooled = total([first, second]).metrics()
    assert pooled["pixels"] == 5
    assert pooled["epe"] == pytest.approx((0 + 0 + 5 + 2 + 2) / 5)
    assert pooled["bad1"] == pytest.approx(100 * 3 / 5)
    assert pooled["bad3"] == pytest.approx(100 * 1 / 5)


def test_empty_and_mismatched_inputs():
    nothing = error_counts(np.zeros((2, 2), np.float32), np.full((2, 2), np.nan, np.float32))
    assert nothing.metrics()["pixels"] == 0 and np.isnan(nothing.metrics()["epe"])
    with pytest.raises(ValueError, match="same H×W"):
        error_counts(np.zeros((2, 2)), np.zeros((2, 3)))
