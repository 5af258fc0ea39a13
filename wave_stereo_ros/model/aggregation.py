"""LightStereo-style 2-D hourglass that regularises the cost volume, guided by the left image."""

import torch
import torch.nn.functional as F
from torch import nn


class MobileV2Residual(nn.Module):
    """Inverted residual: 1×1 expand, 3×3 depthwise (stride s), 1×1 linear projection."""

    def __init__(self, in_ch, out_ch, stride, expanse_ratio):
        super().__init__()
        hidden = in_ch * expanse_ratio
        self.use_residual = stride == 1 and in_ch == out_ch
        self.pwconv = nn.Sequential(nn.Conv2d(in_ch, hidden, 1, bias=False),
                                    nn.BatchNorm2d(hidden), nn.ReLU6(inplace=True))
        self.dwconv = nn.Sequential(nn.Conv2d(hidden, hidden, 3, stride, 1, groups=hidden,
                                              bias=False),
                                    nn.BatchNorm2d(hidden), nn.ReLU6(inplace=True))
        self.pwliner = nn.Sequential(nn.Conv2d(hidden, out_ch, 1, bias=False),
                                     nn.BatchNorm2d(out_ch))

    def forward(self, x):
        """Apply the block, adding the input back when shapes allow."""
        out = self.pwliner(self.dwconv(self.pwconv(x)))
        return x + out if self.use_residual else out


class LeftAttention(nn.Module):
    """Gate the cost by a sigmoid map from left features with strip convolutions (k = 7/11/21).

    Large separable kernels give the gate a wide receptive field at little cost, so image
    structure (edges, planes) can switch disparity channels on and off.
    """

    def __init__(self, dim, image_ch):
        super().__init__()
        self.conv0 = nn.Conv2d(image_ch, dim, 1)
        for i, k in enumerate((7, 11, 21)):
            setattr(self, f"conv{i}_1", nn.Conv2d(dim, dim, (1, k), padding=(0, k // 2),
                                                  groups=dim))
            setattr(self, f"conv{i}_2", nn.Conv2d(dim, dim, (k, 1), padding=(k // 2, 0),
                                                  groups=dim))
        self.conv3 = nn.Conv2d(dim, dim, 1)

    def forward(self, cost, image_features):
        """Return ``sigmoid(gate(image_features)) * cost``."""
        attn = self.conv0(image_features)
        strips = (self.conv0_2(self.conv0_1(attn)) + self.conv1_2(self.conv1_1(attn))
                  + self.conv2_2(self.conv2_1(attn)))
        return torch.sigmoid(self.conv3(attn + strips)) * cost


def _upsample_bn(in_ch, out_ch):
    return nn.Sequential(
        nn.ConvTranspose2d(in_ch, out_ch, 3, stride=2, padding=1, output_padding=1, bias=False),
        nn.BatchNorm2d(out_ch))


class CostAggregation(nn.Module):
    """Three-level 2-D UNet over the D disparity channels (1/4, 1/8, 1/16 resolution)."""

    def __init__(self, num_disp, blocks, expanse_ratio, image_channels, left_att=True):
        super().__init__()
        c, r = num_disp, expanse_ratio
        self.conv0 = nn.Sequential(*[MobileV2Residual(c, c, 1, r) for _ in range(blocks[0])])
        self.conv1 = MobileV2Residual(c, 2 * c, 2, r)
        self.conv2 = nn.Sequential(*[MobileV2Residual(2 * c, 2 * c, 1, r)
                                     for _ in range(blocks[1] - 1)])
        self.conv3 = MobileV2Residual(2 * c, 4 * c, 2, r)
        self.conv4 = nn.Sequential(*[MobileV2Residual(4 * c, 4 * c, 1, r)
                                     for _ in range(blocks[2] - 1)])
        self.conv5 = _upsample_bn(4 * c, 2 * c)
        self.conv6 = _upsample_bn(2 * c, c)
        self.redir1 = MobileV2Residual(c, c, 1, r)
        self.redir2 = MobileV2Residual(2 * c, 2 * c, 1, r)
        self.left_att = left_att
        if left_att:
            self.att0 = LeftAttention(c, image_channels[0])
            self.att2 = LeftAttention(2 * c, image_channels[1])
            self.att4 = LeftAttention(4 * c, image_channels[2])

    def forward(self, cost, left_features):
        """Aggregate ``cost`` (B×D×H/4×W/4) with left features at 1/4, 1/8, 1/16."""
        x0 = self.conv0(cost)
        if self.left_att:
            x0 = self.att0(x0, left_features[0])
        x2 = self.conv2(self.conv1(x0))
        if self.left_att:
            x2 = self.att2(x2, left_features[1])
        x4 = self.conv4(self.conv3(x2))
        if self.left_att:
            x4 = self.att4(x4, left_features[2])
        x5 = F.relu(self.conv5(x4) + self.redir2(x2))
        return F.relu(self.conv6(x5) + self.redir1(x0))
