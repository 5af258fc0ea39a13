"""Edge-aware return of a low-resolution disparity to the camera resolution."""

import cv2
import numpy as np
import torch

RADIUS = 2
"""Box radius in low-resolution pixels (a 5×5 window)."""
EPS = 1e-3
"""Guided filter regulariser in (intensity/255)²: edges above ~3 % contrast are kept."""


def guided_upsample(disparity: torch.Tensor, small_left: np.ndarray, left: np.ndarray,
                    radius: int = RADIUS, eps: float = EPS) -> torch.Tensor:
    """Fast guided filter upsampling (He & Sun 2015) of a B=1 disparity map, in the same units.

    ``disparity`` is 1×1×h×w, ``small_left`` the h×w×3 uint8 image the network saw and
    ``left`` the full-resolution one. The filter's local linear model ``d ≈ a·I + b`` is
    fitted at low resolution on the grey guide, its coefficients are resized bilinearly, and
    applied to the full-resolution grey image: the result follows the full-resolution image's
    edges, where bilinear resizing blurs depth boundaries across them.
    """
    guide_low = _grey(small_left)
    guide = _grey(left)
    p = disparity[0, 0].float().cpu().numpy()
    size = (2 * radius + 1, 2 * radius + 1)

    def box(x):
        return cv2.boxFilter(x, -1, size, borderType=cv2.BORDER_REFLECT)

    mean_i, mean_p = box(guide_low), box(p)
    var_i = box(guide_low * guide_low) - mean_i * mean_i
    cov_ip = box(guide_low * p) - mean_i * mean_p
    a = cov_ip / (var_i + eps)
    b = mean_p - a * mean_i
    dsize = (guide.shape[1], guide.shape[0])
    a_full = cv2.resize(box(a), dsize, interpolation=cv2.INTER_LINEAR)
    b_full = cv2.resize(box(b), dsize, interpolation=cv2.INTER_LINEAR)
    out = a_full * guide + b_full
    return torch.from_numpy(out)[None, None].to(disparity.device)


def _grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
