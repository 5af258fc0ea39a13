"""The WAVE-Stereo network: module tree of the released model, forward of the paper."""

from dataclasses import dataclass, field
from typing import List, Optional

import torch
import torch.nn.functional as F
from torch import nn
from torch.profiler import record_function

from .aggregation import CostAggregation
from .backbone import Backbone
from .config import WaveStereoConfig, validate_iterations, validate_runtime
from .conv_blocks import ConvAct, ConvBlock
from .cost_volume import correlation_volume
from .geometry import GeometryVolume
from .precision import resize_fp32
from .stages import STAGES
from .update_block import UpdateBlock
from .upsampling import UpConvFuse, context_upsample


@dataclass
class StereoPrediction:
    """What one forward pass returns (all disparities in full-resolution pixels).

    - ``disparity``: B×1×H×W, the last iteration upsampled;
    - ``iteration_disparities``: training mode: every iteration upsampled, in order;
      eval mode: only the last (the same tensor as ``disparity``);
    - ``init_disparity``: B×1×H×W soft-argmin initial disparity ×4, bilinear
      (align_corners=True);
    - ``coarse_disparity``: B×1×H/4×W/4 last iteration before upsampling, ×4;
    - ``prob``: B×D×H/4×W/4 softmax of the aggregated cost volume (D = max_disp/4);
    - ``pgcp_iterations``: 0-based iterations on which PGCP was injected.
    """

    disparity: torch.Tensor
    iteration_disparities: List[torch.Tensor]
    init_disparity: torch.Tensor
    coarse_disparity: torch.Tensor
    prob: torch.Tensor
    pgcp_iterations: List[int] = field(default_factory=list)


def pgcp_schedule(iterations: int, every: int) -> List[int]:
    """List the 0-based iterations that get a PGCP injection (``itr % every == 0``; 0 = none)."""
    return [i for i in range(iterations) if every and i % every == 0]


class WaveStereo(nn.Module):
    """WAVE-Stereo, with the state_dict names, order and shapes of the authors' release.

    MobileNetV2+FPN features, a 2-D aggregated cost volume, GWCE/ConvGRU refinement with
    periodic global context (PGCP), and context upsampling.
    """

    def __init__(self, config: Optional[WaveStereoConfig] = None):
        super().__init__()
        self.config = config or WaveStereoConfig()
        cfg = self.config
        self.num_disp = cfg.max_disp // 4
        feat = Backbone.channels
        hidden = cfg.hidden_dim
        self.backbone = Backbone()
        self.cost_agg = CostAggregation(self.num_disp, cfg.aggregation_blocks,
                                        cfg.expanse_ratio, feat[:3], cfg.left_att)
        self.hnet = nn.Sequential(ConvBlock(feat[0], cfg.hnet_dim, 3, 1, 1, act=nn.ReLU),
                                  ConvBlock(cfg.hnet_dim, hidden, 3, 1, 1, act=nn.ReLU))
        self.context_zqr_conv = nn.Sequential(
            ConvBlock(feat[0], cfg.context_dim, 3, 1, 1, act=nn.ReLU),
            ConvBlock(cfg.context_dim, 3 * hidden, 3, 1, 1, act=nn.ReLU))
        corr_channels = cfg.corr_levels * (2 * cfg.corr_radius + 1)
        self.update_block = UpdateBlock(cfg, corr_channels, feat[0])
        half, half_fused, full = cfg.upsample_dims
        self.stem_2 = nn.Sequential(ConvAct(3, half, 3, 2, 1, instance_norm=True),
                                    nn.Conv2d(half, half, 3, 1, 1, bias=False),
                                    nn.InstanceNorm2d(half), nn.ReLU())
        self.stem_1 = ConvAct(3, full, 3, 1, 1, instance_norm=True)
        self.spx_2_gru = UpConvFuse(cfg.mask_dim, half, half_fused)
        self.spx = nn.Sequential(nn.Conv2d(half_fused, half, 3, 1, 1, bias=False), nn.ReLU())
        self.spx_1_gru = UpConvFuse(half, full, full)
        self.spx_gru = nn.Conv2d(full, 9, 3, 1, 1)

    def forward(self, left: torch.Tensor, right: torch.Tensor, iterations: Optional[int] = None,
                pgcp_every: Optional[int] = None,
                upsample_mode: Optional[str] = None) -> StereoPrediction:
        """Predict disparity for ImageNet-normalised RGB images (B×3×H×W, H, W % 32 == 0).

        Run-time settings are per call, as RAFT passes ``iters``, so one model serves
        engines with different settings and an export fixes them as constants:
        ``iterations`` (default ``config.train_iters`` in training mode,
        ``config.inference_iters`` in eval mode), ``pgcp_every`` (PGCP period K, 0 = off;
        default ``config.tf_refine_every``) and ``upsample_mode`` (default
        ``config.context_upsample_mode``).
        """
        cfg = self.config
        if left.shape != right.shape or left.dim() != 4 or left.shape[1] != 3:
            raise ValueError(f"expected two B×3×H×W tensors of one shape, got "
                             f"{tuple(left.shape)} and {tuple(right.shape)}")
        if left.shape[-2] % 32 or left.shape[-1] % 32:
            raise ValueError(f"H and W must be multiples of 32 (pad first), got "
                             f"{tuple(left.shape[-2:])}")
        if iterations is None:
            iterations = cfg.train_iters if self.training else cfg.inference_iters
        pgcp_every = cfg.tf_refine_every if pgcp_every is None else pgcp_every
        upsample_mode = cfg.context_upsample_mode if upsample_mode is None else upsample_mode
        validate_iterations(iterations)
        validate_runtime(pgcp_every, upsample_mode, cfg.context_upsample_sigma)
        batch = left.shape[0]

        with record_function(STAGES[0]):
            features = self.backbone(torch.cat([left, right], 0))
            left_feats = [f[:batch] for f in features]
            fl, fr = left_feats[0], features[0][batch:]
        with record_function(STAGES[1]):
            cost = self.cost_agg(correlation_volume(fl, fr, self.num_disp).contiguous(),
                                 left_feats).float()
        with record_function(STAGES[2]):
            prob = cost.softmax(1)
            bins = torch.arange(self.num_disp, device=cost.device, dtype=cost.dtype)
            disp = (prob * bins.view(1, -1, 1, 1)).sum(1, keepdim=True)
            init_up = resize_fp32(disp * 4, left.shape[-2:], align_corners=True)
            geometry = GeometryVolume(cost, cfg.corr_levels, cfg.corr_radius)
        with record_function(STAGES[6]):
            h = torch.tanh(self.hnet(fl))
            context = self.context_zqr_conv(fl).split(cfg.hidden_dim, 1)
        with record_function(STAGES[5]):
            stems = (self.stem_1(left), self.stem_2(left))

        pgcp = pgcp_schedule(iterations, pgcp_every)
        upsampled = []
        for itr in range(iterations):
            disp = disp.detach()
            h, delta = self.update_block(h, context, geometry, disp, fl, fr,
                                         inject_global=itr in pgcp)
            disp = disp + delta.float()
            if self.training or itr == iterations - 1:
                with record_function(STAGES[5]):
                    upsampled.append(self.upsample(disp, h, stems, upsample_mode))
        return StereoPrediction(disparity=upsampled[-1], iteration_disparities=upsampled,
                                init_disparity=init_up, coarse_disparity=disp * 4, prob=prob,
                                pgcp_iterations=pgcp)

    def upsample(self, disp, h, stems, mode):
        """Context-upsample a 1/4 disparity to full resolution with weights decoded from h."""
        stem_1, stem_2 = stems
        x = self.spx_2_gru(self.update_block.mask_feat_4(h), stem_2)
        x = self.spx_1_gru(self.spx(x), stem_1)
        weights = F.softmax(self.spx_gru(x).float(), 1)
        return context_upsample(disp * 4, weights, mode, self.config.context_upsample_sigma)
