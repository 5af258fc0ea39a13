"""Middlebury 2014/2021 (and MiddEval3) and ETH3D two-view: ``im0/im1``, PFM GT, ``calib.txt``.

``calib.txt`` holds ``cam0=[f 0 cx0; 0 f cy; 0 0 1]``, ``cam1=[...]``, ``doffs`` (= cx1 − cx0),
``baseline`` in millimetres, ``width``, ``height``, ``ndisp``. The PFM disparity is the raw
``d = xL − xR`` (inf where unknown), so depth is ``Z = baseline · f / (d + doffs)``; here that
offset is carried as ``cx_left``/``cx_right`` (``cx_left − cx_right = −doffs``), never folded
into the ground truth. ``mask0nocc.png`` marks non-occluded pixels with 255.

ETH3D ships its ground truth in a sibling tree (``two_view_training_gt/<scene>/``); it is found
there when it is not inside the scene folder.
"""

import re
import warnings
from functools import partial
from pathlib import Path
from typing import Dict, List

import numpy as np

from ..pfm import read_pfm
from ._common import (
    DatasetError,
    Scene,
    finish_sample,
    first_existing,
    read_mask,
    read_rgb,
    require,
    scene_name,
)


def parse_calib(path: Path) -> Dict[str, object]:
    """Parse a Middlebury/ETH3D ``calib.txt`` into numbers (cam0/cam1 as 3×3 arrays)."""
    calib: Dict[str, object] = {}
    for line in require(path, "calib.txt").read_text().splitlines():
        key, sep, value = line.partition("=")
        if not sep:
            continue
        key, value = key.strip(), value.strip()
        if key in ("cam0", "cam1"):
            numbers = re.findall(r"[-+0-9.eE]+", value)
            if len(numbers) != 9:
                raise DatasetError(f"{path}: {key} must be a 3×3 matrix, got {value!r}.")
            calib[key] = np.array(numbers, dtype=np.float64).reshape(3, 3)
        else:
            try:
                calib[key] = float(value)
            except ValueError:
                calib[key] = value
    for key in ("cam0", "cam1", "baseline"):
        if key not in calib:
            raise DatasetError(f"{path}: calib.txt has no {key}= line.")
    return calib


def _load(name, scene_dir: Path, gt_dirs, gt_names):
    calib = parse_calib(scene_dir / "calib.txt")
    cam0, cam1 = calib["cam0"], calib["cam1"]
    doffs = calib.get("doffs")
    if isinstance(doffs, float) and abs((cam1[0, 2] - cam0[0, 2]) - doffs) > 0.01:
        warnings.warn(f"{scene_dir}/calib.txt: doffs={doffs} differs from cx1 − cx0 = "
                      f"{cam1[0, 2] - cam0[0, 2]:.3f}; using the camera matrices.", stacklevel=2)
    disparity = nonocc = None
    for gt_dir in gt_dirs:
        gt_path = first_existing(gt_dir, gt_names)
        if gt_path is not None:
            disparity = read_pfm(gt_path)
            if disparity.ndim != 2:
                raise DatasetError(f"{gt_path}: disparity PFM must be single-channel (Pf).")
            disparity[~np.isfinite(disparity)] = np.nan
            mask_path = gt_dir / "mask0nocc.png"
            if mask_path.exists():
                nonocc = read_mask(mask_path, 255)
            break
    return finish_sample(
        name, read_rgb(scene_dir / "im0.png"), read_rgb(scene_dir / "im1.png"), disparity,
        nonocc, cam0[0, 0], calib["baseline"] / 1000.0, cam0[0, 2], cam1[0, 2], cam0[1, 2],
    )


def _find(path, gt_names, gt_tree_suffix) -> List[Scene]:
    root = require(Path(path), "dataset folder")
    scene_dirs = [root] if (root / "im0.png").exists() else sorted(
        calib.parent for calib in root.rglob("calib.txt") if (calib.parent / "im0.png").exists())
    scenes = []
    for scene_dir in scene_dirs:
        gt_dirs = [scene_dir]
        if gt_tree_suffix:
            gt_dirs.append(scene_dir.parent.with_name(scene_dir.parent.name + gt_tree_suffix)
                           / scene_dir.name)
        name = scene_name(scene_dir, root)
        scenes.append(Scene(name, partial(_load, name, scene_dir, gt_dirs, gt_names)))
    return scenes


find_middlebury = partial(_find, gt_names=("disp0.pfm", "disp0GT.pfm"), gt_tree_suffix="")
find_eth3d = partial(_find, gt_names=("disp0GT.pfm",), gt_tree_suffix="_gt")
