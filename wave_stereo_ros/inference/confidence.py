"""Per-pixel confidence from the cost-volume distribution."""

import torch

from ..model.precision import resize_fp32


def confidence_mass(prob: torch.Tensor, coarse_disparity: torch.Tensor) -> torch.Tensor:
    """Probability mass of the cost volume near the final disparity (B×1×h×w, 1/4 res).

    ``prob`` is the B×D×h×w softmax over the D = 48 disparity bins at 1/4 resolution and
    ``coarse_disparity`` the refined disparity there (full-resolution px, so bin = d/4).
    Each bin is weighted by ``clamp(2 − |bin − d/4|, 0, 1)``: bins within 1 bin (4 px)
    of the answer count fully, falling to 0 at 2 bins. A confident pixel has a peaked
    distribution that agrees with the refined answer (→ 1); a flat, multi-modal, or
    contradicted distribution (refinement moved far from the volume's mass) scores low.
    Exported models compute it in the graph, so they return 1/48 of the volume's size.
    """
    bins = torch.arange(prob.shape[1], device=prob.device, dtype=prob.dtype).view(1, -1, 1, 1)
    weight = (2 - (bins - coarse_disparity.to(prob.dtype) / 4).abs()).clamp(0, 1)
    return (prob * weight).sum(1, keepdim=True)


def confidence_map(mass: torch.Tensor, size) -> torch.Tensor:
    """:func:`confidence_mass` resized bilinearly to ``size`` and clamped to [0, 1]."""
    return resize_fp32(mass.float(), size).clamp(0, 1)
