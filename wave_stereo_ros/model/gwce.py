"""GeoWarp Correspondence Encoder: correlation, disparity and warped-feature branches fused."""

import torch
import torch.nn.functional as F
from torch import nn

from .export_ops import gather, keep_fp32


def warp_right(right: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """Sample right features at ``x - disp`` on the same row (linear, border-clamped).

    Equals ``grid_sample(bilinear, padding_mode='border', align_corners=True)`` with a
    purely horizontal displacement, done as a 1-D gather because rows never mix.
    """
    w = right.shape[-1]
    x = torch.arange(w, device=disp.device, dtype=disp.dtype).view(1, 1, 1, w)
    pos = (x - disp).clamp(0, w - 1)
    left = pos.floor().clamp(max=w - 2)  # w >= 8: inputs are at least 32 px wide
    frac = (pos - left).to(right.dtype)
    index = left.long()
    v0 = gather(right, 3, index)
    v1 = gather(right, 3, index + 1)
    return keep_fp32(v0 + (v1 - v0) * frac)


class GeoWarpEncoder(nn.Module):
    """Encode matching search, residual alignment and the disparity prior into motion features.

    Output: ``hidden_dim - 1`` fused channels plus the current disparity (``hidden_dim``).
    Each branch is ``branch_dim`` wide (64 in the release), the fusion ``fused_dim`` (128).
    """

    def __init__(self, corr_channels, feature_ch, hidden_dim, branch_dim=64, fused_dim=128):
        super().__init__()
        self.convc1 = nn.Conv2d(corr_channels, branch_dim, 1)
        self.convc2 = nn.Conv2d(branch_dim, branch_dim, 3, padding=1)
        self.convd1 = nn.Conv2d(1, branch_dim, 7, padding=3)
        self.convd2 = nn.Conv2d(branch_dim, branch_dim, 3, padding=1)
        self.warp_fusion = nn.Conv2d(2 * feature_ch, branch_dim, 3, padding=1)
        self.warp_conv = nn.Conv2d(branch_dim, branch_dim, 3, padding=1)
        self.conv = nn.Conv2d(3 * branch_dim, fused_dim, 3, padding=1)
        self.conv2 = nn.Conv2d(fused_dim, hidden_dim - 1, 3, padding=1)

    def forward(self, corr, disp, left, right):
        """Return the motion features m for one iteration."""
        c = F.relu(self.convc2(F.relu(self.convc1(corr))))
        d = F.relu(self.convd2(F.relu(self.convd1(disp))))
        warped = torch.cat([left, warp_right(right, disp)], 1)
        w = F.relu(self.warp_conv(F.relu(self.warp_fusion(warped))))
        fused = F.relu(self.conv2(F.relu(self.conv(torch.cat([c, d, w], 1)))))
        return torch.cat([fused, disp.to(fused.dtype)], 1)
