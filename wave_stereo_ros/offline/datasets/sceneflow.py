"""SceneFlow (FlyingThings3D, Monkaa, Driving): ``frames_finalpass`` PNGs with PFM disparity.

A left image ``.../frames_finalpass/<subset...>/left/0006.png`` pairs with ``.../right/0006.png``
and ``.../disparity/<subset...>/left/0006.pfm`` (``frames_cleanpass`` works the same way).
The calibration is the dataset's published one: f = 1050 px (450 px for Driving's
``15mm_focallength``), baseline 1.0 (Blender units, taken as metres), principal point at the
image centre ((W − 1)/2, (H − 1)/2).
"""

from functools import partial
from pathlib import Path
from typing import List

import numpy as np

from ..pfm import read_pfm
from ._common import Scene, finish_sample, read_rgb, require

PASSES = ("frames_finalpass", "frames_cleanpass")


def _load(name, left_path: Path, right_path: Path, disparity_path: Path):
    left = read_rgb(left_path)
    disparity = read_pfm(require(disparity_path, "SceneFlow disparity"))
    if disparity.ndim == 3:
        disparity = disparity[:, :, 0]
    disparity[~np.isfinite(disparity)] = np.nan
    focal = 450.0 if "15mm_focallength" in left_path.parts else 1050.0
    height, width = left.shape[:2]
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    return finish_sample(name, left, read_rgb(right_path), disparity, None, focal, 1.0, cx, cx, cy)


def find_sceneflow(path) -> List[Scene]:
    """List SceneFlow pairs under a dataset root, a ``frames_finalpass`` tree or one sequence."""
    root = require(Path(path), "SceneFlow folder")
    scenes = []
    for left_path in sorted(root.rglob("left/*.png")):
        parts = left_path.parts
        pass_index = max((i for i, part in enumerate(parts) if part in PASSES), default=None)
        if pass_index is None:
            continue
        relative = Path(*parts[pass_index + 1:])
        base = Path(*parts[:pass_index])
        right_path = base / parts[pass_index] / relative.parent.parent / "right" / relative.name
        disparity_path = (base / "disparity" / relative).with_suffix(".pfm")
        name = (relative.parent.parent / relative.stem).as_posix()
        if right_path.exists():
            scenes.append(Scene(name, partial(_load, name, left_path, right_path, disparity_path)))
    return scenes
