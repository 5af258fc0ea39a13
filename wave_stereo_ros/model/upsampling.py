"""Full-resolution output: the upsampling-weight decoder's pieces and context upsampling."""

import torch
import torch.nn.functional as F
from torch import nn

from .conv_blocks import ConvAct
from .export_ops import exporting


class UpConvFuse(nn.Module):
    """Transposed conv ×2, concatenate [upsampled, skip], 3×3 conv (no norm, LeakyReLU)."""

    def __init__(self, in_ch, out_ch, fused_ch):
        super().__init__()
        self.conv1 = ConvAct(in_ch, out_ch, 4, 2, 1, transposed=True)
        self.conv2 = ConvAct(2 * out_ch, fused_ch, 3, 1, 1)

    def forward(self, x, skip):
        """Upsample ``x`` and fuse it with the same-resolution ``skip``."""
        return self.conv2(torch.cat([self.conv1(x), skip], 1))


def context_upsample(disp_low, weights, mode="consistency_guided", sigma=2.0):
    """Convex combination of the 3×3 low-res neighbours with per-pixel weights.

    ``disp_low`` is B×1×h×w (already in full-resolution pixel units), ``weights``
    B×9×H×W (softmax over the 9, H = f·h). ``standard`` is Σ w_k·cand_k;
    ``consistency_guided`` first down-weights candidates far from the highest-weight one,
    ``w'_k = w_k·exp(−(cand_k − ref)²/2σ²)``, then normalises. Border pixels whose
    reference is a zero-padded neighbour come out as 0, exactly as in the release.
    """
    b, _, h, w = disp_low.shape
    f = weights.shape[-1] // w
    export = exporting()
    # B×9×h×1×w×1 broadcasts against B×9×h×f×w×f: the nearest-neighbour repeat is free.
    neighbours = _neighbours_by_slicing if export else _neighbours
    cand = neighbours(disp_low.float()).view(b, 9, h, 1, w, 1)
    weights = weights.float().view(b, 9, h, f, w, f)
    if mode == "standard":
        out = (weights * cand).sum(1)
    else:
        best = weights.max(1, keepdim=True).indices  # first index on ties; faster than argmax
        if export:
            ref = _select_by_mask(cand, best)
        else:
            ref = torch.gather(cand.expand_as(weights), 1, best)
        weights = weights * torch.exp((cand - ref).square() * (-0.5 / sigma ** 2))
        out = (weights * cand).sum(1) / (weights.sum(1) + 1e-6)
    return out.reshape(b, 1, h * f, w * f)


def _neighbours(x):
    """B×1×h×w → B×9×h×w: the 3×3 zero-padded neighbourhood, row-major (unfold's order)."""
    return F.unfold(x, 3, padding=1).unflatten(2, x.shape[-2:])


def _neighbours_by_slicing(x):
    """:func:`_neighbours` as Pad + 9 Slices + Concat (unfold exports as a gather chain)."""
    h, w = x.shape[-2:]
    padded = F.pad(x, (1, 1, 1, 1))
    return torch.cat([padded[..., dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)], 1)


def _select_by_mask(cand, best):
    """``gather(cand.expand(...), 1, best)`` as a one-hot mask and a sum over the 9 candidates."""
    k = torch.arange(cand.shape[1], device=best.device).view(1, -1, 1, 1, 1, 1)
    return (cand * (k == best).to(cand.dtype)).sum(1, keepdim=True)
