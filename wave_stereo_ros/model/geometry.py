"""Geometry encoding volume: the aggregated cost, looked up around the current disparity."""

from typing import List

import torch

from .export_ops import gather, keep_fp32


class GeometryVolume:
    """A D-axis pyramid of the aggregated (pre-softmax) cost, sampled linearly per pixel.

    Level i halves D by average pooling i times; a lookup at disparity d (1/4 units)
    samples every level at ``d / 2**i + k`` for k in ``-radius..radius``, with zeros
    outside the volume. Channels: level 0 first, offsets increasing.
    """

    def __init__(self, cost: torch.Tensor, num_levels: int, radius: int):
        self.radius = radius
        self.levels: List[torch.Tensor] = [cost]
        for _ in range(num_levels - 1):
            fine = self.levels[-1]
            pairs = fine[:, : fine.shape[1] // 2 * 2].unflatten(1, (-1, 2))
            self.levels.append(pairs.mean(2))

    def lookup(self, disp: torch.Tensor) -> torch.Tensor:
        """Sample every level around ``disp`` (B×1×H×W); returns B×(levels·(2r+1))×H×W."""
        offsets = torch.arange(-self.radius, self.radius + 1, device=disp.device,
                               dtype=disp.dtype).view(1, -1, 1, 1)
        samples = []
        for i, volume in enumerate(self.levels):
            pos = disp / 2 ** i + offsets
            left = torch.floor(pos)
            frac = (pos - left).to(volume.dtype)
            left = left.long()
            samples.append(_take(volume, left) * (1 - frac) + _take(volume, left + 1) * frac)
        return keep_fp32(torch.cat(samples, 1))


def _take(volume: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Gather along D, reading zero where the index falls outside the volume."""
    inside = (index >= 0) & (index < volume.shape[1])
    values = gather(volume, 1, index.clamp(0, volume.shape[1] - 1))
    return values * inside.to(volume.dtype)
