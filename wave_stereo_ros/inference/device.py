"""Turn the user's device and precision strings into torch objects, with no silent fallback."""

import logging

import torch

log = logging.getLogger(__name__)

PRECISIONS = {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}


def resolve_device(spec: str) -> torch.device:
    """``"auto"`` (CUDA when available, logged), ``"cpu"`` or ``"cuda[:N]"`` (must exist)."""
    if not isinstance(spec, str):
        raise ValueError(f"device must be a string ('auto', 'cpu', 'cuda', 'cuda:N'), "
                         f"got {spec!r}")
    if spec == "auto":
        device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        log.info("device 'auto' chose %s", device)
        return device
    try:
        device = torch.device(spec)
    except RuntimeError:
        raise ValueError(f"device {spec!r} is not 'auto', 'cpu', 'cuda' or 'cuda:N'") from None
    if device.type == "cpu":
        return torch.device("cpu")
    if device.type != "cuda":
        raise ValueError(f"device {spec!r} is not supported; use 'auto', 'cpu' or 'cuda[:N]'")
    if not torch.cuda.is_available():
        raise ValueError(f"device {spec!r} requested but CUDA is not available on this "
                         f"machine; use device='cpu' or 'auto'")
    index = 0 if device.index is None else device.index
    if index >= torch.cuda.device_count():
        raise ValueError(f"device {spec!r} requested but only {torch.cuda.device_count()} "
                         f"CUDA device(s) exist")
    return torch.device("cuda", index)


def resolve_precision(precision: str, device: torch.device) -> torch.dtype:
    """Map ``fp32``/``fp16``/``bf16`` to the autocast dtype, checking the device supports it."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}")
    if precision == "fp16" and device.type != "cuda":
        raise ValueError("precision 'fp16' needs CUDA; on the CPU use 'bf16' or 'fp32'")
    if precision == "bf16" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise ValueError(f"{torch.cuda.get_device_name(device)} has no bf16 support; "
                         f"use 'fp16' or 'fp32'")
    return PRECISIONS[precision]
