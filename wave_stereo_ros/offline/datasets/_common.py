"""The sample type every reader returns, and the file helpers they share."""

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np


class DatasetError(ValueError):
    """A dataset folder is missing files or holds malformed ones; the message says which."""


@dataclass
class StereoSample:
    """One rectified pair with its calibration and ground truth (see the package docstring)."""

    name: str
    left_rgb: np.ndarray
    right_rgb: np.ndarray
    disparity: Optional[np.ndarray]
    valid: Optional[np.ndarray]
    nonocc: Optional[np.ndarray]
    focal_px: float
    baseline_m: float
    cx_left: float
    cx_right: float
    cy: float

    @property
    def cx_offset(self) -> float:
        """``cx_left − cx_right``: the shift between raw ``d`` and the DisparityImage's ``d'``."""
        return self.cx_left - self.cx_right


@dataclass
class Scene:
    """A sample found on disk, loaded only when asked (so listing a dataset is cheap)."""

    name: str
    loader: Callable[[], StereoSample]

    def load(self) -> StereoSample:
        """Read the images, calibration and ground truth of this scene."""
        return self.loader()


def require(path: Path, what: str) -> Path:
    """Return ``path`` if it exists, else raise naming the missing file and its role."""
    if not path.exists():
        raise DatasetError(f"Missing {what}: {path} does not exist.")
    return path


def first_existing(folder: Path, names) -> Optional[Path]:
    """Return the first of ``names`` inside ``folder`` that exists, else None."""
    for name in names:
        candidate = folder / name
        if candidate.exists():
            return candidate
    return None


def read_rgb(path: Path) -> np.ndarray:
    """Read an 8-bit (or 16-bit, rescaled) grey or color image as H×W×3 uint8 RGB."""
    image = cv2.imread(str(require(path, "image")), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"{path}: OpenCV cannot decode this image.")
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_mask(path: Path, value: Optional[int] = None) -> np.ndarray:
    """Read a mask PNG as bool: pixels equal to ``value``, or all non-zero when None."""
    mask = cv2.imread(str(require(path, "mask")), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise DatasetError(f"{path}: OpenCV cannot decode this mask.")
    return mask == value if value is not None else mask > 0


def finish_sample(name, left, right, disparity, nonocc, focal_px, baseline_m,
                  cx_left, cx_right, cy) -> StereoSample:
    """Check shapes agree and derive ``valid``, so every reader ends in the same convention."""
    if left.shape != right.shape:
        raise DatasetError(
            f"{name}: left {left.shape} and right {right.shape} images differ in size.")
    valid = None
    if disparity is not None:
        disparity = np.asarray(disparity, dtype=np.float32)
        if disparity.shape != left.shape[:2]:
            raise DatasetError(
                f"{name}: ground truth is {disparity.shape}, images are {left.shape[:2]}."
            )
        valid = np.isfinite(disparity)
        if nonocc is not None:
            nonocc = nonocc & valid
    if not (np.isfinite(focal_px) and focal_px > 0 and np.isfinite(baseline_m) and baseline_m > 0):
        raise DatasetError(f"{name}: calibration gives f={focal_px} px, baseline={baseline_m} m.")
    return StereoSample(name, left, right, disparity, valid, nonocc, float(focal_px),
                        float(baseline_m), float(cx_left), float(cx_right), float(cy))


def scene_name(scene_dir: Path, root: Path) -> str:
    """Name a scene by its path below ``root``, or by its folder name when it is the root."""
    relative = scene_dir.relative_to(root)
    return relative.as_posix() if relative.parts else scene_dir.name
