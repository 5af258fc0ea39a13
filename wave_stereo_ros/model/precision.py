"""Operations the release keeps in fp32 under mixed precision."""

import torch
import torch.nn.functional as F
from torch import nn


class LayerNormFp32(nn.LayerNorm):
    """LayerNorm computed in fp32 whatever the autocast dtype, returned in the input dtype."""

    def forward(self, x):
        """Normalise in fp32."""
        with torch.autocast(x.device.type, enabled=False):
            out = F.layer_norm(x.float(), self.normalized_shape, self.weight.float(),
                               self.bias.float(), self.eps)
        return out.to(x.dtype)


def resize_fp32(x, size, align_corners=False):
    """Bilinear resize in fp32, returned in the input dtype."""
    with torch.autocast(x.device.type, enabled=False):
        out = F.interpolate(x.float(), size=tuple(size), mode="bilinear",
                            align_corners=align_corners)
    return out.to(x.dtype)
