"""PNG pictures for evaluation: colorized disparity, error maps and the per-frame error plot."""

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from ..pipeline.outputs import DisparityRange, color_image, header

ERROR_SCALE_PX = 4.0
"""Errors of this size and above get the hottest color; holes are drawn white."""


def colorize_disparity(disparity: np.ndarray, low: float, high: float) -> np.ndarray:
    """Return H×W×3 RGB of raw disparity with the node's turbo color map (invalid black)."""
    message = color_image(header(0, 0, ""), disparity,
                          DisparityRange(float(low), float(max(high, low + 1e-3))))
    return np.asarray(message.data).reshape(message.height, message.width, 3)


def colorize_error(error: np.ndarray, evaluated: np.ndarray) -> np.ndarray:
    """Return H×W×3 RGB of |error| (inferno, 0..ERROR_SCALE_PX); holes white, unscored black."""
    scaled = np.clip(np.nan_to_num(error, nan=0.0) * (255.0 / ERROR_SCALE_PX), 0, 255)
    rgb = cv2.applyColorMap(scaled.astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1].copy()
    rgb[evaluated & ~np.isfinite(error)] = 255
    rgb[~evaluated] = 0
    return rgb


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    return pyplot


def write_figure(path: Path, rgb: np.ndarray, color_map: str, low: float, high: float,
                 unit: str, title: str) -> None:
    """Write a colorized map as PNG with a color bar in ``unit`` and ``title`` above it.

    ``color_map`` is matplotlib's name of the map ``rgb`` was drawn with ("turbo" for
    disparity, "inferno" for error: OpenCV's maps of the same names), so the bar reads true.
    """
    pyplot = _pyplot()
    from matplotlib import cm, colors

    height, width = rgb.shape[:2]
    figure, axis = pyplot.subplots(figsize=(width / 100 + 1.6, height / 100 + 0.7), dpi=100)
    try:
        axis.imshow(rgb, interpolation="nearest")
        axis.set_axis_off()
        axis.set_title(title, fontsize=8)
        bar = figure.colorbar(cm.ScalarMappable(colors.Normalize(low, high), color_map),
                              ax=axis, fraction=0.04, pad=0.02)
        bar.set_label(unit)
        figure.savefig(path, dpi=100, bbox_inches="tight")
    finally:
        pyplot.close(figure)


def plot_per_frame(path: Path, labels: Sequence[str], epe: Sequence[float],
                   bad3: Sequence[float], d1: Sequence[float]) -> None:
    """Plot EPE (left axis) and bad-3 / D1 (right axis) per frame with matplotlib's Agg backend."""
    pyplot = _pyplot()
    frames = np.arange(len(labels))
    figure, epe_axis = pyplot.subplots(figsize=(max(6.0, 0.25 * len(labels)), 4.0))
    try:
        epe_axis.plot(frames, epe, "o-", color="tab:blue", label="EPE (px)")
        epe_axis.set_xlabel("frame")
        epe_axis.set_ylabel("EPE (px)")
        rate_axis = epe_axis.twinx()
        rate_axis.plot(frames, bad3, "s--", color="tab:red", label="bad-3 (%)")
        rate_axis.plot(frames, d1, "^:", color="tab:green", label="D1 (%)")
        rate_axis.set_ylabel("error rate (%)")
        if len(labels) <= 30:
            epe_axis.set_xticks(frames, labels, rotation=60, ha="right", fontsize=7)
        handles = epe_axis.get_legend_handles_labels()
        rates = rate_axis.get_legend_handles_labels()
        epe_axis.legend(handles[0] + rates[0], handles[1] + rates[1], loc="upper left")
        epe_axis.set_title("per-frame error")
        figure.tight_layout()
        figure.savefig(path, dpi=100)
    finally:
        pyplot.close(figure)
