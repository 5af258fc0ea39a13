"""Inference-only rewrite: fold eval-mode BatchNorm into the preceding convolution."""

import copy

from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_CONVS = (nn.Conv2d, nn.ConvTranspose2d)


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """Return a copy of ``model`` where every conv → BatchNorm child pair is one conv.

    The frozen statistics make BN an affine map, so folding it into the conv's weights
    saves a full pass over each feature map. Pairs are adjacent children in registration
    order, which is their execution order in this network (the parity test checks the
    result). A timm ``BatchNormAct2d`` is replaced by its activation, a plain BN by Identity.
    """
    fused = copy.deepcopy(model).eval()
    for parent in fused.modules():
        names = list(parent._modules)
        for conv_name, bn_name in zip(names, names[1:]):
            conv, bn = parent._modules[conv_name], parent._modules[bn_name]
            if isinstance(conv, _CONVS) and isinstance(bn, nn.BatchNorm2d):
                transposed = isinstance(conv, nn.ConvTranspose2d)
                parent._modules[conv_name] = fuse_conv_bn_eval(conv, bn, transpose=transposed)
                parent._modules[bn_name] = getattr(bn, "act", nn.Identity())
    return fused
