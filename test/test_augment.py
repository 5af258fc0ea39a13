"""Augmentations must keep the pair and its disparity geometrically consistent."""

import dataclasses

import cv2
import numpy as np
import pytest

from wave_stereo_ros.training.augment import (
    AugmentConfig,
    augment,
    camera_effects,
    erase_right_patches,
    random_crop,
    scale_and_stretch,
)
from wave_stereo_ros.training.synthetic import SyntheticConfig, SyntheticStereoDataset

SCENES = SyntheticStereoDataset(10, SyntheticConfig(height=96, width=160, max_disparity=40.0,
                                                    min_disparity_span=30.0,
                                                    non_lambertian_probability=0.0), seed=11)
NO_CAMERA = dict(gamma_probability=0.0, color_cast_probability=0.0, vignetting_probability=0.0,
                 sensor_noise_probability=0.0, jpeg_probability=0.0)
NO_PHOTOMETRIC = dict(asymmetric_color_probability=0.0, brightness=0.0, contrast=0.0,
                      saturation=0.0, hue=0.0, grayscale_probability=0.0, blur_probability=0.0,
                      noise_probability=0.0, erase_probability=0.0, **NO_CAMERA)
GREY = np.full((64, 128, 3), 128, np.uint8)


def near_layer_edges(layer_ids, radius=6):
    """Pixels within `radius` of a change of visible layer, where blur mixes surfaces."""
    edges = np.zeros(layer_ids.shape, np.uint8)
    edges[:, 1:] |= layer_ids[:, 1:] != layer_ids[:, :-1]
    edges[1:, :] |= layer_ids[1:, :] != layer_ids[:-1, :]
    return cv2.dilate(edges, np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)) > 0


def smooth_pair(index):
    """Return a blurred synthetic pair and the pixels far from any surface edge in both views."""
    view = SCENES.view(index)
    blur = [cv2.GaussianBlur(v, (0, 0), 2.0) for v in (view.left, view.right)]
    height, width = view.disparity.shape
    rows = np.arange(height)[:, None]
    x_right = np.clip(np.rint(np.arange(width)[None, :] - view.disparity), 0, width - 1)
    right_edges = near_layer_edges(view.right_layer)[rows, x_right.astype(int)]
    interior = view.non_occluded & ~near_layer_edges(view.left_layer) & ~right_edges
    return blur[0], blur[1], view.disparity, interior


def matching_error(left, right, disparity, valid):
    """Mean |left − right(x − d)| over valid pixels whose match lies inside the right view."""
    height, width = disparity.shape
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    warped = cv2.remap(right.astype(np.float32), x - disparity, y, cv2.INTER_LINEAR)
    valid = valid & (x - disparity >= 0)
    return np.abs(warped - left).mean(axis=2)[valid].mean()


@pytest.mark.parametrize("log2_scale, stretch, seed", [(0.5, 0.0, 0), (-0.3, 0.0, 0),
                                                       (0.2, 0.25, 2), (0.0, 0.25, 4)])
def test_scale_and_stretch_keep_the_pair_matching(log2_scale, stretch, seed):
    config = AugmentConfig(crop_size=(64, 96), min_log2_scale=log2_scale,
                           max_log2_scale=log2_scale, stretch_probability=1.0,
                           max_log2_stretch=stretch, **NO_PHOTOMETRIC)
    left, right, disparity, valid = smooth_pair(0)
    before = matching_error(left, right, disparity, valid)
    out = scale_and_stretch(left, right, disparity, valid, config, np.random.default_rng(seed))
    s_left, s_right, s_disp, s_valid = out
    scale_x = s_left.shape[1] / left.shape[1]
    assert abs(scale_x - 1) > 0.15  # else the unscaled comparison below would be blind
    assert s_valid.mean() > 0.2
    after = matching_error(s_left, s_right, s_disp, s_valid)
    # Disparity that was not rescaled (the classic bug) must match clearly worse.
    unscaled = matching_error(s_left, s_right, s_disp / scale_x, s_valid)
    assert after < 1.5 * before + 0.3
    assert unscaled > 2 * after
    np.testing.assert_allclose(np.median(s_disp[s_valid]) / np.median(disparity[valid]),
                               scale_x, rtol=0.1)


def test_full_augmentation_keeps_geometry_and_crop_size():
    config = AugmentConfig(crop_size=(64, 128), min_log2_scale=0.2, max_log2_scale=0.4,
                           **NO_PHOTOMETRIC)
    left, right, disparity, valid = smooth_pair(1)
    out = augment(left, right, disparity, valid, config, np.random.default_rng(3))
    a_left, a_right, a_disp, a_valid = out
    assert a_left.shape == a_right.shape == (64, 128, 3) and a_left.dtype == np.uint8
    assert a_disp.shape == a_valid.shape == (64, 128) and a_valid.dtype == bool
    before = matching_error(left, right, disparity, valid)
    assert matching_error(a_left, a_right, a_disp, a_valid) < 1.5 * before + 0.5


def test_crop_cuts_the_same_window_from_every_map():
    left, right, disparity, valid = smooth_pair(2)
    out = random_crop(left, right, disparity, valid, (32, 64), np.random.default_rng(1))
    c_left, c_right, c_disp, c_valid = out
    # Locate the window through the disparity map, then check the views share it.
    rows, cols = np.nonzero(np.all(
        np.lib.stride_tricks.sliding_window_view(disparity, (32, 64)) == c_disp, axis=(2, 3)))
    y0, x0 = rows[0], cols[0]
    np.testing.assert_array_equal(c_left, left[y0:y0 + 32, x0:x0 + 64])
    np.testing.assert_array_equal(c_right, right[y0:y0 + 32, x0:x0 + 64])


def test_photometric_changes_leave_disparity_alone_and_same_seed_repeats():
    config = AugmentConfig(crop_size=(64, 128), min_log2_scale=0.0, max_log2_scale=0.0,
                           stretch_probability=0.0, asymmetric_color_probability=1.0,
                           grayscale_probability=0.0, noise_probability=1.0,
                           blur_probability=1.0, erase_probability=1.0)
    left, right, disparity, valid = smooth_pair(3)
    first = augment(left, right, disparity, valid, config, np.random.default_rng(5))
    again = augment(left, right, disparity, valid, config, np.random.default_rng(5))
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    plain = augment(left, right, disparity, valid,
                    dataclasses.replace(config, **NO_PHOTOMETRIC), np.random.default_rng(5))
    assert not np.array_equal(first[0], plain[0])
    # At scale 1 the output maps are a window of the input's, bit for bit. Photometric draws
    # shift the random stream and so the window; find it through the disparity.
    kept = np.where(valid, disparity, 0).astype(np.float32)
    windows = np.lib.stride_tricks.sliding_window_view(kept, first[2].shape)
    found = []
    for out in (first, plain):
        rows, cols = np.nonzero(np.all(windows == out[2], axis=(2, 3)))
        assert len(rows) == 1  # the disparity is that window's, unchanged
        found.append((slice(rows[0], rows[0] + 64), slice(cols[0], cols[0] + 128)))
        np.testing.assert_array_equal(out[3], valid[found[-1]])
    # ...while the photometric changes did alter that window's colors, and plain did not.
    assert np.abs(first[0].astype(int) - left[found[0]]).mean() > 1.0
    np.testing.assert_array_equal(plain[0], left[found[1]])


def test_erasing_paints_right_patches_with_the_mean_color():
    config = AugmentConfig(crop_size=(64, 128), erase_probability=1.0, max_erased_patches=1)
    right = np.random.default_rng(0).integers(0, 255, (64, 128, 3), dtype=np.uint8)
    erased = erase_right_patches(right, config, np.random.default_rng(2))
    changed = np.any(erased != right, axis=2)
    assert changed.mean() > 0.005
    np.testing.assert_allclose(erased[changed].mean(axis=0), right.reshape(-1, 3).mean(0), atol=1)


def test_invalid_ground_truth_stays_invalid():
    left, right, disparity, valid = smooth_pair(4)
    disparity = disparity.copy()
    disparity[:, :80] = np.nan
    config = AugmentConfig(crop_size=(64, 128), min_log2_scale=0.3, max_log2_scale=0.3,
                           stretch_probability=0.0, **NO_PHOTOMETRIC)
    _, _, a_disp, a_valid = augment(left, right, disparity, np.ones_like(valid), config,
                                    np.random.default_rng(0))
    assert np.isfinite(a_disp).all()
    assert not a_valid.all() and (a_disp[a_valid] > 0).all()


def test_bad_crop_is_rejected():
    with pytest.raises(ValueError, match="at least 32x32"):
        AugmentConfig(crop_size=(16, 128))


def camera_only(**effects):
    return AugmentConfig(crop_size=(64, 128), **{**NO_CAMERA, **effects})


def test_gamma_and_color_cast_stay_in_range_and_differ_between_views():
    # Mid-grey 128 becomes 255·(128/255)^γ·g with γ in 2^±0.3 and g in 1 ± 0.08 per channel.
    config = camera_only(gamma_probability=1.0, color_cast_probability=1.0)
    low = 255 * (128 / 255) ** (2 ** 0.3) * 0.92
    high = 255 * (128 / 255) ** (2 ** -0.3) * 1.08
    left, right = camera_effects(GREY, GREY, config, np.random.default_rng(0))
    for view in (left, right):
        assert (view == view[0, 0]).all()  # no spatial effect
        assert low - 0.5 <= view.min() and view.max() <= high + 0.5
        assert len(set(view[0, 0])) > 1  # a cast, not a grey gain
    assert not np.array_equal(left, right)


def test_vignetting_darkens_the_corners_by_at_most_its_strength():
    config = camera_only(vignetting_probability=1.0, max_vignetting=0.4)
    left, right = camera_effects(GREY, GREY, config, np.random.default_rng(1))
    for view in (left, right):
        centre, corner = float(view[32, 64, 0]), float(view[0, 0, 0])
        assert centre >= 128 * (1 - 0.4 * 0.04) - 0.5  # r² <= 0.04 this near the centre
        # The centre may sit 10 % off the middle, so a corner's r² reaches 1.44.
        assert 128 * (1 - 0.4 * 1.44) - 0.5 <= corner < centre
    assert not np.array_equal(left, right)


def test_sensor_noise_is_independent_per_view_and_bounded():
    config = camera_only(sensor_noise_probability=1.0, max_sensor_noise=4.0)
    left, right = camera_effects(GREY, GREY, config, np.random.default_rng(2))
    noise = [view.astype(np.float64) - 128 for view in (left, right)]
    for n in noise:
        assert abs(n.mean()) < 0.3
        assert 0.1 < n.std() <= np.hypot(4.0, 4.0)
    assert abs(np.corrcoef(noise[0].ravel(), noise[1].ravel())[0, 1]) < 0.1


def test_jpeg_leaves_8x8_block_edges():
    left, right, _, _ = smooth_pair(0)
    left = np.ascontiguousarray(left[:64, :128])
    config = camera_only(jpeg_probability=1.0, jpeg_quality_range=(30, 30))
    coded, _ = camera_effects(left, left, config, np.random.default_rng(0))
    error = coded.astype(np.float64) - left
    jumps = np.abs(np.diff(error, axis=1)).mean(axis=(0, 2))  # jumps[j]: column j to j + 1
    at_edges = jumps[7::8].mean()
    inside = np.delete(jumps, np.s_[7::8]).mean()
    assert np.abs(error).mean() > 0.3
    assert at_edges > 1.5 * inside


def test_camera_effects_leave_geometry_alone():
    left, right, disparity, valid = smooth_pair(3)
    base = AugmentConfig(crop_size=(64, 128), **NO_PHOTOMETRIC)
    camera = dataclasses.replace(base, gamma_probability=1.0, color_cast_probability=1.0,
                                 vignetting_probability=1.0, sensor_noise_probability=1.0,
                                 jpeg_probability=1.0)
    plain = augment(left, right, disparity, valid, base, np.random.default_rng(4))
    shot = augment(left, right, disparity, valid, camera, np.random.default_rng(4))
    np.testing.assert_array_equal(plain[2], shot[2])
    np.testing.assert_array_equal(plain[3], shot[3])
    assert np.abs(plain[0].astype(int) - shot[0]).mean() > 1.0
