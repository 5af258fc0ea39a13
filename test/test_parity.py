"""Parity with the authors' released implementation (docs/testing.md, "Parity with ...").

The fixture holds the release's outputs for Motorcycle at 160×320 under the seeded
weights of that recipe; our network, filled by the same recipe, must reproduce every array
to 99.9 % of values within 1e-3 and a mean absolute difference below 1e-4.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

from wave_stereo_ros.inference import StereoEngine
from wave_stereo_ros.model import WaveStereo, fill_deterministic, save_checkpoint

FIXTURE = Path(__file__).resolve().parent / "data" / "parity_motorcycle_160x320.npz"
MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


@pytest.fixture(scope="module")
def fixture():
    return dict(np.load(FIXTURE))


@pytest.fixture(scope="module")
def model(fixture):
    return fill_deterministic(WaveStereo(), int(fixture["seed"])).eval()


def _normalise(rgb):
    return (torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255 - MEAN) / STD


def assert_matches(ours, reference):
    diff = np.abs(np.asarray(ours, np.float64) - reference)
    assert ours.shape == reference.shape
    assert (diff <= 1e-3).mean() >= 0.999, f"only {100 * (diff <= 1e-3).mean():.3f}% within 1e-3"
    assert diff.mean() < 1e-4, f"mean abs diff {diff.mean():.3g}"


@pytest.fixture(scope="module")
def eight_iterations(model, fixture):
    with torch.inference_mode():
        return model(_normalise(fixture["left_rgb"]), _normalise(fixture["right_rgb"]),
                     iterations=8)


def test_front_end_prob(eight_iterations, fixture):
    assert_matches(eight_iterations.prob[0].numpy(), fixture["prob"])


def test_front_end_initial_disparity(eight_iterations, fixture):
    assert_matches(eight_iterations.init_disparity[0, 0].numpy(), fixture["init_disp_up"])


def test_consistency_guided_8_iterations(eight_iterations, fixture):
    assert eight_iterations.pgcp_iterations == [0, 3, 6]
    assert_matches(eight_iterations.disparity[0, 0].numpy(),
                   fixture["disp_consistency_guided_it8"])


def test_consistency_guided_1_iteration(model, fixture):
    with torch.inference_mode():
        pred = model(_normalise(fixture["left_rgb"]), _normalise(fixture["right_rgb"]),
                     iterations=1)
    assert pred.pgcp_iterations == [0]
    assert_matches(pred.disparity[0, 0].numpy(), fixture["disp_consistency_guided_it1"])


def test_standard_upsampling_4_iterations(model, fixture):
    with torch.inference_mode():
        pred = model(_normalise(fixture["left_rgb"]), _normalise(fixture["right_rgb"]),
                     iterations=4, upsample_mode="standard")
    assert model.config.context_upsample_mode == "consistency_guided"  # per call, not stored
    assert_matches(pred.disparity[0, 0].numpy(), fixture["disp_standard_it4"])


def test_pgcp_is_not_a_no_op_with_these_weights(model, fixture, eight_iterations):
    with torch.no_grad():
        model.update_block.tf_gate.zero_()
        try:
            pred = model(_normalise(fixture["left_rgb"]), _normalise(fixture["right_rgb"]),
                         iterations=8)
        finally:
            model.update_block.tf_gate.fill_(-0.1)
    moved = (pred.disparity - eight_iterations.disparity).abs().mean().item()
    assert 5.0 < moved < 8.0  # the recipe's fixture: 6.5 px on average


def test_engine_reproduces_release_through_a_checkpoint_file(model, fixture, tmp_path):
    path = tmp_path / "parity.pth"
    save_checkpoint(path, model)
    engine = StereoEngine(weights=str(path), device="cpu", backend="torch", precision="fp32",
                          iterations=8)
    result = engine.infer(fixture["left_rgb"], fixture["right_rgb"])
    reference = fixture["disp_consistency_guided_it8"]
    assert result.network_size == (160, 320) and result.scale == 1.0
    assert result.pgcp_injections == 3
    assert not np.isnan(result.disparity).any()  # all within 0..192 here
    assert_matches(result.disparity, reference)
