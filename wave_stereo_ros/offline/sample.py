"""The bundled real sample: Middlebury 2014 *Motorcycle*, 4× down-sampled, from scikit-image.

``python -m wave_stereo_ros.offline.sample OUTPUT_BAG`` writes it as a one-frame bag in the
``dataset_to_bag`` layout (pair, camera_infos, ``/stereo/gt/disparity``). It is built at setup
time from the installed scikit-image wheel, so no binary is committed.

Calibration (scikit-image's docstring for ``stereo_motorcycle``, i.e. Middlebury's
``calib.txt`` — cam0 fx 3979.911, cx 1244.772, cy 1019.507, cam1 cx 1369.115, doffs 124.343,
baseline 193.001 mm, 2964×1988 — divided by 4): f = 994.978 px, cx_left = 311.193 px,
cx_right = 311.193 + 31.086 = 342.279 px, cy = 254.877 px, T = 0.193001 m (741 = 2964/4
columns; the 500 rows are 3 more than 1988/4, padding at the bottom that leaves cy as is; the
full-size numbers are recalled from Middlebury's calib.txt and agree with scikit-image's).
The ground truth (``motorcycle_disp.npz``) is raw d = xL − xR, 7.2–59.9 px, inf (here NaN)
where unknown (7 %); ×4 that is 29–240 px, inside the full-size range vmin 23 … vmax 245
(ndisp 270), and warping the right image by it reproduces the left one, which is how the
convention was checked.
This pair is a held-out check: never train or tune on it.
"""

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np

from ..pipeline.bagio import DEFAULT_STORAGE, STORAGES, BagError
from .dataset_to_bag import write_bag
from .datasets import DatasetError, StereoSample
from .datasets._common import finish_sample, read_rgb

NAME = "middlebury2014/Motorcycle"
FOCAL_PX = 3979.911 / 4
CX_LEFT = 1244.772 / 4
CX_RIGHT = 1369.115 / 4
CY = 1019.507 / 4
BASELINE_M = 0.193001


def skimage_data_dir() -> Path:
    """Locate scikit-image's bundled data folder without importing (or downloading) anything."""
    spec = importlib.util.find_spec("skimage")
    if spec is None or spec.origin is None:
        raise DatasetError("scikit-image is not installed; `pip install scikit-image` provides "
                           "the Motorcycle sample.")
    return Path(spec.origin).parent / "data"


def load_motorcycle() -> StereoSample:
    """Return the Motorcycle pair with its ground truth and calibration."""
    data = skimage_data_dir()
    gt_path = data / "motorcycle_disp.npz"
    if not gt_path.exists():
        raise DatasetError(f"{gt_path} is missing; this scikit-image wheel lacks the sample.")
    with np.load(gt_path) as archive:
        disparity = archive["arr_0"].astype(np.float32)
    disparity[~np.isfinite(disparity)] = np.nan
    return finish_sample(NAME, read_rgb(data / "motorcycle_left.png"),
                         read_rgb(data / "motorcycle_right.png"), disparity, None,
                         FOCAL_PX, BASELINE_M, CX_LEFT, CX_RIGHT, CY)


def write_sample_bag(output_bag, storage: str = DEFAULT_STORAGE) -> None:
    """Write the sample bag that the README's first command replays."""
    write_bag([load_motorcycle()], output_bag, storage)


def main(argv=None) -> int:
    """Entry point: ``python -m wave_stereo_ros.offline.sample OUTPUT_BAG``."""
    parser = argparse.ArgumentParser(
        prog="python -m wave_stereo_ros.offline.sample",
        description="Write the bundled Middlebury Motorcycle sample as a rosbag2 bag.")
    parser.add_argument("output_bag", help="new rosbag2 folder to create")
    parser.add_argument("--storage", choices=tuple(STORAGES), default=DEFAULT_STORAGE)
    args = parser.parse_args(argv)
    try:
        write_sample_bag(args.output_bag, args.storage)
    except (DatasetError, BagError) as error:
        print(f"sample: {error}", file=sys.stderr)
        return 1
    print(f"sample: wrote {NAME} to {args.output_bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
