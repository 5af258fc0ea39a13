"""Booster: ``camera_00/`` (left), ``camera_02/`` (right), ``disp_00.npy``, ``mask_00.png``.

Each scene has several illuminations (``im0.png``, ``im1.png``, ...) that share one ground truth;
each becomes a sample named ``<scene>/<image>``. ``disp_00.npy`` is raw ``d = xL − xR`` with 0
where unknown; ``mask_00.png`` (non-zero = valid) further restricts it. ``calib_00-02.xml`` is an
OpenCV FileStorage file with ``proj_matL``/``proj_matR`` (3×4); the baseline is
``−proj_matR[0,3] / fx`` in the calibration's unit, which for Booster is millimetres.
"""

from functools import partial
from pathlib import Path
from typing import List

import cv2
import numpy as np

from ._common import DatasetError, Scene, finish_sample, read_mask, read_rgb, require, scene_name


def read_booster_calib(path: Path):
    """Return (fx, baseline_m, cx_left, cx_right, cy) from a Booster ``calib_00-02.xml``."""
    storage = cv2.FileStorage(str(require(path, "Booster calibration")), cv2.FILE_STORAGE_READ)
    try:
        left = storage.getNode("proj_matL").mat()
        right = storage.getNode("proj_matR").mat()
    finally:
        storage.release()
    if left is None or right is None or left.shape != (3, 4) or right.shape != (3, 4):
        raise DatasetError(f"{path}: needs 3×4 proj_matL and proj_matR matrices.")
    focal = float(left[0, 0])
    return focal, -float(right[0, 3]) / focal / 1000.0, left[0, 2], right[0, 2], left[1, 2]


def _load(name, scene_dir: Path, left_path: Path, right_path: Path):
    focal, baseline_m, cx_left, cx_right, cy = read_booster_calib(scene_dir / "calib_00-02.xml")
    disparity = None
    gt_path = scene_dir / "disp_00.npy"
    if gt_path.exists():
        disparity = np.load(gt_path).astype(np.float32)
        if disparity.ndim != 2:
            raise DatasetError(
                f"{gt_path}: expected an H×W disparity array, got {disparity.shape}.")
        unknown = ~(np.isfinite(disparity) & (disparity > 0))
        mask_path = scene_dir / "mask_00.png"
        if mask_path.exists():
            unknown |= ~read_mask(mask_path)
        disparity[unknown] = np.nan
    return finish_sample(name, read_rgb(left_path), read_rgb(right_path), disparity, None,
                         focal, baseline_m, cx_left, cx_right, cy)


def find_booster(path) -> List[Scene]:
    """List Booster samples under a dataset root (e.g. ``train/balanced``) or one scene."""
    root = require(Path(path), "Booster folder")
    scene_dirs = [root] if (root / "camera_00").is_dir() else sorted(
        cam.parent for cam in root.rglob("camera_00") if (cam.parent / "camera_02").is_dir())
    scenes = []
    for scene_dir in scene_dirs:
        base = scene_name(scene_dir, root)
        for left_path in sorted((scene_dir / "camera_00").glob("*.png")):
            right_path = scene_dir / "camera_02" / left_path.name
            if not right_path.exists():
                raise DatasetError(f"{left_path}: no matching right image {right_path}.")
            name = f"{base}/{left_path.stem}"
            scenes.append(Scene(name, partial(_load, name, scene_dir, left_path, right_path)))
    return scenes
