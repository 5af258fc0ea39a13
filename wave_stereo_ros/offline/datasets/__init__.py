"""Stereo benchmark readers for their native layouts, shared by the offline tools and training.

Every reader yields :class:`StereoSample` in **one convention**, whatever the dataset stores:

- ``disparity`` is the raw pixel disparity ``d = xL − xR`` of the left image (float32 H×W),
  with **NaN where the ground truth is unknown** (KITTI's 0, Middlebury/ETH3D's inf, Booster's
  masked pixels all become NaN). It is ``None`` when the folder has no ground truth (test splits).
- ``valid`` is ``np.isfinite(disparity)`` (bool H×W), ``nonocc`` the non-occluded subset where the
  dataset ships one (KITTI ``disp_noc``, Middlebury/ETH3D ``mask0nocc`` = 255), else ``None``.
- ``focal_px``, ``baseline_m``, ``cx_left``, ``cx_right``, ``cy`` describe the rectified pair.
  When the principal points differ (Middlebury: ``cx_right − cx_left = doffs``), depth is
  ``Z = f·T / (d − (cx_left − cx_right))`` — the DisparityImage stores exactly that shifted
  ``d' = d − (cx_left − cx_right)``, like stereo_image_proc, and evaluation undoes it.

Usage::

    from wave_stereo_ros.offline.datasets import find_scenes, read_dataset
    for sample in read_dataset("middlebury", "/data/MiddEval3/trainingQ"):
        ...
    scenes = find_scenes("kitti2015", "/data/kitti2015")   # random access, loads lazily
    sample = scenes[3].load()

``path`` is a dataset root (every scene below it) or a single scene folder. Scene names are
stable for a given ``path`` (relative to it), which is how ``evaluate --gt-dir`` matches frames
that ``dataset_to_bag`` recorded.
"""

from typing import Callable, Dict, Iterator, List

from ._common import DatasetError, Scene, StereoSample
from .booster import find_booster
from .kitti import find_kitti2012, find_kitti2015
from .middlebury import find_eth3d, find_middlebury
from .sceneflow import find_sceneflow

FINDERS: Dict[str, Callable[..., List[Scene]]] = {
    "kitti2012": find_kitti2012,
    "kitti2015": find_kitti2015,
    "middlebury": find_middlebury,
    "eth3d": find_eth3d,
    "sceneflow": find_sceneflow,
    "booster": find_booster,
}
FORMATS = tuple(FINDERS)


def find_scenes(format: str, path) -> List[Scene]:
    """List the scenes of a dataset folder without loading images (for random access)."""
    if format not in FINDERS:
        raise DatasetError(
            f"Unknown dataset format {format!r}; choose one of {', '.join(FORMATS)}.")
    scenes = FINDERS[format](path)
    if not scenes:
        raise DatasetError(
            f"No {format} scenes found under {path}; check the path points at the dataset root "
            f"or one scene folder in the native {format} layout."
        )
    return scenes


def read_dataset(format: str, path) -> Iterator[StereoSample]:
    """Yield every sample of a dataset folder in name order, loading one at a time."""
    for scene in find_scenes(format, path):
        yield scene.load()


__all__ = ["DatasetError", "FORMATS", "Scene", "StereoSample", "find_scenes", "read_dataset"]
