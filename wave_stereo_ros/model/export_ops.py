"""ONNX-friendly stand-ins for ops that exporters and runtimes handle badly.

The eager network keeps the plain PyTorch ops (they are what the parity fixture was checked
with); while ``torch.onnx.export`` traces it, each call site switches to the equivalent
here, so ONNX Runtime, OpenVINO and TensorRT see only Gather, Slice, Pad, Concat and
arithmetic. Each rewrite has a parity test against its original.
"""

from contextlib import contextmanager
from typing import List, Optional

import torch

_anchors: Optional[List[torch.Tensor]] = None


def exporting() -> bool:
    """Tell whether ``torch.onnx.export`` is tracing the model now."""
    return torch.onnx.is_in_onnx_export()


def gather(source: torch.Tensor, dim: int, index: torch.Tensor) -> torch.Tensor:
    """``torch.gather(source, dim, index)``, ``index`` broadcast over the other axes.

    Exported, it is one 1-D Gather from the flattened source (``Gather`` is supported
    everywhere; GatherElements with broadcast int64 indices is slow or unsupported in some
    runtimes' precisions).
    """
    if exporting():
        return source.reshape(-1)[flat_index(source.shape, dim, index)]
    shape = list(torch.broadcast_shapes(_squeezed(index.shape, dim), _squeezed(source.shape, dim)))
    shape[dim] = index.shape[dim]
    return torch.gather(source, dim, index.expand(shape))


def _squeezed(shape, dim):
    return tuple(shape[:dim]) + (1,) + tuple(shape[dim + 1:])


def flat_index(shape, dim: int, index: torch.Tensor) -> torch.Tensor:
    """Row-major offsets into a tensor of ``shape`` where axis ``dim`` is read from ``index``."""
    offset = index * _stride(shape, dim)
    for axis, size in enumerate(shape):
        if axis != dim:
            view = [1] * len(shape)
            view[axis] = size
            coords = torch.arange(size, device=index.device).view(view)
            offset = offset + coords * _stride(shape, axis)
    return offset


def _stride(shape, axis: int) -> int:
    stride = 1
    for size in shape[axis + 1:]:
        stride *= size
    return stride


def keep_fp32(x: torch.Tensor) -> torch.Tensor:
    """Mark ``x`` and what it is computed from (up to the last conv/matmul) as fp32 work.

    Under a bf16 inference precision OpenVINO's CPU plugin keeps a graph's *tail* (the
    nodes between an output and the nearest conv or matmul) in fp32, but lowers everything
    else and offers no per-node override. Inside :func:`fp32_anchors` the marked tensors
    are collected, and the export sums them into an extra output, which makes their
    computation (disparity positions, gathers, interpolation weights) such a tail.
    """
    if _anchors is not None:
        _anchors.append(x)
    return x


@contextmanager
def fp32_anchors():
    """Collect the tensors passed to :func:`keep_fp32` while the block runs."""
    global _anchors
    collected, _anchors = [], []
    try:
        yield collected
    finally:
        collected.extend(_anchors)
        _anchors = None
