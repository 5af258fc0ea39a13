"""CREStereo-style augmentation that keeps images and disparity geometrically consistent.

Photometric changes (asymmetric color jitter, grayscale, blur, region noise, erasing of
right-image patches, and the cameras' own effects on the final crop: per-view gamma, color
cast and vignetting, sensor noise, JPEG) leave disparity untouched. Spatial changes do not:
a horizontal scale
sx multiplies disparity by sx, a vertical scale leaves it alone, and a crop taken at the same
place in both views keeps it. Every random draw comes from the caller's numpy Generator, so a
sample's augmentation is a pure function of its seed (resumed and DDP runs reproduce it).
"""

from dataclasses import dataclass
from typing import Tuple

import cv2
import numpy as np
import torch
import torchvision.transforms.functional as tvf


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation ranges; scales are log2 factors, probabilities are per sample."""

    crop_size: Tuple[int, int] = (320, 720)
    min_log2_scale: float = -0.2
    max_log2_scale: float = 0.4
    stretch_probability: float = 0.8
    max_log2_stretch: float = 0.2
    brightness: float = 0.4
    contrast: float = 0.4
    saturation: float = 0.4
    hue: float = 0.5 / 3.14
    asymmetric_color_probability: float = 0.2
    grayscale_probability: float = 0.1
    blur_probability: float = 0.2
    max_blur_sigma: float = 1.5
    noise_probability: float = 0.2
    max_noise_std: float = 8.0
    erase_probability: float = 0.5
    max_erased_patches: int = 2
    erase_size_range: Tuple[float, float] = (0.1, 0.3)  # fraction of the crop's sides
    # Camera effects on the crop, drawn per pair; magnitudes differ per view.
    gamma_probability: float = 0.2
    max_log2_gamma: float = 0.3
    color_cast_probability: float = 0.2
    max_color_cast: float = 0.08  # per-channel gain deviation
    vignetting_probability: float = 0.2
    max_vignetting: float = 0.4  # darkening in the crop's corners
    sensor_noise_probability: float = 0.3
    max_sensor_noise: float = 4.0  # grey levels of read noise, and of shot noise at mid-grey
    jpeg_probability: float = 0.2
    jpeg_quality_range: Tuple[int, int] = (30, 90)

    def __post_init__(self):
        """Reject crops the network cannot take and inverted ranges."""
        height, width = self.crop_size
        if height < 32 or width < 32:
            raise ValueError(
                f"crop_size {self.crop_size} must be at least 32x32 (the network works at "
                "1/32 resolution internally; other sizes are padded to multiples of 32)"
            )
        if self.min_log2_scale > self.max_log2_scale:
            raise ValueError("min_log2_scale must not exceed max_log2_scale")


def _jitter_color(image: np.ndarray, config: AugmentConfig, rng: np.random.Generator):
    """Apply brightness/contrast/saturation/hue changes in a random order (ColorJitter's)."""
    tensor = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)
    adjustments = [
        (tvf.adjust_brightness, rng.uniform(1 - config.brightness, 1 + config.brightness)),
        (tvf.adjust_contrast, rng.uniform(1 - config.contrast, 1 + config.contrast)),
        (tvf.adjust_saturation, rng.uniform(1 - config.saturation, 1 + config.saturation)),
        (tvf.adjust_hue, rng.uniform(-config.hue, config.hue)),
    ]
    for position in rng.permutation(len(adjustments)):
        adjust, factor = adjustments[position]
        tensor = adjust(tensor, float(factor))
    return tensor.permute(1, 2, 0).numpy()


def photometric(left, right, config: AugmentConfig, rng: np.random.Generator):
    """Color jitter (sometimes different per view), grayscale, blur and region noise."""
    if rng.random() < config.asymmetric_color_probability:
        left, right = _jitter_color(left, config, rng), _jitter_color(right, config, rng)
    else:
        both = _jitter_color(np.concatenate([left, right], axis=0), config, rng)
        left, right = both[: left.shape[0]], both[left.shape[0]:]
    if rng.random() < config.grayscale_probability:
        left, right = (np.repeat(cv2.cvtColor(v, cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)
                       for v in (left, right))
    views = []
    for view in (left, right):
        view = view.astype(np.float32)
        if rng.random() < config.blur_probability:
            view = cv2.GaussianBlur(view, (0, 0), rng.uniform(0.1, config.max_blur_sigma))
        if rng.random() < config.noise_probability:
            height, width = view.shape[:2]
            y0, x0 = rng.integers(0, height), rng.integers(0, width)
            y1, x1 = rng.integers(y0, height) + 1, rng.integers(x0, width) + 1
            noise = rng.normal(0, rng.uniform(1, config.max_noise_std), (y1 - y0, x1 - x0, 3))
            view[y0:y1, x0:x1] += noise.astype(np.float32)
        views.append(np.clip(view, 0, 255).astype(np.uint8))
    return views[0], views[1]


def erase_right_patches(right, config: AugmentConfig, rng: np.random.Generator):
    """Paint random right-image rectangles with its mean color, imitating occluders."""
    if rng.random() >= config.erase_probability:
        return right
    right = right.copy()
    height, width = right.shape[:2]
    mean = right.reshape(-1, 3).mean(axis=0)
    low, high = config.erase_size_range
    for _ in range(int(rng.integers(1, config.max_erased_patches + 1))):
        patch_h = max(1, int(height * rng.uniform(low, high)))
        patch_w = max(1, int(width * rng.uniform(low, high)))
        y0, x0 = rng.integers(0, height - patch_h + 1), rng.integers(0, width - patch_w + 1)
        right[y0:y0 + patch_h, x0:x0 + patch_w] = mean
    return right


def scale_and_stretch(left, right, disparity, valid, config: AugmentConfig,
                      rng: np.random.Generator):
    """Resize both views by (sx, sy), multiplying disparity by sx; large enough to crop."""
    height, width = left.shape[:2]
    crop_h, crop_w = config.crop_size
    scale = 2.0 ** rng.uniform(config.min_log2_scale, config.max_log2_scale)
    scale_x = scale_y = scale
    if rng.random() < config.stretch_probability:
        scale_x *= 2.0 ** rng.uniform(-config.max_log2_stretch, config.max_log2_stretch)
        scale_y *= 2.0 ** rng.uniform(-config.max_log2_stretch, config.max_log2_stretch)
    # Never shrink below the crop (plus a margin so the crop position stays random).
    scale_x = max(scale_x, (crop_w + 8) / width)
    scale_y = max(scale_y, (crop_h + 8) / height)
    size = (int(round(width * scale_x)), int(round(height * scale_y)))
    scale_x, scale_y = size[0] / width, size[1] / height  # the factors actually applied
    left = cv2.resize(left, size, interpolation=cv2.INTER_LINEAR)
    right = cv2.resize(right, size, interpolation=cv2.INTER_LINEAR)
    # Nearest (pixel-centre exact) keeps sparse ground truth sparse and edges unblended.
    disparity = cv2.resize(disparity, size, interpolation=cv2.INTER_NEAREST_EXACT) * scale_x
    valid = cv2.resize(valid.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST_EXACT) > 0
    return left, right, disparity.astype(np.float32), valid


def random_crop(left, right, disparity, valid, crop_size, rng: np.random.Generator):
    """Cut the same window from both views, which leaves disparity unchanged."""
    height, width = left.shape[:2]
    crop_h, crop_w = crop_size
    if height < crop_h or width < crop_w:
        raise ValueError(f"image {height}x{width} is smaller than the crop {crop_h}x{crop_w}")
    y0 = int(rng.integers(0, height - crop_h + 1))
    x0 = int(rng.integers(0, width - crop_w + 1))
    window = (slice(y0, y0 + crop_h), slice(x0, x0 + crop_w))
    return left[window], right[window], disparity[window], valid[window]


def _vignette(height: int, width: int, strength: float, centre) -> np.ndarray:
    """Radial falloff 1 − strength·r², r = 1 in the crop's corners (as seen from `centre`)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    cx, cy = centre
    r2 = ((x - cx) ** 2 + (y - cy) ** 2) / (0.25 * (width * width + height * height))
    return (1.0 - strength * r2)[..., None]


def camera_effects(left, right, config: AugmentConfig, rng: np.random.Generator):
    """Imitate two imperfect cameras: gamma, color cast, vignetting, sensor noise, JPEG.

    Whether an effect applies is drawn per pair; its magnitude per view, so the views
    differ photometrically the way real stereo rigs do. Applied to the final crop, where a
    camera would (the vignette centres near the crop's, JPEG blocks align with it).
    """
    effects = {name: rng.random() < getattr(config, f"{name}_probability")
               for name in ("gamma", "color_cast", "vignetting", "sensor_noise", "jpeg")}
    views = []
    for view in (left, right):
        height, width = view.shape[:2]
        view = view.astype(np.float32)
        if effects["gamma"]:
            gamma = 2.0 ** rng.uniform(-config.max_log2_gamma, config.max_log2_gamma)
            view = 255.0 * (view / 255.0) ** gamma
        if effects["color_cast"]:
            view = view * rng.uniform(1 - config.max_color_cast, 1 + config.max_color_cast,
                                      3).astype(np.float32)
        if effects["vignetting"]:
            centre = (rng.uniform(0.4, 0.6) * width, rng.uniform(0.4, 0.6) * height)
            strength = rng.uniform(0, config.max_vignetting)
            view = view * _vignette(height, width, strength, centre)
        if effects["sensor_noise"]:
            read = rng.uniform(0, config.max_sensor_noise)
            shot_gain = rng.uniform(0, config.max_sensor_noise) ** 2 / 128.0  # var per level
            std = np.sqrt(read * read + shot_gain * np.clip(view, 0, 255))
            view = view + std * rng.standard_normal(view.shape, dtype=np.float32)
        view = np.clip(np.rint(view), 0, 255).astype(np.uint8)
        if effects["jpeg"]:
            quality = int(rng.integers(config.jpeg_quality_range[0],
                                       config.jpeg_quality_range[1] + 1))
            _, encoded = cv2.imencode(".jpg", cv2.cvtColor(view, cv2.COLOR_RGB2BGR),
                                      [cv2.IMWRITE_JPEG_QUALITY, quality])
            view = cv2.cvtColor(cv2.imdecode(encoded, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        views.append(view)
    return views[0], views[1]


def augment(left, right, disparity, valid, config: AugmentConfig, rng: np.random.Generator):
    """Run the full augmentation; returns crop-sized uint8 views, float32 disparity, bool valid.

    Invalid ground truth may be NaN or flagged in `valid`; both stay invalid.
    """
    valid = valid & np.isfinite(disparity)
    disparity = np.where(valid, disparity, 0).astype(np.float32)
    left, right = photometric(left, right, config, rng)
    left, right, disparity, valid = scale_and_stretch(left, right, disparity, valid, config, rng)
    left, right, disparity, valid = random_crop(left, right, disparity, valid,
                                                config.crop_size, rng)
    right = erase_right_patches(right, config, rng)
    left, right = camera_effects(left, right, config, rng)
    return (np.ascontiguousarray(left), np.ascontiguousarray(right),
            np.ascontiguousarray(disparity), np.ascontiguousarray(valid))
