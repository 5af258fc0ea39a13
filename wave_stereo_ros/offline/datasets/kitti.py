"""KITTI 2012 and 2015 stereo: 16-bit disparity PNGs (value / 256, 0 = unknown) and P matrices.

Layouts (``training/`` or ``testing/``, or the dataset root above them):

- 2015: ``image_2/``, ``image_3/``, ``disp_occ_0/``, ``disp_noc_0/``, ``calib_cam_to_cam/``
  (``P_rect_02``/``P_rect_03``);
- 2012: ``colored_0/``, ``colored_1/`` (or grey ``image_0/``, ``image_1/``), ``disp_occ/``,
  ``disp_noc/``, ``calib/`` (``P0``/``P1``; the color images are aligned with them).

Only ``*_10.png`` frames are read: the ones the ground truth belongs to. The baseline is
``(P_left[0,3] − P_right[0,3]) / fx`` in metres.
"""

from functools import partial
from pathlib import Path
from typing import List, Sequence, Tuple

import cv2
import numpy as np

from ._common import DatasetError, Scene, finish_sample, first_existing, read_rgb, require

LAYOUTS = {
    "kitti2015": dict(
        images=(("image_2", "image_3"), ("colored_0", "colored_1")),
        occ=("disp_occ_0", "disp_occ"),
        noc=("disp_noc_0", "disp_noc"),
        calib=("calib_cam_to_cam", "calib"),
        projections=(("P_rect_02", "P_rect_03"), ("P2", "P3")),
    ),
    "kitti2012": dict(
        images=(("colored_0", "colored_1"), ("image_0", "image_1"), ("image_2", "image_3")),
        occ=("disp_occ", "disp_occ_0"),
        noc=("disp_noc", "disp_noc_0"),
        calib=("calib", "calib_cam_to_cam"),
        projections=(("P0", "P1"), ("P_rect_00", "P_rect_01")),
    ),
}


def read_kitti_disparity(path: Path) -> np.ndarray:
    """Read a KITTI 16-bit disparity PNG as float32 pixels with NaN where it is 0 (unknown)."""
    raw = cv2.imread(str(require(path, "KITTI disparity")), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise DatasetError(f"{path}: expected a single-channel 16-bit KITTI disparity PNG.")
    disparity = raw.astype(np.float32) / 256.0
    disparity[raw == 0] = np.nan
    return disparity


def read_kitti_projections(path: Path, keys: Sequence[Tuple[str, str]]):
    """Return the left and right 3×4 projection matrices from a KITTI calib text file."""
    entries = {}
    for line in require(path, "KITTI calibration").read_text().splitlines():
        key, _, values = line.partition(":")
        try:
            entries[key.strip()] = np.array(values.split(), dtype=np.float64)
        except ValueError:
            continue
    for left_key, right_key in keys:
        left, right = entries.get(left_key), entries.get(right_key)
        if left is not None and right is not None and left.size == 12 and right.size == 12:
            return left.reshape(3, 4), right.reshape(3, 4)
    wanted = " or ".join(f"{a}/{b}" for a, b in keys)
    raise DatasetError(f"{path}: no {wanted} projection matrices (12 numbers each).")


def _load(name, left_path, right_path, occ_path, noc_path, calib_path, projections):
    p_left, p_right = read_kitti_projections(calib_path, projections)
    focal = p_left[0, 0]
    disparity = nonocc = None
    if noc_path is not None:
        nonocc = np.isfinite(read_kitti_disparity(noc_path))
    if occ_path is not None:
        disparity = read_kitti_disparity(occ_path)
    elif noc_path is not None:
        disparity = read_kitti_disparity(noc_path)
    return finish_sample(
        name, read_rgb(left_path), read_rgb(right_path), disparity, nonocc, focal,
        (p_left[0, 3] - p_right[0, 3]) / focal, p_left[0, 2], p_right[0, 2], p_left[1, 2],
    )


def _split_dirs(root: Path, layout) -> List[Path]:
    """Folders holding a KITTI image pair: ``root`` itself, or its children (training/...)."""
    def has_images(folder):
        return any((folder / a).is_dir() and (folder / b).is_dir() for a, b in layout["images"])
    if has_images(root):
        return [root]
    return sorted(child for child in root.iterdir() if child.is_dir() and has_images(child))


def _find(format: str, path) -> List[Scene]:
    layout = LAYOUTS[format]
    root = require(Path(path), f"{format} dataset folder")
    scenes = []
    for split in _split_dirs(root, layout):
        left_dir, right_dir = next(
            (split / a, split / b) for a, b in layout["images"]
            if (split / a).is_dir() and (split / b).is_dir()
        )
        calib_dir = first_existing(split, layout["calib"])
        if calib_dir is None:
            raise DatasetError(f"{split}: no calibration folder ({' or '.join(layout['calib'])}).")
        occ_dir = first_existing(split, layout["occ"])
        noc_dir = first_existing(split, layout["noc"])
        for left_path in sorted(left_dir.glob("*_10.png")):
            frame = left_path.stem
            calib_path = calib_dir / f"{frame[:-3]}.txt"

            def gt(folder):
                found = folder / left_path.name if folder else None
                return found if found and found.exists() else None

            scenes.append(Scene(f"{split.name}/{frame}", partial(
                _load, f"{split.name}/{frame}", left_path, right_dir / left_path.name,
                gt(occ_dir), gt(noc_dir), calib_path, layout["projections"])))
    return scenes


find_kitti2012 = partial(_find, "kitti2012")
find_kitti2015 = partial(_find, "kitti2015")
