"""Periodic Global Context Propagation: a tiny ViT at 1/32 plus a simplified DPT decoder."""

import torch
import torch.nn.functional as F
from torch import nn

from .precision import LayerNormFp32, resize_fp32


class HeadMixingAttention(nn.Module):
    """The released PGCP attention, reproduced exactly (it is not textbook self-attention).

    q, k, v are reshaped to (B, N, heads, head_dim) without a permute, so the softmax
    runs over the *heads* of each token (A is B×N×heads×heads). The output is then
    transposed to (B, heads, N, head_dim) and reshaped to (B, N, C), which reinterprets
    memory: information moves between tokens only in this fixed pattern. The released
    weights were trained with it, so changing it changes the disparity.
    """

    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.scale = (dim // heads) ** -0.5
        self.qkv = nn.Linear(dim, 3 * dim, bias=False)
        self.proj = nn.Linear(dim, dim, bias=False)

    def forward(self, x):
        """Mix across heads per token, then across tokens via the transpose-reshape."""
        b, n, c = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).unbind(2)
        with torch.autocast(x.device.type, enabled=False):  # logits and softmax in fp32
            attn = (q.float() @ k.float().transpose(-2, -1) * self.scale).softmax(-1)
        out = (attn.to(v.dtype) @ v).transpose(1, 2).reshape(b, n, c)
        return self.proj(out)


class TransformerBlock(nn.Module):
    """Pre-norm block: ``x += attn(LN(x))``, ``x += mlp(LN(x))``."""

    def __init__(self, dim, heads, mlp_ratio, dropout):
        super().__init__()
        self.norm1 = LayerNormFp32(dim)
        self.attn = HeadMixingAttention(dim, heads)
        self.norm2 = LayerNormFp32(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, dim * mlp_ratio), nn.GELU(), nn.Dropout(dropout),
                                 nn.Linear(dim * mlp_ratio, dim))

    def forward(self, x):
        """Apply attention and MLP with residuals."""
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class ResidualConvUnit(nn.Module):
    """``x + [IN, SiLU, conv3×3, IN, SiLU, conv3×3](x)`` (DPT's RCU with instance norm)."""

    def __init__(self, dim):
        super().__init__()
        self.conv = nn.Sequential(nn.InstanceNorm2d(dim), nn.SiLU(), nn.Conv2d(dim, dim, 3, 1, 1),
                                  nn.InstanceNorm2d(dim), nn.SiLU(), nn.Conv2d(dim, dim, 3, 1, 1))

    def forward(self, x):
        """Residual refinement."""
        return x + self.conv(x)


class FusionBlock(nn.Module):
    """DPT fusion: add an RCU-refined lateral map, refine, resize, project with 1×1.

    ``res_conf_unit1`` serves the lateral input; the decoder's last block has none, so
    there (as in the release) it exists in the state_dict but is never used.
    """

    def __init__(self, dim, out_dim):
        super().__init__()
        self.res_conf_unit1 = ResidualConvUnit(dim)
        self.res_conf_unit2 = ResidualConvUnit(dim)
        self.out_conv = nn.Conv2d(dim, out_dim, 1)

    def forward(self, x, size, lateral=None):
        """Fuse ``x`` with ``lateral``, then resize to ``size`` and project."""
        if lateral is not None:
            x = x + self.res_conf_unit1(lateral)
        return self.out_conv(resize_fp32(self.res_conf_unit2(x), size))


class SimpleDPT(nn.Module):
    """Decode the transformer taps (all at 1/32) back to a 1/4 map of hidden width."""

    def __init__(self, dim, out_dim, levels):
        super().__init__()
        self.scratch = nn.ModuleList([nn.Conv2d(dim, dim, 3, 1, 1, bias=False)
                                      for _ in range(levels)])
        self.refine = nn.ModuleList([FusionBlock(dim, dim) for _ in range(levels - 1)])
        self.final_refine = FusionBlock(dim, out_dim)
        nn.init.zeros_(self.final_refine.out_conv.weight)
        nn.init.zeros_(self.final_refine.out_conv.bias)

    def forward(self, taps, out_size):
        """Start from the deepest tap; each fusion adds the next shallower one and doubles."""
        maps = [conv(t) for conv, t in zip(self.scratch, taps)]
        x = maps[-1]
        for fuse, lateral in zip(self.refine, reversed(maps[:-1])):
            x = fuse(x, (2 * x.shape[-2], 2 * x.shape[-1]), lateral=lateral)
        return self.final_refine(x, out_size)


class GlobalContext(nn.Module):
    """PGCP: pool the motion features to 1/32, run the ViT, decode to a hidden-state update."""

    def __init__(self, in_dim, dim, layers, heads, mlp_ratio, dpt_levels, dropout=0.0):
        super().__init__()
        self.down_proj = nn.Sequential(nn.Conv2d(in_dim, dim, 1, bias=False),
                                       nn.GroupNorm(8, dim), nn.ReLU())
        self.blocks = nn.ModuleList([TransformerBlock(dim, heads, mlp_ratio, dropout)
                                     for _ in range(layers)])
        step = (layers - 1) / max(dpt_levels - 1, 1)
        self.taps = sorted({round(i * step) for i in range(dpt_levels)})
        self.dpt = SimpleDPT(dim, in_dim, dpt_levels)

    def forward(self, motion):
        """Return g (B×in_dim×H/4×W/4) for ``h += tf_gate * g``."""
        x = self.down_proj(F.avg_pool2d(motion, 8))
        b, c, h, w = x.shape
        tokens = x.flatten(2).transpose(1, 2)
        taps = []
        for i, block in enumerate(self.blocks):
            tokens = block(tokens)
            if i in self.taps:
                taps.append(tokens.transpose(1, 2).reshape(b, c, h, w))
        return self.dpt(taps, motion.shape[-2:])
