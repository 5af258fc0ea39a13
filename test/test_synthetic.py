"""The procedural dataset's disparity must be exact and its occlusions correct."""

from dataclasses import replace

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
                             max_disparity=48.0, near_max_disparity=96.0)
# One element at a time: every optional scene element off, each test turns one on.
PLAIN = replace(LAMBERTIAN, ground_probability=0.0, thin_probability=0.0,
                curved_probability=0.0, periodic_probability=0.0,
                flat_background_probability=0.0, near_probability=0.0,
                textureless_probability=0.0)


def warp_right_to_left(right, disparity):
    """Sample the right image at x − d (bilinear), i.e. where each left pixel should be."""
    height, width = disparity.shape
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    return cv2.remap(right.astype(np.float32), x - disparity, y, cv2.INTER_LINEAR)


def same_surface_mask(view, disparity=None):
    """Non-occluded left pixels whose two right-image interpolation taps lie on their layer."""
    disparity = view.disparity if disparity is None else disparity
    height, width = view.disparity.shape
    rows = np.arange(height)[:, None]
    x_right = np.arange(width)[None, :] - disparity
    x0 = np.clip(np.floor(x_right).astype(int), 0, width - 1)
    x1 = np.clip(x0 + 1, 0, width - 1)
    inside = (x_right >= 0) & (x_right <= width - 1)
    return (view.non_occluded & inside & (view.right_layer[rows, x0] == view.left_layer)
            & (view.right_layer[rows, x1] == view.left_layer))


def photometric_error(view, disparity, where=True):
    """Mean absolute RGB difference between the left image and the warped right image."""
    mask = same_surface_mask(view) & where
    error = np.abs(warp_right_to_left(view.right, disparity) - view.left).mean(axis=2)
    return error[mask].mean(), mask.mean()


SMOOTH_TEXTURES = None


def smooth_view(config, seed):
    """Render scene `seed` with blurred photographs, so bilinear warping is nearly lossless."""
    global SMOOTH_TEXTURES
    if SMOOTH_TEXTURES is None:
        SMOOTH_TEXTURES = [cv2.GaussianBlur(t, (0, 0), 4.0) for t in load_textures()]
    layers = random_scene(np.random.default_rng(seed), config, SMOOTH_TEXTURES)
    return render(layers, config.height, config.width)


def of_kind(view, kind):
    """Left pixels that show a layer of this kind."""
    ids = [k for k, layer in enumerate(view.layers) if layer.kind == kind]
    return np.isin(view.left_layer, ids)


def assert_exact_on(views, kind, min_pixels=500):
    """Warping by the ground truth matches on the element; half a pixel off clearly does not.

    Errors are pooled over the views' pixels of layers of `kind` (both taps on the layer).
    """
    exact, shifted = [], []
    for view in views:
        mask = same_surface_mask(view) & of_kind(view, kind)
        for errors, offset in ((exact, 0.0), (shifted, 0.5)):
            warped = warp_right_to_left(view.right, view.disparity + offset)
            errors.append(np.abs(warped - view.left).mean(axis=2)[mask])
    exact, shifted = np.concatenate(exact), np.concatenate(shifted)
    assert exact.size >= min_pixels, f"only {exact.size} pixels of {kind} layers to judge"
    assert exact.mean() < 0.35
    assert shifted.mean() > 2 * exact.mean()


def test_motorcycle_is_never_a_texture():
    assert not any("motorcycle" in name for name in TEXTURE_FILES)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warping_right_by_ground_truth_reproduces_left_with_smooth_textures(seed):
    # Smooth textures make bilinear resampling nearly lossless, so any residual would be a
    # geometry error; half a pixel of disparity error must show clearly.
    # Periodic patterns are procedural and sharp, so they are checked on their own below.
    view = smooth_view(replace(LAMBERTIAN, periodic_probability=0.0), seed)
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
    assert disp_a.max() <= LAMBERTIAN.near_max_disparity + 1e-3


def test_non_lambertian_views_differ_where_geometry_agrees():
    config = SyntheticConfig(height=96, width=160, non_lambertian_probability=1.0)
    view = SyntheticStereoDataset(10, config, seed=3).view(1)
    layers_ok = same_surface_mask(view)
    error = np.abs(warp_right_to_left(view.right, view.disparity) - view.left).mean(axis=2)
    assert error[layers_ok].mean() > 2.0


def test_bad_config_is_rejected_with_a_reason():
    with pytest.raises(ValueError, match="max_slant"):
        SyntheticConfig(max_slant=0.9)
    with pytest.raises(ValueError, match="max_slant"):
        SyntheticConfig(max_slant=0.3, max_bump_slope=0.3)
    with pytest.raises(ValueError, match="ground_slope"):
        SyntheticConfig(ground_slope=(0.6, 0.15))
    with pytest.raises(ValueError, match="near_max_disparity"):
        SyntheticConfig(near_max_disparity=100.0)


def test_ground_plane_is_strongly_slanted_nearest_at_the_bottom_and_exact():
    config = replace(PLAIN, ground_probability=1.0)
    views = [smooth_view(config, seed) for seed in range(4)]
    for view in views:
        ground = of_kind(view, "ground")
        assert ground.mean() > 0.1
        # A plane d = a·x + b·y + c: the gain per row is b everywhere, drawn in ground_slope.
        both = ground[1:] & ground[:-1]
        per_row = (view.disparity[1:] - view.disparity[:-1])[both]
        assert 0.15 <= per_row.min() and per_row.max() <= 0.6
        assert per_row.max() - per_row.min() < 1e-4
        assert view.disparity[ground].max() - view.disparity[ground].min() > 7.0
    assert_exact_on(views, "ground")


def test_ground_disparity_changes_by_tens_of_pixels_at_the_default_size():
    config = replace(PLAIN, height=192, width=384, max_disparity=128.0,
                     near_max_disparity=188.0, ground_probability=1.0)
    changes = []
    for seed in range(3):
        view = SyntheticStereoDataset(10, config, seed=seed).view(0)
        ground = of_kind(view, "ground")
        changes.append(view.disparity[ground].max() - view.disparity[ground].min())
    assert min(changes) > 15.0 and max(changes) > 30.0


def test_thin_structures_are_narrower_than_their_width_range():
    # Bars of 1-2 px: no pixel of a thin layer lies more than 1.5 px inside it, so every
    # rod, slat and spoke is at most 3 px across (crossings included).
    config = replace(PLAIN, thin_probability=1.0, thin_width=(1.0, 2.0))
    thin_pixels = 0
    for seed in range(3):
        view = SyntheticStereoDataset(10, config, seed=seed).view(0)
        for k, layer in enumerate(view.layers):
            if layer.kind == "thin":
                mask = np.pad((view.left_layer == k).astype(np.uint8), 1)
                thin_pixels += int(mask.sum())
                if mask.any():
                    assert cv2.distanceTransform(mask, cv2.DIST_L2, 5).max() <= 1.5
    assert thin_pixels > 3000


def test_thin_structures_are_exact():
    config = replace(PLAIN, thin_probability=1.0)
    assert_exact_on([smooth_view(config, seed) for seed in range(3)], "thin")


def test_curved_surfaces_invert_to_a_hundredth_of_a_pixel_and_are_not_planar():
    config = replace(PLAIN, curved_probability=1.0)
    rng = np.random.default_rng(0)
    curved = [layer for seed in range(4)
              for layer in random_scene(np.random.default_rng(seed), config)
              if layer.bumps is not None]
    assert len(curved) >= 8
    y, x_right = np.mgrid[-20:116, -60:220].astype(np.float64)
    x_right = x_right + rng.uniform(0, 1, x_right.shape)
    for layer in curved:
        x_left = layer.left_x_from_right(x_right, y)
        residual = x_left - layer.disparity(x_left, y) - x_right
        assert np.abs(residual).max() < 0.01
        # Second differences of a plane vanish; the bumps bend the surface.
        bend = np.abs(np.diff(layer.disparity(x_right, y), 2, axis=1)).max()
        assert bend > 1e-4


def test_curved_surfaces_are_exact():
    config = replace(PLAIN, curved_probability=1.0)
    assert_exact_on([smooth_view(config, seed) for seed in range(3)], "object")


def test_periodic_patterns_match_at_whole_periods_only():
    # Stripes glued to a plane d = a·x + b·y + c repeat every period/|cos θ| pixels along a
    # left row and (1 − a) times that along a right row: warping by the ground truth plus one
    # such period matches as well as the truth, half a period does not.
    config = replace(PLAIN, periodic_probability=1.0, periodic_period=(8.0, 16.0))
    checked = 0
    for seed in range(6):
        view = SyntheticStereoDataset(10, config, seed=seed).view(0)
        for k, layer in enumerate(view.layers):
            if layer.pattern is None or layer.pattern[1] or abs(layer.texture_affine[0, 0]) < 0.5:
                continue
            period = float(layer.pattern[0] / abs(layer.texture_affine[0, 0])
                           * (1 - layer.plane[0]))
            assert 8.0 <= layer.pattern[0] <= 16.0
            mask = view.left_layer == k
            for offset in (0.5 * period, period):
                mask &= same_surface_mask(view, view.disparity + offset)
            mask &= same_surface_mask(view)
            if mask.sum() < 100:
                continue
            checked += 1
            errors = {offset: np.abs(warp_right_to_left(view.right, view.disparity + offset)
                                     - view.left).mean(axis=2)[mask].mean()
                      for offset in (0.0, 0.5 * period, period)}
            assert errors[period] < 2 * errors[0.0] + 1.0
            assert errors[0.5 * period] > 5 * errors[0.0] + 5.0
    assert checked >= 2


def test_flat_scenes_have_large_textureless_regions():
    config = replace(PLAIN, flat_background_probability=1.0)
    covered = []
    for seed in range(3):
        view = SyntheticStereoDataset(10, config, seed=seed).view(0)
        background = of_kind(view, "background")
        assert len(np.unique(view.left[background], axis=0)) == 1
        covered.append(background.mean())
    assert np.mean(covered) > 0.3


def test_near_objects_reach_past_150_px_stay_supervised_and_are_exact():
    config = replace(PLAIN, height=192, width=384, max_disparity=128.0,
                     near_max_disparity=188.0, near_probability=1.0)
    views = [smooth_view(config, seed) for seed in range(4)]
    nearest = []
    for view in views:
        near = of_kind(view, "near") & view.non_occluded
        assert view.disparity.max() <= 188.0 + 1e-3  # the loss ignores 192 and beyond
        if near.any():
            assert view.disparity[near].min() >= 128.0 - 1e-3
            nearest.append(view.disparity[near].max())
    assert len(nearest) >= 3 and max(nearest) > 150.0
    assert_exact_on(views, "near")
