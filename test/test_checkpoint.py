"""Checkpoint formats, prefixes, dtype casting and the error messages for bad files."""

import pickle

import pytest
import torch

from wave_stereo_ros.inference import StereoEngine, WeightsError
from wave_stereo_ros.model import (
    CheckpointError,
    WaveStereo,
    WaveStereoConfig,
    fill_deterministic,
    load_checkpoint,
    model_from_checkpoint,
    read_checkpoint,
    save_checkpoint,
)


@pytest.fixture(scope="module")
def source():
    return fill_deterministic(WaveStereo(), seed=7)


@pytest.fixture(scope="module")
def target():
    return WaveStereo()


def _same_weights(a, b):
    sb = b.state_dict()
    return all(torch.equal(v, sb[k]) for k, v in a.state_dict().items())


@pytest.mark.parametrize("wrapper, prefix", [
    (None, ""), (None, "module."), ("model", "model."), ("state_dict", ""),
    ("model_state", "module."), ("model_state_dict", ""), ("net", ""),
    ("network", "module.model."),
])
def test_release_formats_and_prefixes_load(source, target, tmp_path, wrapper, prefix):
    state = {prefix + k: v for k, v in source.state_dict().items()}
    payload = state if wrapper is None else {wrapper: state, "epoch": 3}
    torch.save(payload, tmp_path / "ckpt.pth")
    with torch.no_grad():
        for tensor in target.state_dict().values():
            tensor.zero_()
    meta = load_checkpoint(target, tmp_path / "ckpt.pth")
    assert _same_weights(source, target)
    assert meta == ({} if wrapper is None else {"epoch": 3})


def test_save_checkpoint_fp16_with_config_loads_into_fp32_model(source, tmp_path):
    config = WaveStereoConfig(tf_refine_every=2)
    model = fill_deterministic(WaveStereo(config), seed=7)
    save_checkpoint(tmp_path / "half.pth", model, dtype=torch.float16, step=10)
    state, meta = read_checkpoint(tmp_path / "half.pth")
    assert state["backbone.conv_stem.weight"].dtype == torch.float16
    assert state["backbone.bn1.num_batches_tracked"].dtype == torch.int64
    assert meta["step"] == 10 and WaveStereoConfig.from_dict(meta["config"]) == config
    fresh = WaveStereo()
    load_checkpoint(fresh, tmp_path / "half.pth")
    weight = fresh.backbone.conv_stem.weight
    assert weight.dtype == torch.float32
    torch.testing.assert_close(weight, model.backbone.conv_stem.weight.half().float())


def test_missing_file_names_the_file(target, tmp_path):
    with pytest.raises(CheckpointError, match="nope.pth does not exist"):
        load_checkpoint(target, tmp_path / "nope.pth")


def test_truncated_file_is_a_clear_error_without_pickle_traceback(source, target, tmp_path):
    save_checkpoint(tmp_path / "full.pth", source)
    data = (tmp_path / "full.pth").read_bytes()
    (tmp_path / "cut.pth").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cut.pth cannot be read") as info:
        load_checkpoint(target, tmp_path / "cut.pth")
    assert info.value.__cause__ is None and info.value.__suppress_context__


class Foreign:
    pass


def test_foreign_pickle_is_refused_by_weights_only(target, tmp_path):
    (tmp_path / "evil.pth").write_bytes(pickle.dumps({"model": Foreign()}, protocol=2))
    with pytest.raises(CheckpointError, match="evil.pth cannot be read"):
        load_checkpoint(target, tmp_path / "evil.pth")
    (tmp_path / "text.pth").write_text("hello")
    with pytest.raises(CheckpointError, match="text.pth cannot be read"):
        load_checkpoint(target, tmp_path / "text.pth")


def test_foreign_state_dict_lists_missing_and_unexpected_keys(target, tmp_path):
    torch.save(torch.nn.Linear(3, 2).state_dict(), tmp_path / "linear.pth")
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(target, tmp_path / "linear.pth")
    message = str(info.value)
    assert "linear.pth" in message
    assert "missing keys 665: backbone.conv_stem.weight" in message
    assert "unexpected keys 2: weight, bias" in message
    torch.save({"optimizer": {"lr": 1}}, tmp_path / "opt.pth")
    with pytest.raises(CheckpointError, match="opt.pth contains no tensors.*'optimizer'"):
        load_checkpoint(target, tmp_path / "opt.pth")


def test_shape_mismatches_are_listed(source, target, tmp_path):
    state = dict(source.state_dict())
    state["spx_gru.bias"] = torch.zeros(5)
    torch.save(state, tmp_path / "shape.pth")
    with pytest.raises(CheckpointError,
                       match=r"shape mismatches 1: spx_gru.bias \(file \(5,\), model \(9,\)\)"):
        load_checkpoint(target, tmp_path / "shape.pth")


def test_non_strict_loads_the_matching_part(source, tmp_path):
    state = {k: v for k, v in source.state_dict().items() if k.startswith("backbone.")}
    torch.save(state, tmp_path / "backbone.pth")
    fresh = WaveStereo()
    load_checkpoint(fresh, tmp_path / "backbone.pth", strict=False)
    assert torch.equal(fresh.backbone.conv_stem.weight, source.backbone.conv_stem.weight)


def test_model_from_checkpoint_builds_the_stored_architecture(source, tmp_path):
    small = fill_deterministic(WaveStereo(WaveStereoConfig(tf_layers=2, tf_dpt_levels=1)))
    save_checkpoint(tmp_path / "small.pth", small, note="kept")
    model, meta = model_from_checkpoint(tmp_path / "small.pth")
    assert (model.config.tf_layers, model.config.tf_dpt_levels) == (2, 1)
    assert _same_weights(small, model) and meta["note"] == "kept"
    # A release-style bare state_dict has no config and gets the released architecture.
    torch.save(source.state_dict(), tmp_path / "bare.pth")
    model, _ = model_from_checkpoint(tmp_path / "bare.pth")
    assert model.config == WaveStereoConfig() and _same_weights(source, model)


def test_a_stored_config_the_network_cannot_build_is_named(source, tmp_path):
    config = {**WaveStereoConfig().to_dict(), "max_disp": 100}
    torch.save({"state_dict": source.state_dict(), "config": config}, tmp_path / "odd.pth")
    with pytest.raises(CheckpointError, match="odd.pth has an unusable config: max_disp must"):
        model_from_checkpoint(tmp_path / "odd.pth")
    with pytest.raises(WeightsError, match="unusable config.*To fix"):
        StereoEngine(weights=str(tmp_path / "odd.pth"), device="cpu")


def test_engine_wraps_checkpoint_errors_as_weights_error(tmp_path):
    torch.save(torch.nn.Linear(3, 2).state_dict(), tmp_path / "linear.pth")
    with pytest.raises(WeightsError, match="linear.pth does not fit.*zeroshot.pth"):
        StereoEngine(weights=str(tmp_path / "linear.pth"), device="cpu")
    with pytest.raises(WeightsError, match="no weights file at .*missing.pth"):
        StereoEngine(weights=str(tmp_path / "missing.pth"), device="cpu",
                     allow_random_weights=True)
