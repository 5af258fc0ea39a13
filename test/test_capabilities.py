"""The machine's capabilities as the runtimes report them, and who is told what is missing."""

import pytest

from wave_stereo_ros.inference import capabilities

AVX2_ONLY = ("FP32", "INT8", "BIN", "EXPORT_IMPORT")  # OpenVINO on an AMD EPYC (Zen)
AMX = ("FP32", "BF16", "INT8", "BIN", "EXPORT_IMPORT")  # OpenVINO on a Xeon with AMX


@pytest.mark.parametrize("reported, bf16_missing", [(AVX2_ONLY, True), (AMX, False)])
def test_openvino_bf16_is_missing_exactly_where_the_runtime_does_not_report_it(
        monkeypatch, reported, bf16_missing):
    monkeypatch.setattr(capabilities, "openvino_capabilities", lambda device="CPU": reported)
    missing = capabilities.unavailable("openvino", "bf16")
    if bf16_missing:
        assert missing == "OpenVINO CPU lacks BF16 (it reports FP32, INT8, BIN, EXPORT_IMPORT)"
    else:
        assert missing is None
    assert capabilities.unavailable("openvino", "fp32") is None
    assert capabilities.unavailable("torch", "bf16") is None  # emulated where not native


def test_the_real_runtime_answers_as_openvino_itself_does():
    import openvino

    reported = openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    assert capabilities.openvino_capabilities() == tuple(reported)
    assert (capabilities.unavailable("openvino", "bf16") is None) == ("BF16" in reported)
    import torch

    kernels = torch.ops.mkldnn._is_mkldnn_bf16_supported()
    assert (capabilities.torch_bf16_note() is None) == kernels
    assert capabilities.torch_cpu_capability() == torch.backends.cpu.get_cpu_capability()
