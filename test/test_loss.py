"""The training loss against hand-computed numbers."""

import pytest
import torch

from wave_stereo_ros.training.loss import sequence_loss


def tiny_example():
    # One 1x1x2x2 image; the pixel with gt 0 is invalid (not > 0) and the one with gt 250 is
    # beyond max_disparity 192, so only the two left-column pixels are supervised.
    gt = torch.tensor([[[[2.0, 0.0], [4.0, 250.0]]]])
    valid = torch.ones_like(gt, dtype=torch.bool)
    initial = torch.tensor([[[[2.5, 9.0], [1.0, 9.0]]]])
    first = torch.tensor([[[[3.0, 9.0], [4.0, 9.0]]]])
    second = torch.tensor([[[[2.0, 9.0], [6.0, 9.0]]]])
    return initial, [first, second], gt, valid


def test_loss_matches_hand_computation():
    initial, predictions, gt, valid = tiny_example()
    # SmoothL1 (beta 1): |0.5| -> 0.5*0.25 = 0.125; |3| -> 3 - 0.5 = 2.5; mean 1.3125.
    # Iteration 1 (weight 0.9^(2-1) = 0.9): L1 mean (1 + 0) / 2 = 0.5.
    # Iteration 2 (weight 0.9^0 = 1): L1 mean (0 + 2) / 2 = 1.0.
    expected = 0.5 * 1.3125 + 0.9 * 0.5 + 1.0 * 1.0
    out = sequence_loss(initial, predictions, gt, valid, max_disparity=192)
    assert out["loss"].item() == pytest.approx(expected)
    assert out["initial"].item() == pytest.approx(1.3125)
    assert out["final_l1"].item() == pytest.approx(1.0)


def test_valid_flag_and_gradients():
    initial, predictions, gt, valid = tiny_example()
    valid[0, 0, 1, 0] = False  # drop the gt=4 pixel: everything is then the (2, ...) pixel
    predictions = [p.clone().requires_grad_() for p in predictions]
    out = sequence_loss(initial, predictions, gt, valid)
    assert out["loss"].item() == pytest.approx(0.5 * 0.125 + 0.9 * 1.0 + 0.0)
    out["loss"].backward()
    assert predictions[0].grad[0, 0, 0, 0].item() == pytest.approx(0.9)
    assert predictions[0].grad[0, 0, 1, 1].item() == 0.0


def test_edge_term_is_optional_and_counts_gradient_mismatch():
    gt = torch.tensor([[[[1.0, 2.0, 3.0]]]])
    valid = torch.ones_like(gt, dtype=torch.bool)
    flat = torch.full_like(gt, 2.0)
    base = sequence_loss(flat, [flat], gt, valid)["loss"].item()
    with_edge = sequence_loss(flat, [flat], gt, valid, edge_weight=0.5)
    # Horizontal differences: prediction 0, 0 vs gt 1, 1 -> mean 1; no vertical pairs.
    assert with_edge["edge"].item() == pytest.approx(1.0)
    assert with_edge["loss"].item() == pytest.approx(base + 0.5)


def test_no_valid_pixels_gives_zero_loss_that_still_backpropagates():
    gt = torch.zeros(1, 1, 2, 2)
    prediction = torch.ones(1, 1, 2, 2, requires_grad=True)
    out = sequence_loss(prediction, [prediction], gt, torch.ones_like(gt, dtype=torch.bool))
    out["loss"].backward()
    assert out["loss"].item() == 0.0 and prediction.grad is not None


def test_shape_mismatch_names_the_tensor():
    gt = torch.ones(1, 1, 2, 2)
    with pytest.raises(ValueError, match=r"predictions\[0\]"):
        sequence_loss(gt, [torch.ones(1, 2, 2)], gt, gt.bool())


def test_a_batch_without_valid_pixels_reports_the_same_parts():
    # DDP averages every logged part across ranks, so an empty batch must report them all.
    gt = torch.zeros(1, 1, 2, 3)
    prediction = torch.ones(1, 1, 2, 3, requires_grad=True)
    valid = torch.ones_like(gt, dtype=torch.bool)
    empty = sequence_loss(prediction, [prediction], gt, valid, edge_weight=0.5)
    full = sequence_loss(prediction, [prediction], gt + 1.5, valid, edge_weight=0.5)
    assert empty.keys() == full.keys() and "edge" in empty
