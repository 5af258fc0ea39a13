"""backend auto / precision auto against the machines the project meets, and on this one."""

import logging

import pytest

from wave_stereo_ros.inference import capabilities
from wave_stereo_ros.inference.runtime_choice import Machine, choose_runtime

AVX2_ONLY = Machine(openvino_cpu=("FP32", "INT8", "BIN", "EXPORT_IMPORT"))  # AMD EPYC (Zen 3)
AMX = Machine(openvino_cpu=("FP32", "BF16", "INT8", "BIN", "EXPORT_IMPORT"))  # Xeon with AMX
# AMD EPYC Zen 5 (avx512_bf16, no AMX), as OpenVINO 2026.4 lists it, BF16 first.
AVX512_BF16 = Machine(openvino_cpu=("BF16", "WINOGRAD", "FP32", "INT8", "BIN", "EXPORT_IMPORT"))
NO_OPENVINO = Machine()
CUDA = Machine(cuda_gpu="NVIDIA H100", cuda_bf16=True, openvino_cpu=AVX2_ONLY.openvino_cpu)
OLD_CUDA = Machine(cuda_gpu="Tesla T4", cuda_bf16=False)


@pytest.mark.parametrize("machine, backend, precision, reason", [
    (AVX2_ONLY, "openvino", "fp32", "backend auto: openvino on the CPU (no CUDA GPU); precision "
     "auto: fp32 (OpenVINO does not report BF16 for this CPU)"),
    (AMX, "openvino", "bf16", "backend auto: openvino on the CPU (no CUDA GPU); precision auto: "
     "bf16 (OpenVINO reports BF16 for this CPU)"),
    (AVX512_BF16, "openvino", "bf16", "backend auto: openvino on the CPU (no CUDA GPU); precision "
     "auto: bf16 (OpenVINO reports BF16 for this CPU)"),
    (NO_OPENVINO, "torch", "fp32", "backend auto: torch on the CPU (no CUDA GPU, OpenVINO not "
     "installed); precision auto: fp32 (OpenVINO is not installed to report bf16 support)"),
    (CUDA, "torch", "bf16", "backend auto: torch on the CUDA GPU (NVIDIA H100); precision auto: "
     "bf16 (the GPU has bf16)"),
    (OLD_CUDA, "torch", "fp32", "backend auto: torch on the CUDA GPU (Tesla T4); precision auto: "
     "fp32 (the GPU has no bf16)"),
])
def test_auto_picks_the_fastest_path_each_machine_reports(machine, backend, precision, reason):
    assert tuple(vars(choose_runtime(machine)).values()) == (backend, precision, reason)


def test_explicit_values_win_and_auto_fills_only_the_rest():
    assert vars(choose_runtime(AMX, backend="torch", precision="fp32")) == {
        "backend": "torch", "precision": "fp32", "reason": ""}
    torch_on_amx = choose_runtime(AMX, backend="torch")
    assert (torch_on_amx.backend, torch_on_amx.precision) == ("torch", "bf16")
    assert choose_runtime(AMX, precision="fp32").backend == "openvino"
    assert choose_runtime(CUDA, backend="onnxruntime", backend_device="cuda:0").precision == "fp16"
    assert choose_runtime(AVX2_ONLY, backend="onnxruntime").precision == "fp32"
    assert choose_runtime(AMX, backend="openvino", backend_device="GPU.1").precision == "fp16"
    # The torch device decides between GPU and CPU: cpu keeps CUDA out, cuda asks for it.
    on_cpu = choose_runtime(CUDA, device="cpu")
    assert (on_cpu.backend, on_cpu.precision) == ("openvino", "fp32")
    assert "(device cpu)" in on_cpu.reason
    assert choose_runtime(AVX2_ONLY, device="cuda:1").backend == "torch"
    assert choose_runtime(AVX2_ONLY, device="meta").backend == "torch"  # torch names the error


def test_the_engine_resolves_auto_on_this_machine_and_logs_why(caplog):
    from wave_stereo_ros.inference import StereoEngine
    from wave_stereo_ros.model import WaveStereo

    expected = choose_runtime(capabilities.this_machine())
    with caplog.at_level(logging.INFO, logger="wave_stereo_ros.inference.engine"):
        engine = StereoEngine.from_model(WaveStereo())
    assert (engine.backend, engine.precision) == (expected.backend, expected.precision)
    assert engine.runtime_choice == expected.reason and expected.reason in caplog.text
    explicit = StereoEngine.from_model(WaveStereo(), backend="torch", precision="fp32")
    assert (explicit.backend, explicit.precision, explicit.runtime_choice) == (
        "torch", "fp32", "")
