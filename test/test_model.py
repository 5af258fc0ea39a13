"""The network's structure and behaviour: state_dict layout, schedule, attention, gradients."""

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from wave_stereo_ros.model import WaveStereo, WaveStereoConfig, fill_deterministic
from wave_stereo_ros.model.cost_volume import correlation_volume
from wave_stereo_ros.model.geometry import GeometryVolume
from wave_stereo_ros.model.gwce import warp_right
from wave_stereo_ros.model.pgcp import HeadMixingAttention

TSV = Path(__file__).resolve().parent / "data" / "official_state_dict.tsv"


@pytest.fixture(scope="module")
def model():
    return fill_deterministic(WaveStereo()).eval()


def _images(h=64, w=96, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(1, 3, h, w, generator=g), torch.randn(1, 3, h, w, generator=g)


def test_state_dict_equals_release_tsv(model):
    expected = []
    for line in TSV.read_text().splitlines():
        if line and not line.startswith("#"):
            name, shape, dtype = line.split("\t")
            expected.append((name, tuple(int(s) for s in shape.split(",") if s), dtype))
    ours = [(k, tuple(v.shape), str(v.dtype).removeprefix("torch."))
            for k, v in model.state_dict().items()]
    assert len(expected) == 665
    assert ours == expected


def test_config_yaml_round_trip_and_release_spelling(tmp_path):
    cfg = WaveStereoConfig(tf_refine_every=2, context_upsample_mode="standard")
    cfg.to_yaml(tmp_path / "c.yaml")
    assert WaveStereoConfig.from_yaml(tmp_path / "c.yaml") == cfg
    released = WaveStereoConfig.from_dict({"MAX_DISP": 192, "AGGREGATION_BLOCKS": [1, 2, 4],
                                           "TF_REFINE_EVERY": 3})
    assert released == WaveStereoConfig()
    with pytest.raises(ValueError, match="unknown WaveStereoConfig keys.*'tf_dimm'"):
        WaveStereoConfig.from_dict({"tf_dimm": 3})
    with pytest.raises(ValueError, match="upsample mode"):
        WaveStereoConfig(context_upsample_mode="nearest")


def test_config_defaults_and_limits_are_the_engine_settings():
    from wave_stereo_ros.model.config import validate_iterations, validate_runtime
    from wave_stereo_ros.settings import DEFAULTS

    config = WaveStereoConfig()
    assert (config.inference_iters, config.tf_refine_every, config.context_upsample_mode) == (
        DEFAULTS["iterations"], DEFAULTS["pgcp_every"], DEFAULTS["upsample_mode"])
    with pytest.raises(ValueError, match="inference_iters must be in 1..32, got 33"):
        WaveStereoConfig(inference_iters=33)
    with pytest.raises(ValueError, match="iterations must be an integer, got 2.5"):
        validate_iterations(2.5)
    with pytest.raises(ValueError, match="PGCP period must be in 0..32, got -1"):
        validate_runtime(-1, "standard", 1.0)
    with pytest.raises(ValueError, match="upsample mode must be one of consistency_guided, "
                                         "standard, got 'nearest'"):
        validate_runtime(3, "nearest", 1.0)


def test_correlation_matches_definition():
    g = torch.Generator().manual_seed(1)
    left, right = torch.randn(2, 5, 3, 20, generator=g), torch.randn(2, 5, 3, 20, generator=g)
    volume = correlation_volume(left, right, 7)
    expected = torch.zeros(2, 7, 3, 20)
    for d in range(7):
        expected[:, d, :, d:] = (left[..., d:] * right[..., : 20 - d]).mean(1)
    torch.testing.assert_close(volume, expected)


def test_geometry_lookup_matches_grid_sample_reference():
    g = torch.Generator().manual_seed(2)
    cost = torch.randn(1, 12, 3, 4, generator=g)
    disp = torch.tensor([-3.0, 0.0, 0.3, 5.5, 10.9, 11.0, 14.2, 20.0, 2.0, 7.25, 1.5, 9.0])
    disp = disp.view(1, 1, 3, 4)
    ours = GeometryVolume(cost, 2, 4).lookup(disp)
    # Reference: IGEV-style 1-row grid_sample (align_corners, zero padding) per pixel.
    rows = cost.permute(0, 2, 3, 1).reshape(12, 1, 1, 12)
    levels, expected = [rows, F.avg_pool2d(rows, (1, 2), (1, 2))], []
    for i, vol in enumerate(levels):
        x = disp.reshape(12, 1, 1, 1) / 2 ** i + torch.arange(-4, 5.0).view(1, 1, 9, 1)
        grid = torch.cat([2 * x / (vol.shape[-1] - 1) - 1, torch.zeros_like(x)], -1)
        sampled = F.grid_sample(vol, grid, align_corners=True)
        expected.append(sampled.view(1, 3, 4, 9).permute(0, 3, 1, 2))
    torch.testing.assert_close(ours, torch.cat(expected, 1), atol=1e-5, rtol=1e-5)


def test_warp_matches_grid_sample_border():
    g = torch.Generator().manual_seed(3)
    right = torch.randn(1, 4, 5, 16, generator=g)
    disp = torch.rand(1, 1, 5, 16, generator=g) * 20 - 2
    h, w = 5, 16
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                            torch.arange(w, dtype=torch.float32), indexing="ij")
    grid = torch.stack([2 * (xs - disp[0, 0]) / (w - 1) - 1, 2 * ys / (h - 1) - 1], -1)[None]
    expected = F.grid_sample(right, grid, padding_mode="border", align_corners=True)
    torch.testing.assert_close(warp_right(right, disp), expected, atol=1e-5, rtol=1e-5)


def _pgcp_iterations(model, iterations, every):
    """Observe, with hooks, after which GRU step the transformer actually ran."""
    gru_calls, fired = [], []
    hooks = [model.update_block.gru.register_forward_hook(lambda *a: gru_calls.append(1)),
             model.update_block.transformer.register_forward_hook(
                 lambda *a: fired.append(len(gru_calls) - 1))]
    try:
        with torch.inference_mode():
            pred = model(*_images(64, 64), iterations=iterations, pgcp_every=every)
    finally:
        for hook in hooks:
            hook.remove()
    assert len(gru_calls) == iterations
    assert pred.pgcp_iterations == fired
    return fired


def test_pgcp_fires_on_iterations_0_3_6_of_8_and_never_with_k0(model):
    assert _pgcp_iterations(model, 8, 3) == [0, 3, 6]
    assert _pgcp_iterations(model, 4, 0) == []
    assert _pgcp_iterations(model, 3, 1) == [0, 1, 2]


def _token_dependencies(tokens, heads, head_dim):
    """Which input tokens feed each output token through (B,heads,N,hd) → (B,N,C) reshape."""
    dim = heads * head_dim
    return [{(f % (tokens * head_dim)) // head_dim for f in range(t * dim, (t + 1) * dim)}
            for t in range(tokens)]


def test_attention_cross_token_pattern_is_the_released_layout():
    torch.manual_seed(0)
    attn = HeadMixingAttention(128, 4).eval()
    x = torch.randn(1, 6, 128)
    perturbed = x.clone()
    perturbed[0, 5] += 1.0
    with torch.no_grad():
        changed = (attn(perturbed) - attn(x)).abs().amax(-1)[0] > 1e-6
    expected = [5 in deps for deps in _token_dependencies(6, 4, 32)]
    assert changed.tolist() == expected
    assert 0 < sum(expected) < 6  # some tokens see the change, some do not
    textbook = torch.nn.MultiheadAttention(128, 4, bias=False, batch_first=True)
    with torch.no_grad():
        moved = (textbook(perturbed, perturbed, perturbed)[0]
                 - textbook(x, x, x)[0]).abs().amax(-1)[0] > 1e-6
    assert moved.all()  # textbook attention spreads to every token


def test_training_mode_outputs_and_gradients_reach_every_parameter():
    net = fill_deterministic(WaveStereo()).train()
    left, right = _images(64, 64, seed=4)
    pred = net(left, right, iterations=3)
    assert len(pred.iteration_disparities) == 3
    assert pred.init_disparity.shape == (1, 1, 64, 64)
    assert all(d.shape == (1, 1, 64, 64) for d in pred.iteration_disparities)
    assert len({d.data_ptr() for d in pred.iteration_disparities}) == 3
    loss = 0.5 * pred.init_disparity.mean() + sum(0.9 ** (3 - i) * d.mean() for i, d in
                                                 enumerate(pred.iteration_disparities, 1))
    loss.backward()
    # The decoder's last fusion block has no lateral input, so its RCU1 is unused in the
    # release too; every other parameter must receive a non-zero gradient.
    unused = "update_block.transformer.dpt.final_refine.res_conf_unit1."
    no_grad = [n for n, p in net.named_parameters()
               if not n.startswith(unused) and (p.grad is None or not p.grad.abs().sum() > 0)]
    assert no_grad == []
    assert all(p.grad is None for n, p in net.named_parameters() if n.startswith(unused))


def test_eval_mode_upsamples_only_the_last_iteration(model):
    with torch.inference_mode():
        pred = model(*_images(), iterations=3)
    assert len(pred.iteration_disparities) == 1
    assert pred.iteration_disparities[0] is pred.disparity
    assert pred.prob.shape == (1, 48, 16, 24)
    torch.testing.assert_close(pred.prob.sum(1), torch.ones(1, 16, 24))


def test_forward_rejects_unpadded_input(model):
    with pytest.raises(ValueError, match="multiples of 32"):
        model(torch.zeros(1, 3, 60, 96), torch.zeros(1, 3, 60, 96))
