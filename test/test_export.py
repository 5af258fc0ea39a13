"""ONNX export and the exported backends: op rewrites, validity, parity, cache, errors.

Sizes are the parity fixture's 160×320 (8 iterations, exported once per module) and 64×96
with 1 iteration where only the plumbing matters.
"""

import json
from pathlib import Path
from unittest import mock

import numpy as np
import onnx
import pytest
import torch

from wave_stereo_ros.inference import DEFAULT_WEIGHTS, StereoEngine
from wave_stereo_ros.inference import export as export_module
from wave_stereo_ros.inference.export import NetworkSettings, export_onnx, state_sha256
from wave_stereo_ros.model import WaveStereo, export_ops, fill_deterministic
from wave_stereo_ros.model.cost_volume import _diagonals, _diagonals_by_reshape
from wave_stereo_ros.model.upsampling import (
    _neighbours,
    _neighbours_by_slicing,
    _select_by_mask,
    context_upsample,
)
from wave_stereo_ros.tools import export as export_command

FIXTURE = Path(__file__).resolve().parent / "data" / "parity_motorcycle_160x320.npz"


def _exporting():
    return mock.patch.object(export_ops, "exporting", return_value=True)


def test_flat_gather_equals_torch_gather_with_broadcast_index():
    g = torch.Generator().manual_seed(0)
    source = torch.randn(2, 5, 4, 6, generator=g)
    along_d = torch.randint(0, 5, (2, 9, 4, 6), generator=g)  # the geometry lookup's shape
    along_w = torch.randint(0, 6, (2, 1, 4, 6), generator=g)  # the warp's: one index per pixel
    for dim, index in ((1, along_d), (3, along_w)):
        expected = export_ops.gather(source, dim, index)
        with _exporting():
            flat = export_ops.gather(source, dim, index)
        assert flat.shape == expected.shape == (2, 9 if dim == 1 else 5, 4, 6)
        assert torch.equal(flat, expected)
    assert torch.equal(expected[:, 2], torch.gather(source[:, 2], 2, along_w[:, 0]))


def test_diagonals_by_reshape_equal_the_gathered_ones():
    pairs = torch.randn(6, 20, 20, generator=torch.Generator().manual_seed(1))
    ours = _diagonals_by_reshape(pairs, 7)
    assert torch.equal(ours, _diagonals(pairs, 7))
    assert ours[0, 10, 3] == pairs[0, 10, 7] and ours[0, 2, 5] == 0  # x < d reads zero


def test_sliced_neighbourhood_and_masked_select_equal_unfold_and_gather():
    g = torch.Generator().manual_seed(2)
    disp = torch.rand(2, 1, 5, 7, generator=g) * 50
    assert torch.equal(_neighbours_by_slicing(disp), _neighbours(disp))
    cand = _neighbours(disp).view(2, 9, 5, 1, 7, 1)
    best = torch.randint(0, 9, (2, 1, 5, 4, 7, 4), generator=g)
    assert torch.equal(_select_by_mask(cand, best),
                       torch.gather(cand.expand(2, 9, 5, 4, 7, 4), 1, best))
    weights = torch.rand(2, 9, 20, 28, generator=g).softmax(1)
    for mode in ("standard", "consistency_guided"):
        with _exporting():
            exported = context_upsample(disp, weights, mode)
        torch.testing.assert_close(exported, context_upsample(disp, weights, mode),
                                   rtol=0, atol=1e-5)


def test_whole_network_in_export_mode_equals_eager():
    model = fill_deterministic(WaveStereo()).eval()
    g = torch.Generator().manual_seed(3)
    left, right = torch.randn(1, 3, 64, 96, generator=g), torch.randn(1, 3, 64, 96, generator=g)
    with torch.inference_mode():
        eager = model(left, right, iterations=2)
        with _exporting():
            exported = model(left, right, iterations=2)
    assert eager.disparity.abs().mean() > 1  # not a trivial output
    torch.testing.assert_close(exported.disparity, eager.disparity, rtol=0, atol=1e-4)


@pytest.fixture(scope="module")
def fixture():
    return dict(np.load(FIXTURE))


@pytest.fixture(scope="module")
def parity_model(fixture):
    return fill_deterministic(WaveStereo(), int(fixture["seed"])).eval()


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("model_cache")


@pytest.fixture(scope="module")
def torch_result(parity_model, fixture):
    engine = StereoEngine.from_model(parity_model, device="cpu", backend="torch",
                                     precision="fp32", iterations=8)
    return engine.infer(fixture["left_rgb"], fixture["right_rgb"])


def test_export_writes_a_checked_model_and_its_metadata(parity_model, tmp_path):
    settings = NetworkSettings(64, 96, iterations=1, pgcp_every=0, upsample_mode="standard")
    path = tmp_path / "m.onnx"
    info = export_onnx(parity_model, path, settings, "ab" * 32, weights="parity.pth")
    onnx.checker.check_model(str(path))
    graph = onnx.load(str(path)).graph
    shapes = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in list(graph.input) + list(graph.output)}
    assert shapes == {"left": [1, 64, 96, 3], "right": [1, 64, 96, 3],
                      "disparity": [1, 1, 64, 96], "confidence_mass": [1, 1, 16, 24],
                      "fp32_anchor": []}
    assert graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    ops = {node.op_type for node in graph.node}
    assert not ops & {"GatherElements", "GridSample", "Col2Im"}
    saved = json.loads((tmp_path / "m.json").read_text())
    assert saved == info
    assert (saved["weights_sha256"], saved["iterations"], saved["pgcp_every"]) == ("ab" * 32, 1, 0)
    assert (saved["height"], saved["width"], saved["upsample_mode"]) == (64, 96, "standard")
    assert saved["opset"] == 17 and saved["torch_version"] == torch.__version__
    assert saved["preprocess"] is True and saved["weights"] == "parity.pth"


@pytest.mark.parametrize("bad, message", [
    (dict(height=100, width=96), "multiples of 32"), (dict(iterations=0), "iterations"),
    (dict(pgcp_every=-1), "PGCP"), (dict(upsample_mode="nearest"), "upsample mode"),
    (dict(opset=16), "opset"),
])
def test_export_settings_are_checked_before_tracing(bad, message):
    with pytest.raises(ValueError, match=message):
        NetworkSettings(**{"height": 64, "width": 96, **bad})


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_fp32_backends_match_torch_on_the_parity_fixture(backend, parity_model, fixture, cache,
                                                         torch_result):
    engine = StereoEngine.from_model(parity_model, device="cpu", iterations=8, backend=backend,
                                     precision="fp32", cache_dir=str(cache))
    result = engine.infer(fixture["left_rgb"], fixture["right_rgb"])
    assert result.device == {"onnxruntime": "onnxruntime:cpu", "openvino": "openvino:CPU"}[backend]
    assert (result.network_size, result.pgcp_injections) == ((160, 320), 3)
    diff = np.abs(result.disparity - torch_result.disparity)
    assert (diff <= 0.01).mean() >= 0.999, f"{100 * (diff <= 0.01).mean():.3f}% within 0.01 px"
    release = np.abs(result.disparity - fixture["disp_consistency_guided_it8"])
    assert (release <= 0.01).mean() >= 0.999
    assert np.abs(result.confidence - torch_result.confidence).max() < 1e-3


@pytest.mark.needs_precision("openvino", "bf16")
def test_openvino_bf16_stays_as_close_to_fp32_as_torch_bf16(parity_model, fixture, cache,
                                                            torch_result):
    # The fp32 test above has compiled into the same cache: a bf16 engine must not pick up
    # its compiled blob (OpenVINO's cache key ignores the precision hint).
    engine = StereoEngine.from_model(parity_model, device="cpu", iterations=8,
                                     backend="openvino", precision="bf16", cache_dir=str(cache))
    result = engine.infer(fixture["left_rgb"], fixture["right_rgb"])
    diff = np.abs(result.disparity - torch_result.disparity)
    assert result.precision == "bf16"
    # Measured: mean 0.13 px and 99.64 % within 1 px; torch bf16 autocast 0.15 px, 99.58 %.
    assert diff.mean() < 0.25 and (diff <= 1).mean() > 0.99


def test_second_engine_reuses_the_cached_export_and_settings_changes_export_once(tmp_path):
    model = fill_deterministic(WaveStereo()).eval()
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    right = np.roll(left, -3, axis=1)
    with mock.patch.object(export_module, "export_onnx", wraps=export_module.export_onnx) as spy:
        first = StereoEngine.from_model(model, device="cpu", iterations=1, backend="onnxruntime",
                                        cache_dir=str(tmp_path))
        expected = first.infer(left, right).disparity
        assert spy.call_count == 1
        second = StereoEngine.from_model(model, device="cpu", iterations=1,
                                         backend="onnxruntime", cache_dir=str(tmp_path))
        np.testing.assert_array_equal(second.infer(left, right).disparity, expected)
        assert spy.call_count == 1  # read from disk
        second.configure(iterations=2)
        second.infer(left, right)
        second.configure(iterations=1)
        second.infer(left, right)
        second.configure(iterations=2)
        second.infer(left, right)
        assert spy.call_count == 2  # one export for the new setting, then none
    folder = tmp_path / "onnx" / state_sha256(model)[:16]
    assert sorted(p.name for p in folder.glob("*.onnx")) == [
        "64x96_it1_pgcp3_cg_u8_op17.onnx", "64x96_it2_pgcp3_cg_u8_op17.onnx"]


@pytest.mark.parametrize("settings, message", [
    (dict(backend="tensorflow"), "backend must be one of"),
    (dict(backend="torch", backend_device="cuda"), "torch backend runs on device"),
    (dict(backend="onnxruntime", backend_device="tensorrt"), "no TensorrtExecutionProvider"),
    (dict(backend="onnxruntime", backend_device="cuda:1"), "no CUDAExecutionProvider"),
    (dict(backend="onnxruntime", backend_device="gpu"), r"cpu, cuda\[:N\] or tensorrt"),
    (dict(backend="onnxruntime", precision="bf16"), "bf16 on a CPU: use backend openvino"),
    (dict(backend="openvino", backend_device="NPU"), "'NPU' is not available"),
    (dict(backend="openvino", precision="int8"), "cannot run int8"),
])
def test_unavailable_providers_devices_and_precisions_are_clear_errors(settings, message):
    import onnxruntime

    if settings.get("backend_device", "").startswith(("cuda", "tensorrt")):
        provider = "CUDA" if "cuda" in settings["backend_device"] else "Tensorrt"
        if f"{provider}ExecutionProvider" in onnxruntime.get_available_providers():
            pytest.skip(f"{provider} is available here")
    with pytest.raises(ValueError, match=message):
        StereoEngine.from_model(WaveStereo(), device="cpu", **settings)


def test_export_command_writes_checks_and_reports_agreement(tmp_path, capsys):
    out = tmp_path / "wave.onnx"
    assert export_command.main([str(out), "--size", "64x96", "--iterations", "1"]) == 0
    printed = capsys.readouterr().out
    assert "onnx.checker passed" in printed and "disparity: max |Δ|" in printed
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["weights_sha256"] == export_module.file_sha256(DEFAULT_WEIGHTS)
    assert info["weights_sha256_of"] == "file" and info["pgcp_every"] == 3
    assert info["agreement_with_torch"]["disparity"]["within_0.01"] == 1.0
    assert info["agreement_with_torch"]["disparity"]["max_abs"] < 1e-3
    assert export_command.main([str(tmp_path / "bad.onnx"), "--size", "64x90"]) == 2
    assert "multiples of 32" in capsys.readouterr().err
