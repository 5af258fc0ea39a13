"""Named WAVE-Stereo configurations: the authors' network, and one sized for a CPU.

Both have every component of the paper (MobileNetV2+FPN backbone, aggregated correlation
volume, GWCE and ConvGRU, PGCP, context upsampling) under the same state_dict names. The
compact one keeps the full network's backbone unchanged and its cost aggregation with fewer
blocks, so it can start from the full weights, and narrows what runs at 1/4 resolution and
above, where a CPU spends its time (measured in docs/performance.md). A checkpoint stores its
config, so either loads without flags.
"""

from typing import Dict

from .config import WaveStereoConfig

VARIANTS: Dict[str, WaveStereoConfig] = {
    "full": WaveStereoConfig(),
    "compact": WaveStereoConfig(
        variant="compact", aggregation_blocks=(1, 1, 2), hidden_dim=24, encoder_dim=16,
        encoder_fused_dim=32, head_dim=24, hnet_dim=24, context_dim=24, mask_dim=16,
        upsample_dims=(8, 16, 8), tf_dim=64),
}


def variant_config(name: str) -> WaveStereoConfig:
    """Return a fresh copy of the named configuration."""
    if name not in VARIANTS:
        raise ValueError(f"unknown WAVE-Stereo variant {name!r}; known: {', '.join(VARIANTS)}")
    return WaveStereoConfig.from_dict(VARIANTS[name].to_dict())
