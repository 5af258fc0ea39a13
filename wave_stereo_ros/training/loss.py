"""The paper's sequence loss, with the release's optional edge (gradient) term."""

from typing import Dict, Sequence

import torch
import torch.nn.functional as F


def valid_mask(ground_truth: torch.Tensor, valid: torch.Tensor, max_disparity: float):
    """Supervise only flagged pixels whose disparity lies in (0, max_disparity)."""
    return valid & (ground_truth > 0) & (ground_truth < max_disparity)


def _gradient_loss(prediction, ground_truth, mask):
    """L1 between horizontal and vertical finite differences where both pixels are valid."""
    total, count = prediction.new_zeros(()), 0
    for dim in (-1, -2):
        pair = mask.narrow(dim, 1, mask.shape[dim] - 1) & mask.narrow(dim, 0, mask.shape[dim] - 1)
        diff_pred = torch.diff(prediction, dim=dim)
        diff_gt = torch.diff(ground_truth, dim=dim)
        total = total + (diff_pred - diff_gt).abs()[pair].sum()
        count += int(pair.sum())
    return total / max(count, 1)


def sequence_loss(
    initial: torch.Tensor,
    predictions: Sequence[torch.Tensor],
    ground_truth: torch.Tensor,
    valid: torch.Tensor,
    max_disparity: float = 192.0,
    initial_weight: float = 0.5,
    gamma: float = 0.9,
    edge_weight: float = 0.0,
) -> Dict[str, torch.Tensor]:
    """L = λ0·SmoothL1(d0↑, gt) + Σ_i γ^(N−i)·L1(d_i, gt), means over valid pixels.

    All disparity tensors are B×1×H×W (or B×H×W) at full resolution; `predictions` holds the
    N iterations in order, so the last one carries weight 1. With `edge_weight` > 0 the
    final prediction's gradients are also matched to the ground truth's. Returns the total
    under "loss" plus detached parts for logging. A batch without any valid pixel gives a
    zero loss that still depends on the predictions (so DDP's gradient reduction agrees).
    """
    if not predictions:
        raise ValueError("sequence_loss needs at least one iteration's prediction")
    for name, tensor in [("initial", initial), ("valid", valid)] + [
        (f"predictions[{i}]", p) for i, p in enumerate(predictions)
    ]:
        if tensor.shape != ground_truth.shape:
            raise ValueError(
                f"{name} has shape {tuple(tensor.shape)} but the ground truth has "
                f"{tuple(ground_truth.shape)}; pass full-resolution maps of the same layout"
            )
    mask = valid_mask(ground_truth, valid.bool(), max_disparity)
    if not mask.any():
        zero = initial.sum() * 0 + sum(p.sum() for p in predictions) * 0
        parts = {"initial": zero.detach(), "final_l1": zero.detach()}
        if edge_weight > 0:  # every rank logs the same keys, so DDP's reductions pair up
            parts["edge"] = zero.detach()
        return {"loss": zero, **parts}
    gt = ground_truth[mask]
    initial_loss = F.smooth_l1_loss(initial[mask], gt, reduction="mean")
    total = initial_weight * initial_loss
    count = len(predictions)
    final_l1 = None
    for index, prediction in enumerate(predictions, start=1):
        final_l1 = (prediction[mask] - gt).abs().mean()
        total = total + gamma ** (count - index) * final_l1
    parts = {"initial": initial_loss.detach(), "final_l1": final_l1.detach()}
    if edge_weight > 0:
        edge = _gradient_loss(predictions[-1], ground_truth, mask)
        total = total + edge_weight * edge
        parts["edge"] = edge.detach()
    return {"loss": total, **parts}
