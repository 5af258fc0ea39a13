"""Named WAVE-Stereo configurations: the authors' network, and one sized for a CPU.

Both have every component of the paper (MobileNetV2+FPN backbone, aggregated correlation
volume, GWCE and ConvGRU, PGCP, context upsampling) under the same state_dict names. The
compact one keeps the full network's backbone and cost aggregation unchanged, so it can start
from the full weights, and narrows what runs at 1/4 resolution and above, where a CPU spends
its time (docs/performance.md). A checkpoint stores its config, so either loads without flags.
"""

from typing import Dict

from .config import WaveStereoConfig

VARIANTS: Dict[str, WaveStereoConfig] = {
    "full": WaveStereoConfig(),
    "compact": WaveStereoConfig(
        variant="compact", hidden_dim=32, encoder_dim=24, encoder_fused_dim=48, head_dim=32,
        hnet_dim=32, context_dim=48, mask_dim=16, upsample_dims=(16, 32, 8), tf_dim=64),
}


def variant_config(name: str) -> WaveStereoConfig:
    """Return a fresh copy of the named configuration."""
    if name not in VARIANTS:
        raise ValueError(f"unknown WAVE-Stereo variant {name!r}; known: {', '.join(VARIANTS)}")
    return WaveStereoConfig.from_dict(VARIANTS[name].to_dict())
