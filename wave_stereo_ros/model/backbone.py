"""Shared feature extractor: timm MobileNetV2 stages plus a top-down FPN."""

import timm
import torch
from torch import nn

from .conv_blocks import ConvBlock


def _leaky_02():
    return nn.LeakyReLU(0.2)


class FPNLayer(nn.Module):
    """Upsample the coarser map ×2, concatenate [skip, upsampled] and fuse back to skip width."""

    def __init__(self, coarse_ch, fine_ch):
        super().__init__()
        self.deconv = ConvBlock(coarse_ch, fine_ch, 4, 2, 1, act=_leaky_02, transposed=True)
        self.conv = ConvBlock(2 * fine_ch, fine_ch, 3, 1, 1, act=_leaky_02)

    def forward(self, coarse, skip):
        """Fuse one pyramid level."""
        return self.conv(torch.cat([skip, self.deconv(coarse)], 1))


class Backbone(nn.Module):
    """MobileNetV2 (timm ``mobilenetv2_100``, random init) with an FPN.

    Returns ``[p2 (24 ch, 1/4), p3 (32, 1/8), p4 (96, 1/16), c5 (160, 1/32)]``; p2 is
    instance-normalised so left/right correlations compare like with like.
    """

    channels = (24, 32, 96, 160)

    def __init__(self):
        super().__init__()
        net = timm.create_model("mobilenetv2_100", pretrained=False, features_only=True)
        self.conv_stem = net.conv_stem
        self.bn1 = net.bn1
        self.block0 = net.blocks[0]
        self.block1 = net.blocks[1]
        self.block2 = net.blocks[2]
        self.block3 = net.blocks[3:5]
        self.block4 = net.blocks[5]
        self.fpn_layer4 = FPNLayer(160, 96)
        self.fpn_layer3 = FPNLayer(96, 32)
        self.fpn_layer2 = FPNLayer(32, 24)
        self.out_conv = ConvBlock(24, 24, 3, 1, 1, norm=nn.InstanceNorm2d,
                                  padding_mode="replicate")

    def forward(self, images):
        """Extract the four feature maps of a normalised image batch."""
        x = self.block0(self.bn1(self.conv_stem(images)))
        c2 = self.block1(x)
        c3 = self.block2(c2)
        c4 = self.block3(c3)
        c5 = self.block4(c4)
        p4 = self.fpn_layer4(c5, c4)
        p3 = self.fpn_layer3(p4, c3)
        p2 = self.out_conv(self.fpn_layer2(p3, c2))
        return [p2, p3, p4, c5]
