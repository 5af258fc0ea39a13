"""Score network weights and OpenCV StereoSGBM side by side on the bundled Motorcycle pair.

``evaluate --bundled-sample [--weights PATH] [--iterations N ...] [--json OUT]``

Full resolution of the bundled pair (500×741), over every pixel with ground truth. Holes
(invalid or missing predictions) are scored as disparity 0, so they count as errors in
bad-1/2/3 and add their full error to EPE: the convention of the issue's SGBM reference
(bad-3 24.6 %, EPE 6.10 px). Motorcycle is the held-out check: nothing here feeds training.
"""

import time
from typing import Dict, Sequence

import cv2
import numpy as np

from ..inference import StereoEngine
from ..settings import DEFAULTS
from .metrics import error_counts
from .sample import load_motorcycle

# The reference run: 3-way mode, 128 disparities, 5×5 blocks, P1/P2 for 3 channels.
SGBM_SETTINGS = dict(minDisparity=0, numDisparities=128, blockSize=5, P1=8 * 3 * 25,
                     P2=32 * 3 * 25, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                     disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


def sgbm_disparity(left_rgb: np.ndarray, right_rgb: np.ndarray) -> np.ndarray:
    """Run StereoSGBM with the reference settings; holes (no match) are NaN."""
    matcher = cv2.StereoSGBM_create(**SGBM_SETTINGS)
    raw = matcher.compute(cv2.cvtColor(left_rgb, cv2.COLOR_RGB2BGR),
                          cv2.cvtColor(right_rgb, cv2.COLOR_RGB2BGR))
    disparity = raw.astype(np.float32) / 16.0  # OpenCV returns fixed-point 1/16 px
    disparity[raw < SGBM_SETTINGS["minDisparity"] * 16] = np.nan
    return disparity


def score_with_holes_as_zero(disparity: np.ndarray, ground_truth: np.ndarray) -> Dict:
    """bad-1/2/3 (%), EPE (px) and density (%) with holes scored as 0 disparity."""
    density = 100.0 * np.isfinite(disparity)[np.isfinite(ground_truth)].mean()
    filled = np.where(np.isfinite(disparity), disparity, 0.0).astype(np.float32)
    metrics = error_counts(filled, ground_truth).metrics()
    return {"bad1": metrics["bad1"], "bad2": metrics["bad2"], "bad3": metrics["bad3"],
            "epe": metrics["epe"], "density": density, "pixels": metrics["pixels"]}


def compare(weights: str = DEFAULTS["weights"],
            iterations: Sequence[int] = (DEFAULTS["iterations"],), **engine_settings) -> Dict:
    """Score the network (``weights``; empty = bundled default) and SGBM on Motorcycle.

    ``wave_stereo`` holds one row per entry of ``iterations`` (GRU iterations at inference);
    ``engine_settings`` (device, backend, network_scale, ...) go to the StereoEngine.
    """
    sample = load_motorcycle()
    rows = []
    engine = StereoEngine(weights=weights, **engine_settings)
    for count in iterations:
        engine.configure(iterations=count)
        started = time.perf_counter()
        result = engine.infer(sample.left_rgb, sample.right_rgb)
        rows.append({**score_with_holes_as_zero(result.disparity, sample.disparity),
                     "seconds": time.perf_counter() - started, "iterations": count,
                     "device": engine.device, "precision": engine.precision,
                     "runtime_choice": engine.runtime_choice,
                     "weights": str(weights or "bundled default")})
    started = time.perf_counter()
    sgbm = sgbm_disparity(sample.left_rgb, sample.right_rgb)
    sgbm_seconds = time.perf_counter() - started
    return {"wave_stereo": rows,
            "sgbm": {**score_with_holes_as_zero(sgbm, sample.disparity),
                     "seconds": sgbm_seconds}}


def format_table(scores: Dict) -> str:
    """Render the side-by-side Markdown table used in the report and the model card."""
    lines = ["| method | bad-1 % | bad-2 % | bad-3 % | EPE px | density % |",
             "|---|---|---|---|---|---|"]
    named = [(f"WAVE-Stereo, {row['iterations']} iterations", row)
             for row in scores["wave_stereo"]]
    named.append(("OpenCV StereoSGBM (reference settings)", scores["sgbm"]))
    for name, s in named:
        lines.append(f"| {name} | {s['bad1']:.1f} | {s['bad2']:.1f} | {s['bad3']:.1f} | "
                     f"{s['epe']:.2f} | {s['density']:.1f} |")
    return "\n".join(lines)
