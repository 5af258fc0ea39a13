"""One refinement iteration's learned parts: GWCE, ConvGRU, PGCP and the output heads."""

import torch
from torch import nn
from torch.profiler import record_function

from .gru import ConvGRU
from .gwce import GeoWarpEncoder
from .pgcp import GlobalContext
from .stages import STAGES


class DispHead(nn.Module):
    """Two 3×3 convs that decode the hidden state into a disparity residual."""

    def __init__(self, hidden_dim, mid_dim=128):
        super().__init__()
        self.conv1 = nn.Conv2d(hidden_dim, mid_dim, 3, padding=1)
        self.conv2 = nn.Conv2d(mid_dim, 1, 3, padding=1)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, h):
        """Return Δd (1/4-resolution units)."""
        return self.conv2(self.relu(self.conv1(h)))


class UpdateBlock(nn.Module):
    """GWCE → ConvGRU → (periodic) PGCP injection → disparity residual."""

    def __init__(self, config, corr_channels, feature_ch):
        super().__init__()
        hidden = config.hidden_dim
        self.tf_gate = nn.Parameter(torch.full((1,), -0.1))
        self.encoder = GeoWarpEncoder(corr_channels, feature_ch, hidden, config.encoder_dim,
                                      config.encoder_fused_dim)
        self.gru = ConvGRU(hidden, hidden)
        self.transformer = GlobalContext(hidden, config.tf_dim, config.tf_layers,
                                         config.tf_heads, config.tf_mlp_ratio,
                                         config.tf_dpt_levels, config.tf_dropout)
        self.disp_head = DispHead(hidden, config.head_dim)
        self.mask_feat_4 = nn.Sequential(nn.Conv2d(hidden, config.mask_dim, 3, padding=1),
                                         nn.LeakyReLU(0.01))

    def forward(self, h, context, geometry, disp, left, right, inject_global):
        """Look up the geometry volume, update the hidden state; return it and Δd."""
        with record_function(STAGES[3]):
            motion = self.encoder(geometry.lookup(disp), disp, left, right)
            h = self.gru(h, context, motion)
        if inject_global:
            with record_function(STAGES[4]):
                h = h + self.tf_gate.to(h.dtype) * self.transformer(motion)
        with record_function(STAGES[3]):
            return h, self.disp_head(h)
