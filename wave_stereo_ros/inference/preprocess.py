"""Turn user images into network tensors exactly as the release does, and map results back."""

from typing import Tuple

import cv2
import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
MIN_SIDE = 32
COLOR_ORDERS = ("rgb", "bgr")


def validate_pair(left, right, color_order: str) -> Tuple[np.ndarray, np.ndarray]:
    """Check a stereo pair and return both as H×W×3 uint8 RGB (mono is replicated)."""
    if color_order not in COLOR_ORDERS:
        raise ValueError(f"color_order must be one of {COLOR_ORDERS}, got {color_order!r}")
    images = [_as_rgb(img, side, color_order) for img, side in ((left, "left"), (right, "right"))]
    if images[0].shape != images[1].shape:
        raise ValueError(f"left and right images differ in size: {images[0].shape[:2]} vs "
                         f"{images[1].shape[:2]}; pass a rectified pair of one resolution")
    return images[0], images[1]


def _as_rgb(image, side: str, color_order: str) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{side} image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise ValueError(f"{side} image is empty (shape {image.shape})")
    if image.dtype != np.uint8:
        raise ValueError(f"{side} image has dtype {image.dtype}; expected uint8 "
                         f"(convert 16-bit or float images to 0..255 uint8 first)")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    elif image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{side} image has shape {image.shape}; expected H×W×3 color or "
                         f"H×W mono (drop alpha channels first)")
    if min(image.shape[:2]) < MIN_SIDE:
        raise ValueError(f"{side} image is {image.shape[0]}×{image.shape[1]}; both sides must "
                         f"be at least {MIN_SIDE} px")
    return image[:, :, ::-1] if color_order == "bgr" else image


def resize_pair(left: np.ndarray, right: np.ndarray, size: Tuple[int, int]):
    """Downscale both images to ``size`` (h, w) with area averaging (no-op when equal)."""
    if left.shape[:2] == tuple(size):
        return left, right
    dsize = (size[1], size[0])
    return (cv2.resize(left, dsize, interpolation=cv2.INTER_AREA),
            cv2.resize(right, dsize, interpolation=cv2.INTER_AREA))


def padding_for(size: Tuple[int, int], multiple: int = 32) -> Tuple[int, int]:
    """Rows to add on top and columns on the right to reach multiples of ``multiple``."""
    return (-size[0]) % multiple, (-size[1]) % multiple


def normalize_and_pad(images: torch.Tensor, pad: Tuple[int, int]) -> torch.Tensor:
    """uint8 B×3×H×W RGB → ImageNet-normalised floats, padded top/right by edge replication."""
    mean = torch.tensor(IMAGENET_MEAN, device=images.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=images.device).view(1, 3, 1, 1)
    x = (images.float() / 255.0 - mean) / std
    if any(pad):
        x = F.pad(x, (0, pad[1], pad[0], 0), mode="replicate")
    return x


def to_network_input(image: np.ndarray, device: torch.device, pad: Tuple[int, int]):
    """uint8 H×W×3 RGB → 1×3×H'×W' network input (see :func:`normalize_and_pad`)."""
    x = torch.from_numpy(np.ascontiguousarray(image)).to(device).permute(2, 0, 1)[None]
    return normalize_and_pad(x, pad)


def crop_padding(x: torch.Tensor, pad: Tuple[int, int]) -> torch.Tensor:
    """Undo :func:`to_network_input`'s padding on a full-resolution ...×H'×W' map."""
    return x[..., pad[0]:, : x.shape[-1] - pad[1]]
