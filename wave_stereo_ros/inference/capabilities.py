"""What this machine's runtimes report they can run, asked once and kept in one place.

Precisions are decided from the runtimes themselves (OpenVINO's ``OPTIMIZATION_CAPABILITIES``,
torch's CPU capability and CUDA query), never from a CPU's brand name: an AMD EPYC Zen 3 (AVX2)
lists FP32 and INT8 only; an Intel Xeon with AMX, or an AMD EPYC Zen 5 (avx512_bf16), adds
BF16. The benchmarks, the parity check, the tests' capability skips and the automatic backend
choice all ask here.
"""

import functools
from typing import Optional, Tuple

from .runtime_choice import Machine

# OpenVINO's capability name of each precision the openvino backend runs.
OPENVINO_CAPABILITY = {"fp32": "FP32", "bf16": "BF16", "fp16": "FP16"}
# ONNX Runtime's execution provider of each onnxruntime backend_device kind.
ONNXRUNTIME_PROVIDERS = {"cpu": "CPUExecutionProvider", "cuda": "CUDAExecutionProvider",
                         "tensorrt": "TensorrtExecutionProvider"}


@functools.lru_cache(maxsize=None)
def openvino_capabilities(device: str = "CPU") -> Tuple[str, ...]:
    """OpenVINO's OPTIMIZATION_CAPABILITIES of ``device``; empty without OpenVINO or device."""
    try:
        import openvino
    except ImportError:
        return ()
    core = openvino.Core()
    family = device.split(".")[0]
    if family not in {d.split(".")[0] for d in core.available_devices}:
        return ()
    return tuple(core.get_property(device, "OPTIMIZATION_CAPABILITIES"))


@functools.lru_cache(maxsize=None)
def torch_cpu_capability() -> str:
    """Return the instruction set torch's CPU kernels dispatch to here, e.g. AVX2 or AVX512."""
    import torch

    return torch.backends.cpu.get_cpu_capability()


def torch_cpu_bf16_kernels() -> bool:
    """Whether oneDNN, torch's CPU convolution library, reports bf16 kernels on this CPU."""
    import torch

    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def unavailable(backend: str, precision: str, backend_device: str = "") -> Optional[str]:
    """Say what this machine lacks to run ``backend`` in ``precision``, or None.

    Asked of the runtimes: OpenVINO's capabilities of its device, ONNX Runtime's providers,
    torch's CUDA. torch bf16 on a CPU is never missing (it is emulated where not native,
    see :func:`torch_bf16_note`). Other bad settings are left to the engine's own errors.
    """
    if backend == "openvino":
        device = backend_device or "CPU"
        capabilities = openvino_capabilities(device)
        wanted = OPENVINO_CAPABILITY.get(precision)
        if capabilities and wanted not in capabilities:
            return (f"OpenVINO {device} lacks {wanted or precision} (it reports "
                    f"{', '.join(capabilities)})")
    elif backend == "onnxruntime":
        import onnxruntime

        provider = ONNXRUNTIME_PROVIDERS.get((backend_device or "cpu").split(":")[0])
        if provider and provider not in onnxruntime.get_available_providers():
            return f"onnxruntime has no {provider} here"
    elif backend == "torch":
        import torch

        if precision == "fp16" and not torch.cuda.is_available():
            return "torch fp16 needs CUDA, and there is none here"
        if (precision == "bf16" and torch.cuda.is_available()
                and not torch.cuda.is_bf16_supported()):
            return f"{torch.cuda.get_device_name()} has no bf16"
    return None


def torch_bf16_note() -> Optional[str]:
    """Why torch bf16 on this CPU is slow (emulated), or None where oneDNN has bf16 kernels."""
    if torch_cpu_bf16_kernels():
        return None
    return (f"torch bf16 is emulated on this CPU (oneDNN reports no bf16 kernels; torch "
            f"dispatches {torch_cpu_capability()}): it runs, slower than fp32")


def this_machine() -> Machine:
    """Describe this machine as :func:`.runtime_choice.choose_runtime` needs it."""
    import torch

    cuda = torch.cuda.is_available()
    return Machine(cuda_gpu=torch.cuda.get_device_name() if cuda else None,
                   cuda_bf16=cuda and torch.cuda.is_bf16_supported(),
                   openvino_cpu=openvino_capabilities("CPU"))
