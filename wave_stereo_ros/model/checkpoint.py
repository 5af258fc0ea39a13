"""Read and write checkpoints: the authors' release formats and our own (weights + config)."""

from pathlib import Path
from typing import Any, Dict, Mapping, Tuple

import torch
from torch import nn

from .config import WaveStereoConfig
from .wave_stereo import WaveStereo

STATE_DICT_KEYS = ("model", "state_dict", "model_state", "model_state_dict", "net", "network")
PREFIXES = ("module.", "model.")
_LISTED = 12


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be used; the message names the file and the problem."""


def read_checkpoint(path) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
    """Load ``path`` safely and return (state_dict with prefixes stripped, other entries).

    Accepts a bare state_dict or a dict holding it under one of ``STATE_DICT_KEYS``;
    ``module.`` (DataParallel/DDP) and ``model.`` prefixes are removed. The second value
    holds the remaining top-level entries (e.g. ``config`` written by
    :func:`save_checkpoint`).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (or is not a file)")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # any failure of the restricted unpickler means "unusable file"
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"checkpoint {path} cannot be read as a PyTorch weights file (truncated, corrupt "
            f"or not a torch.save file; only tensors and plain containers are allowed): "
            f"{reason}. If the file is trusted but holds Python objects, re-save just its "
            f"state_dict: torch.save(torch.load(f, weights_only=False)['model'], 'clean.pth')"
        ) from None
    if not isinstance(raw, Mapping):
        raise CheckpointError(f"checkpoint {path} holds a {type(raw).__name__}, "
                              f"not a state_dict or a dict containing one")
    meta: Dict[str, Any] = {}
    state = raw
    for key in STATE_DICT_KEYS:
        if isinstance(raw.get(key), Mapping):
            state = raw[key]
            meta = {k: v for k, v in raw.items() if k != key}
            break
    tensors = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
    if not tensors:
        raise CheckpointError(
            f"checkpoint {path} contains no tensors: expected a state_dict or a dict with one "
            f"under {', '.join(STATE_DICT_KEYS)}; top-level keys are {sorted(map(str, raw))}")
    return _strip_prefixes(tensors), meta


def _strip_prefixes(state: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
    stripped = True
    while stripped:
        stripped = False
        for prefix in PREFIXES:
            if all(k.startswith(prefix) for k in state):
                state = {k[len(prefix):]: v for k, v in state.items()}
                stripped = True
    return state


def _listing(names) -> str:
    names = list(names)
    shown = ", ".join(names[:_LISTED])
    more = f" ... and {len(names) - _LISTED} more" if len(names) > _LISTED else ""
    return f"{len(names)}: {shown}{more}"


def load_state(model: nn.Module, state: Mapping[str, torch.Tensor], source, strict=True):
    """Copy ``state`` into ``model``, cast to each parameter's dtype; clear error otherwise.

    Missing/unexpected keys and shape mismatches are all listed in one message naming
    ``source``. ``strict=False`` tolerates missing and unexpected keys; a shape mismatch
    always raises.
    """
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    mismatched = [f"{k} (file {tuple(state[k].shape)}, model {tuple(own[k].shape)})"
                  for k in own if k in state and state[k].shape != own[k].shape]
    problems = []
    if strict and missing:
        problems.append(f"missing keys {_listing(missing)}")
    if strict and unexpected:
        problems.append(f"unexpected keys {_listing(unexpected)}")
    if mismatched:
        problems.append(f"shape mismatches {_listing(mismatched)}")
    if problems:
        raise CheckpointError(f"checkpoint {source} does not fit {type(model).__name__}: "
                              + "; ".join(problems))
    cast = {k: state[k].to(own[k].dtype) for k in own if k in state}
    model.load_state_dict(cast, strict=strict)


def load_matching(model: nn.Module, path) -> Tuple[int, int, int]:
    """Start ``model`` from the weights of a wider variant in ``path``, tensor by tensor.

    A tensor that ``model`` shares by name and shape is copied. One that has the same name and
    is narrower in some dimensions takes the leading slice of the wider one ("weight
    selection", Xu et al., ICLR 2024: a small network trains faster from selected weights
    than from random ones). Everything else keeps its initialisation. This is how the compact
    network starts from the full one. Returns (tensors copied, sliced, left as they were).
    """
    state, _ = read_checkpoint(path)
    own = model.state_dict()
    copied, sliced = {}, {}
    for name, mine in own.items():
        theirs = state.get(name)
        if theirs is None or theirs.dim() != mine.dim():
            continue
        if theirs.shape == mine.shape:
            copied[name] = theirs
        elif all(t >= m for t, m in zip(theirs.shape, mine.shape)):
            sliced[name] = theirs[tuple(slice(0, m) for m in mine.shape)]
    if not copied and not sliced:
        raise CheckpointError(f"checkpoint {path} shares no tensor (by name, of the same or a "
                              f"wider shape) with {type(model).__name__}")
    model.load_state_dict({k: v.to(own[k].dtype) for k, v in {**copied, **sliced}.items()},
                          strict=False)
    return len(copied), len(sliced), len(own) - len(copied) - len(sliced)


def load_checkpoint(model: nn.Module, path, strict: bool = True) -> Dict[str, Any]:
    """Load weights from ``path`` into ``model``; returns the file's other entries."""
    state, meta = read_checkpoint(path)
    load_state(model, state, path, strict)
    return meta


def model_from_checkpoint(path) -> Tuple[WaveStereo, Dict[str, Any]]:
    """Build the architecture a checkpoint describes, load it, and return (model, other entries).

    Our files store their config; the authors' release does not, so it gets the default
    (released) configuration.
    """
    state, meta = read_checkpoint(path)
    config = meta.get("config")
    try:
        config = (WaveStereoConfig.from_dict(config) if isinstance(config, Mapping)
                  else WaveStereoConfig())
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} has an unusable config: {exc}") from None
    model = WaveStereo(config)
    load_state(model, state, path)
    return model, meta


def save_checkpoint(path, model: nn.Module, dtype: torch.dtype = None, **extra) -> None:
    """Write ``{"state_dict", "config", **extra}``; ``dtype`` (e.g. fp16) casts float tensors.

    The config is stored as a plain dict, so the file loads with ``weights_only=True``
    and rebuilds the same architecture.
    """
    state = {k: v.detach().to("cpu", dtype) if dtype is not None and v.is_floating_point()
             else v.detach().cpu() for k, v in model.state_dict().items()}
    config = getattr(model, "config", None)
    payload = {"state_dict": state, **extra}
    if config is not None:
        payload["config"] = config.to_dict()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
