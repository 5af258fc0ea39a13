"""WAVE-Stereo in pure PyTorch, with the released model's state_dict layout.

Build and run::

    from wave_stereo_ros.model import WaveStereo, WaveStereoConfig, load_checkpoint
    model = WaveStereo(WaveStereoConfig())        # defaults = released configuration
    load_checkpoint(model, "zeroshot.pth")        # strict, weights_only
    pred = model.eval()(left, right, iterations=8)
    pred.disparity                                # B×1×H×W, pixels at input resolution

Forward: ``model(left, right, iterations=None, pgcp_every=None, upsample_mode=None)
-> StereoPrediction``.

- ``left``/``right``: B×3×H×W float RGB, ``x/255`` then ImageNet-normalised
  (mean 0.485, 0.456, 0.406; std 0.229, 0.224, 0.225); H and W multiples of 32
  (the release pads at the top and right with replicated edges; the inference engine
  does this for you).
- ``iterations``: defaults to ``config.train_iters`` (12) in training mode and
  ``config.inference_iters`` (8, the paper's) in eval mode; ``pgcp_every`` (PGCP period K,
  0 = off) defaults to ``config.tf_refine_every`` and ``upsample_mode``
  ('standard' | 'consistency_guided') to ``config.context_upsample_mode``. These are
  per-call arguments (no new weights); the config only holds their defaults.
- Eval mode upsamples only the last iteration. Training mode upsamples every iteration:
  ``pred.init_disparity`` (soft-argmin d0 ×4, bilinear to full resolution) and
  ``pred.iteration_disparities`` (list of N tensors B×1×H×W, first to last) are what the
  paper's loss ``0.5·SmoothL1(d0↑) + Σ 0.9^(N−i)·L1(d_i)`` needs.
- Also returned: ``prob`` (B×48×H/4×W/4 cost-volume softmax), ``coarse_disparity``
  (last iteration at 1/4 resolution, in full-resolution pixels), ``pgcp_iterations``.

Checkpoints: ``load_checkpoint(model, path)`` (bare state_dict or under ``model``,
``state_dict``, ``model_state``, ``model_state_dict``, ``net``, ``network``; ``module.``
or ``model.`` prefixes; casts to the model's dtype; raises ``CheckpointError``) and
``save_checkpoint(path, model, dtype=None, **extra)`` (state_dict + config);
``model_from_checkpoint(path)`` builds the architecture a file's config describes and loads it.
``fill_deterministic(model, seed)`` regenerates the parity weights.
``variant_config("full" | "compact")`` gives a named configuration (:mod:`.variants`);
``load_matching(model, path)`` starts one variant from a wider one's weights (shared tensors
copied, narrower ones sliced).
"""

from .checkpoint import (
    CheckpointError,
    load_checkpoint,
    load_matching,
    model_from_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from .config import WaveStereoConfig
from .deterministic_init import fill_deterministic
from .variants import VARIANTS, variant_config
from .wave_stereo import StereoPrediction, WaveStereo, pgcp_schedule

__all__ = [
    "CheckpointError",
    "StereoPrediction",
    "VARIANTS",
    "WaveStereo",
    "WaveStereoConfig",
    "fill_deterministic",
    "load_checkpoint",
    "load_matching",
    "model_from_checkpoint",
    "pgcp_schedule",
    "read_checkpoint",
    "save_checkpoint",
    "variant_config",
]
