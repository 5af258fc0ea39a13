"""The network's configuration: one typed record, defaults equal to the released model."""

import numbers
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Dict, Mapping, Tuple

import yaml

from ..settings import DEFAULTS, check


@dataclass
class WaveStereoConfig:
    """Architecture and run-time settings of WAVE-Stereo.

    The defaults are the authors' released configuration (``zeroshot.pth``), so a default
    config loads that checkpoint. Keys may also be given in the release's upper-case
    spelling (``MAX_DISP``) when read from a dict or YAML file.

    Run-time knobs that need no new weights: ``inference_iters``, ``tf_refine_every``
    (PGCP period K, 0 turns PGCP off), ``context_upsample_mode`` and
    ``context_upsample_sigma``. The first three are only the defaults of
    ``WaveStereo.forward``'s per-call arguments (kept here so configs round-trip with the
    release), and so default to the engine's (:mod:`wave_stereo_ros.settings`), which are
    the release's. Everything else changes the state_dict.
    ``valid_iters`` is the release's VALID_ITERS (4), recorded so configs round-trip with
    the release; this package evaluates with ``inference_iters`` (the paper's 8).

    The widths after ``hidden_dim`` are the release's fixed channel counts, made settable
    so that :mod:`.variants` can size the network for a CPU: ``encoder_dim`` (each GWCE
    branch), ``encoder_fused_dim`` (the GWCE fusion), ``head_dim`` (the disparity head),
    ``hnet_dim`` and ``context_dim`` (the middle layers that make h0 and the GRU's context),
    ``mask_dim`` (the upsampling decoder's 1/4 features) and ``upsample_dims`` (its 1/2-resolution
    stem, its 1/2 fusion, its full-resolution stem). ``variant`` names the set.
    """

    variant: str = "full"

    max_disp: int = 192
    expanse_ratio: int = 4
    aggregation_blocks: Tuple[int, int, int] = (1, 2, 4)
    corr_levels: int = 2
    corr_radius: int = 4
    hidden_dim: int = 64
    encoder_dim: int = 64
    encoder_fused_dim: int = 128
    head_dim: int = 128
    hnet_dim: int = 128
    context_dim: int = 384
    mask_dim: int = 32
    upsample_dims: Tuple[int, int, int] = (32, 64, 16)
    left_att: bool = True
    tf_dim: int = 128
    tf_layers: int = 3
    tf_heads: int = 4
    tf_mlp_ratio: int = 3
    tf_dropout: float = 0.0
    tf_refine_every: int = DEFAULTS["pgcp_every"]
    tf_dpt_levels: int = 2
    context_upsample_mode: str = DEFAULTS["upsample_mode"]
    context_upsample_sigma: float = 2.0
    train_iters: int = 12
    valid_iters: int = 4
    inference_iters: int = DEFAULTS["iterations"]

    def __post_init__(self):
        """Normalise YAML lists to tuples and reject values the network cannot build."""
        self.aggregation_blocks = tuple(int(b) for b in self.aggregation_blocks)
        self.upsample_dims = tuple(int(d) for d in self.upsample_dims)
        if len(self.upsample_dims) != 3 or min(self.upsample_dims) < 2:
            raise ValueError(f"upsample_dims must be three widths >= 2, got {self.upsample_dims}")
        if len(self.aggregation_blocks) != 3 or min(self.aggregation_blocks) < 1:
            raise ValueError(
                f"aggregation_blocks must be three counts >= 1, got {self.aggregation_blocks}"
            )
        if self.max_disp <= 0 or self.max_disp % 8:
            raise ValueError(f"max_disp must be a positive multiple of 8, got {self.max_disp}")
        if self.tf_dim % self.tf_heads:
            raise ValueError(f"tf_dim {self.tf_dim} is not divisible by tf_heads {self.tf_heads}")
        if not 1 <= self.tf_dpt_levels <= self.tf_layers:
            raise ValueError(
                f"tf_dpt_levels must be in 1..tf_layers ({self.tf_layers}), "
                f"got {self.tf_dpt_levels}"
            )
        widths = ("hidden_dim", "encoder_dim", "encoder_fused_dim", "head_dim", "hnet_dim",
                  "context_dim", "mask_dim")
        for name in widths:
            if getattr(self, name) < 2:
                raise ValueError(f"{name} must be at least 2 channels, got {getattr(self, name)}")
        validate_runtime(self.tf_refine_every, self.context_upsample_mode,
                         self.context_upsample_sigma)
        for name in ("train_iters", "valid_iters", "inference_iters"):
            validate_iterations(getattr(self, name), name)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "WaveStereoConfig":
        """Build from a mapping; unknown keys are an error so typos do not pass silently."""
        known = {f.name for f in fields(cls)}
        lowered = {str(k).lower(): v for k, v in values.items()}
        unknown = sorted(set(lowered) - known)
        if unknown:
            raise ValueError(f"unknown WaveStereoConfig keys {unknown}; known: {sorted(known)}")
        return cls(**lowered)

    def to_dict(self) -> Dict[str, Any]:
        """Plain types only, so the dict survives YAML and ``torch.load(weights_only=True)``."""
        values = asdict(self)
        values["aggregation_blocks"] = list(self.aggregation_blocks)
        values["upsample_dims"] = list(self.upsample_dims)
        return values

    @classmethod
    def from_yaml(cls, path) -> "WaveStereoConfig":
        """Read a YAML mapping written by :meth:`to_yaml` (or by hand)."""
        values = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(values, dict):
            raise ValueError(f"{path}: expected a YAML mapping of config keys")
        return cls.from_dict(values)

    def to_yaml(self, path) -> None:
        """Write the config as a YAML mapping."""
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


def _check_integer(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")


def validate_iterations(iterations: int, name: str = "iterations") -> None:
    """Check a GRU iteration count; shared by config, model, export and engine.

    An integer within the iterations setting's limits (wave_stereo_ros.settings: 1..32).
    """
    _check_integer(name, iterations)
    check("iterations", iterations, name)


def validate_runtime(refine_every: int, upsample_mode: str, sigma: float) -> None:
    """Check the knobs that may change between frames; shared by config, model and engine.

    The PGCP period and the upsample mode are checked against their settings' limits and
    choices (pgcp_every, 0 = off; upsample_mode).
    """
    _check_integer("PGCP period", refine_every)
    check("pgcp_every", refine_every, "PGCP period")
    check("upsample_mode", upsample_mode, "upsample mode")
    if not sigma > 0:
        raise ValueError(f"context_upsample_sigma must be > 0, got {sigma}")
