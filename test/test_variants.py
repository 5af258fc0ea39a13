"""The named variants: what the compact network keeps of the full one, and what it costs.

It has every component under the same names, a fraction of the compute, stores its
architecture, and starts from the full weights where the two agree.
"""

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from wave_stereo_ros.model import (
    CheckpointError,
    WaveStereo,
    WaveStereoConfig,
    fill_deterministic,
    load_matching,
    model_from_checkpoint,
    save_checkpoint,
    variant_config,
)
from wave_stereo_ros.training.train import build_parser, train


def _macs(model, height, width, iterations):
    x = torch.randn(1, 3, height, width, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        model.eval()(x, x, iterations=iterations)
    return counter.get_total_flops() / 2


def test_full_is_the_released_configuration_and_variants_are_fresh_copies():
    assert variant_config("full") == WaveStereoConfig()
    compact = variant_config("compact")
    compact.hidden_dim = 8
    assert variant_config("compact").hidden_dim == 24
    with pytest.raises(ValueError, match="unknown WAVE-Stereo variant 'tiny'; known: full, "
                                         "compact"):
        variant_config("tiny")


def test_compact_has_every_component_under_the_same_names_at_a_fraction_of_the_compute():
    full, compact = WaveStereo(), WaveStereo(variant_config("compact"))
    top = {name for name, _ in full.named_children()}
    assert top == {name for name, _ in compact.named_children()}
    assert {"backbone", "cost_agg", "update_block", "context_zqr_conv", "spx_gru"} <= top
    assert ({n for n, _ in full.update_block.named_children()}
            == {n for n, _ in compact.update_block.named_children()}
            == {"encoder", "gru", "transformer", "disp_head", "mask_feat_4"})
    # The backbone is the full network's, tensor for tensor; the cost aggregation is the
    # full one's with fewer blocks.
    def shapes(model, prefix):
        return {k: v.shape for k, v in model.state_dict().items() if k.startswith(prefix)}

    assert shapes(compact, "backbone.") == shapes(full, "backbone.")
    full_aggregation = shapes(full, "cost_agg.")
    assert shapes(compact, "cost_agg.").items() < full_aggregation.items()
    # Per iteration at 1/4 resolution, and before the first, the compact one does far less.
    full_1, full_2 = _macs(full, 64, 96, 1), _macs(full, 64, 96, 2)
    small_1, small_2 = _macs(compact, 64, 96, 1), _macs(compact, 64, 96, 2)
    assert (small_2 - small_1) < 0.2 * (full_2 - full_1)
    assert small_1 < 0.4 * full_1
    pred = compact(*[torch.randn(1, 3, 64, 96)] * 2, iterations=2)
    assert pred.disparity.shape == (1, 1, 64, 96) and pred.prob.shape == (1, 48, 16, 24)


def test_a_compact_checkpoint_loads_as_compact_without_flags(tmp_path):
    compact = fill_deterministic(WaveStereo(variant_config("compact")))
    save_checkpoint(tmp_path / "compact.pth", compact)
    model, _ = model_from_checkpoint(tmp_path / "compact.pth")
    assert model.config == compact.config and model.config.variant == "compact"
    state = model.state_dict()
    assert all(torch.equal(v, state[k]) for k, v in compact.state_dict().items())


def test_load_matching_copies_shared_tensors_slices_narrower_ones_and_keeps_the_rest(tmp_path):
    full = fill_deterministic(WaveStereo(), seed=3)
    save_checkpoint(tmp_path / "full.pth", full)
    compact = WaveStereo(variant_config("compact"))
    before = {k: v.clone() for k, v in compact.state_dict().items()}
    copied, sliced, fresh = load_matching(compact, tmp_path / "full.pth")
    after, source = compact.state_dict(), full.state_dict()
    same = [k for k in after if k in source and source[k].shape == after[k].shape]
    narrower = [k for k in after if k in source and k not in same
                and source[k].dim() == after[k].dim()
                and all(s >= a for s, a in zip(source[k].shape, after[k].shape))]
    assert copied == len(same) and sliced == len(narrower) > 0
    assert fresh == len(after) - copied - sliced
    assert all(torch.equal(after[k], source[k]) for k in same)
    for k in narrower:
        assert torch.equal(after[k], source[k][tuple(slice(0, n) for n in after[k].shape)]), k
    assert all(torch.equal(after[k], before[k]) for k in after
               if k not in same and k not in narrower)
    assert torch.equal(after["backbone.conv_stem.weight"], source["backbone.conv_stem.weight"])
    gru = "update_block.gru.convz.weight"
    if gru in after:
        assert torch.equal(after[gru], source[gru][:24, :after[gru].shape[1]])
    torch.save({"state_dict": {"unrelated": torch.zeros(2)}}, tmp_path / "other.pth")
    with pytest.raises(CheckpointError, match="other.pth shares no tensor"):
        load_matching(compact, tmp_path / "other.pth")


def test_training_a_compact_run_from_full_weights_records_the_variant(tmp_path, capsys):
    full = fill_deterministic(WaveStereo(), seed=4)
    save_checkpoint(tmp_path / "full.pth", full)
    out = tmp_path / "run"
    train(build_parser().parse_args([
        "--out", str(out), "--crop", "64", "128", "--batch-size", "1", "--train-iters", "1",
        "--workers", "0", "--threads", "1", "--device", "cpu", "--steps", "1",
        "--variant", "compact", "--init-weights", str(tmp_path / "full.pth")]))
    printed = capsys.readouterr().out
    assert "compact variant: from the full weights" in printed and "tensors copied" in printed
    model, meta = model_from_checkpoint(out / "last.pth")
    assert model.config.variant == "compact" and meta["args"]["variant"] == "compact"
    assert meta["lineage"][-1]["variant"] == "full" and meta["lineage"][-1]["tensors_copied"] > 0
    assert meta["lineage"][-1]["tensors_sliced"] > 0
    # The cost aggregation started from the full weights (one step at lr ~0 barely moves it).
    delta = (model.cost_agg.conv0[0].pwconv[0].weight
             - full.cost_agg.conv0[0].pwconv[0].weight).abs().max()
    assert delta < 1e-3
