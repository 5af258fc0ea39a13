"""Per-pixel confidence from the cost-volume distribution."""

import torch

from ..model.precision import resize_fp32


def cost_volume_confidence(prob: torch.Tensor, coarse_disparity: torch.Tensor,
                           size) -> torch.Tensor:
    """Probability mass of the cost volume near the final disparity, in [0, 1].

    ``prob`` is the B×D×h×w softmax over the D = 48 disparity bins at 1/4 resolution and
    ``coarse_disparity`` the refined disparity there (full-resolution px, so bin = d/4).
    Each bin is weighted by ``clamp(2 − |bin − d/4|, 0, 1)``: bins within 1 bin (4 px)
    of the answer count fully, falling to 0 at 2 bins. A confident pixel has a peaked
    distribution that agrees with the refined answer (→ 1); a flat, multi-modal, or
    contradicted distribution (refinement moved far from the volume's mass) scores low.
    The map is resized bilinearly to ``size``.
    """
    bins = torch.arange(prob.shape[1], device=prob.device, dtype=prob.dtype).view(1, -1, 1, 1)
    weight = (2 - (bins - coarse_disparity.to(prob.dtype) / 4).abs()).clamp(0, 1)
    mass = (prob * weight).sum(1, keepdim=True)
    return resize_fp32(mass, size).clamp(0, 1)
