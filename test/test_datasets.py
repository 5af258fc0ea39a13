"""Dataset readers on synthetic folders in each native layout, with known calibration and GT.

The folders come from ``helpers.datasets``, whose builders the round-trip tests share: every
scene has the same ground truth ``d = 60 + x/16`` (raw, exact in binary and in KITTI's /256
PNGs), unknown in columns 0–1, and a non-occluded mask that excludes every fifth row (where the
datasets ship one).
"""

import numpy as np
import pytest
from helpers.datasets import (
    BASELINE_M,
    BUILDERS,
    CX_LEFT,
    CX_RIGHT,
    CY,
    FOCAL,
    HAS_NONOCC,
    HEIGHT,
    WIDTH,
    expected_gt,
    make_kitti2015,
    make_middlebury,
    nonocc_mask,
    texture,
)

from wave_stereo_ros.offline.datasets import FORMATS, DatasetError, find_scenes, read_dataset


def expected_calibration(format):
    """(f, baseline m, cx_left, cx_right, cy) that each synthetic layout encodes."""
    if format == "sceneflow":
        return 1050.0, 1.0, (WIDTH - 1) / 2, (WIDTH - 1) / 2, (HEIGHT - 1) / 2
    if format.startswith("kitti"):
        return FOCAL, BASELINE_M, CX_LEFT, CX_LEFT, CY
    return FOCAL, BASELINE_M, CX_LEFT, CX_RIGHT, CY


def test_every_format_has_a_builder():
    assert set(BUILDERS) == set(FORMATS)


@pytest.mark.parametrize("format", FORMATS)
def test_reader_returns_the_documented_convention(format, tmp_path):
    path, names = BUILDERS[format](tmp_path / format)
    samples = list(read_dataset(format, path))
    assert [sample.name for sample in samples] == names
    f, baseline, cx_left, cx_right, cy = expected_calibration(format)
    for index, sample in enumerate(samples):
        assert sample.left_rgb.dtype == np.uint8 and sample.left_rgb.shape == (HEIGHT, WIDTH, 3)
        np.testing.assert_array_equal(sample.left_rgb, texture(2 * index))
        np.testing.assert_array_equal(sample.right_rgb, texture(2 * index + 1))
        assert sample.disparity.dtype == np.float32
        np.testing.assert_array_equal(sample.disparity, expected_gt(format))
        np.testing.assert_array_equal(sample.valid, np.isfinite(expected_gt(format)))
        if format in HAS_NONOCC:
            np.testing.assert_array_equal(sample.nonocc, nonocc_mask() & sample.valid)
        else:
            assert sample.nonocc is None
        assert (sample.focal_px, sample.cx_left, sample.cx_right, sample.cy) == pytest.approx(
            (f, cx_left, cx_right, cy))
        assert sample.baseline_m == pytest.approx(baseline)


def test_middlebury_doffs_enters_cx_not_the_ground_truth(tmp_path):
    path, _ = make_middlebury(tmp_path)
    sample = next(read_dataset("middlebury", path / "trainingQ" / "Adirondack"))
    assert sample.name == "Adirondack"
    assert sample.cx_offset == pytest.approx(-6.0)  # cx_left − cx_right = −doffs
    # Depth from raw d follows Middlebury's Z = baseline·f / (d + doffs).
    d = sample.disparity[3, 10]
    assert FOCAL * sample.baseline_m / (d - sample.cx_offset) == pytest.approx(
        BASELINE_M * FOCAL / (d + 6.0))


def test_scenes_are_listed_lazily_and_load_on_demand(tmp_path):
    path, names = make_kitti2015(tmp_path)
    scenes = find_scenes("kitti2015", path / "training")
    assert [scene.name for scene in scenes] == names
    (path / "training" / "image_3" / "000001_10.png").unlink()  # listing happened before
    assert scenes[0].load().name == names[0]
    with pytest.raises(DatasetError, match="image_3/000001_10.png"):
        scenes[1].load()


def test_unknown_format_and_empty_folder_are_refused_clearly(tmp_path):
    with pytest.raises(DatasetError, match="choose one of"):
        find_scenes("kitti2099", tmp_path)
    with pytest.raises(DatasetError, match="No middlebury scenes"):
        find_scenes("middlebury", tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        find_scenes("eth3d", tmp_path / "missing")


def test_broken_calibration_names_the_file(tmp_path):
    path, _ = make_middlebury(tmp_path)
    calib = path / "trainingQ" / "Adirondack" / "calib.txt"
    calib.write_text("cam0=[1 2 3]\nbaseline=100\n")
    with pytest.raises(DatasetError, match="calib.txt: cam0 must be a 3×3 matrix"):
        find_scenes("middlebury", path)[0].load()


def test_kitti_without_calibration_is_refused(tmp_path):
    path, _ = make_kitti2015(tmp_path)
    for file in (path / "training" / "calib_cam_to_cam").iterdir():
        file.unlink()
    (path / "training" / "calib_cam_to_cam").rmdir()
    with pytest.raises(DatasetError, match="no calibration folder"):
        find_scenes("kitti2015", path)
