"""The procedural dataset's disparity must be exact and its occlusions correct."""

import cv2
import numpy as np
import pytest

from wave_stereo_ros.training.synthetic import (
    TEXTURE_FILES,
    SyntheticConfig,
    SyntheticStereoDataset,
    load_textures,
    random_scene,
    render,
)

LAMBERTIAN = SyntheticConfig(height=96, width=160, non_lambertian_probability=0.0,
                             max_disparity=48.0)


def warp_right_to_left(right, disparity):
    """Sample the right image at x − d (bilinear), i.e. where each left pixel should be."""
    height, width = disparity.shape
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    return cv2.remap(right.astype(np.float32), x - disparity, y, cv2.INTER_LINEAR)


def same_surface_mask(view):
    """Non-occluded left pixels whose two right-image interpolation taps lie on their layer."""
    height, width = view.disparity.shape
    rows = np.arange(height)[:, None]
    x_right = np.arange(width)[None, :] - view.disparity
    x0 = np.clip(np.floor(x_right).astype(int), 0, width - 1)
    x1 = np.clip(x0 + 1, 0, width - 1)
    return (view.non_occluded & (view.right_layer[rows, x0] == view.left_layer)
            & (view.right_layer[rows, x1] == view.left_layer))


def photometric_error(view, disparity):
    """Mean absolute RGB difference between the left image and the warped right image."""
    mask = same_surface_mask(view)
    error = np.abs(warp_right_to_left(view.right, disparity) - view.left).mean(axis=2)
    return error[mask].mean(), mask.mean()


def test_motorcycle_is_never_a_texture():
    assert not any("motorcycle" in name for name in TEXTURE_FILES)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warping_right_by_ground_truth_reproduces_left_with_smooth_textures(seed):
    # Smooth textures make bilinear resampling nearly lossless, so any residual would be a
    # geometry error; half a pixel of disparity error must show clearly.
    textures = [cv2.GaussianBlur(t, (0, 0), 4.0) for t in load_textures()]
    view = render(random_scene(np.random.default_rng(seed), LAMBERTIAN, textures), 96, 160)
    exact, coverage = photometric_error(view, view.disparity)
    shifted, _ = photometric_error(view, view.disparity + 0.5)
    assert coverage > 0.4
    assert exact < 0.35
    assert shifted > 2 * exact


def test_warping_with_photographs_matches_on_visible_pixels():
    dataset = SyntheticStereoDataset(10, LAMBERTIAN, seed=3)
    errors = []
    for index in range(4):
        view = dataset.view(index)
        exact, _ = photometric_error(view, view.disparity)
        shifted, _ = photometric_error(view, view.disparity + 1.0)
        assert exact < shifted
        errors.append(exact)
    assert np.median(errors) < 1.5  # grey levels, from texture resampling only


def test_occluded_pixels_really_are_hidden():
    # Left pixels marked occluded (but landing inside the right image) must meet a different,
    # nearer layer there: at least one of the two neighbouring right pixels shows it.
    dataset = SyntheticStereoDataset(10, LAMBERTIAN, seed=5)
    hidden, total = 0, 0
    for index in range(4):
        view = dataset.view(index)
        height, width = view.disparity.shape
        x_right = np.arange(width)[None, :] - view.disparity
        occluded = ~view.non_occluded & (x_right >= 0) & (x_right <= width - 1)
        rows = np.broadcast_to(np.arange(height)[:, None], x_right.shape)[occluded]
        x0 = np.floor(x_right[occluded]).astype(int)
        x1 = np.minimum(x0 + 1, width - 1)
        own = view.left_layer[occluded]
        hidden += np.sum((view.right_layer[rows, x0] != own) | (view.right_layer[rows, x1] != own))
        total += occluded.sum()
    assert total > 50
    assert hidden / total > 0.9


def test_items_are_deterministic_and_varied():
    dataset = SyntheticStereoDataset(10, LAMBERTIAN, seed=7)
    left_a, right_a, disp_a, valid_a = dataset[2]
    left_b, _, disp_b, _ = dataset[2]
    left_c, _, disp_c, _ = dataset[3]
    np.testing.assert_array_equal(left_a, left_b)
    np.testing.assert_array_equal(disp_a, disp_b)
    assert not np.array_equal(disp_a, disp_c)
    assert left_a.shape == right_a.shape == (96, 160, 3) and left_a.dtype == np.uint8
    assert disp_a.dtype == np.float32 and valid_a.all() and (disp_a > 0).all()
    assert disp_a.max() <= LAMBERTIAN.max_disparity + 1e-3


def test_non_lambertian_views_differ_where_geometry_agrees():
    config = SyntheticConfig(height=96, width=160, non_lambertian_probability=1.0)
    view = SyntheticStereoDataset(10, config, seed=3).view(1)
    layers_ok = same_surface_mask(view)
    error = np.abs(warp_right_to_left(view.right, view.disparity) - view.left).mean(axis=2)
    assert error[layers_ok].mean() > 2.0


def test_bad_config_is_rejected_with_a_reason():
    with pytest.raises(ValueError, match="max_slant"):
        SyntheticConfig(max_slant=0.9)
