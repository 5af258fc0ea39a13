"""``backend: auto`` and ``precision: auto``: the fastest path this machine's runtimes report.

One pure function over a description of the machine, so that every rule is tested against
the machines the project meets (no GPU, CUDA, AMX, avx512_bf16, AVX2 only) without owning them:

- a CUDA GPU: torch on it, in bf16 where the GPU has it, else fp32 (fp16 is never chosen
  for the user: its range is untested on this network);
- no CUDA GPU: OpenVINO on the CPU when it is installed, else torch on the CPU; bf16 where
  OpenVINO reports BF16 (AMX, avx512_bf16), fp32 elsewhere (on AVX2 bf16 is emulated);
- onnxruntime and OpenVINO on a GPU or NPU: fp16 (their reduced precision there).

An explicit backend or precision is kept as given; the engine checks it as before.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

AUTO = "auto"


@dataclass(frozen=True)
class Machine:
    """What the runtimes report, as :func:`.capabilities.this_machine` reads it."""

    cuda_gpu: Optional[str] = None
    """Name of the first CUDA GPU torch sees; None without one."""
    cuda_bf16: bool = False
    openvino_cpu: Tuple[str, ...] = ()
    """OpenVINO's OPTIMIZATION_CAPABILITIES of the CPU; empty without OpenVINO."""


@dataclass(frozen=True)
class RuntimeChoice:
    """The backend and precision to build, and why, in words for the log."""

    backend: str
    precision: str
    reason: str


def choose_runtime(machine: Machine, backend: str = AUTO, precision: str = AUTO,
                   device: str = AUTO, backend_device: str = "") -> RuntimeChoice:
    """Resolve ``auto`` in ``backend`` and ``precision`` for ``machine``; keep explicit ones.

    ``device`` is the torch backend's: any value but ``auto`` and ``cpu`` (``cuda[:N]``)
    means torch, which then checks it; ``cpu`` keeps the GPU out of the choice.
    """
    reasons = []
    on_cuda = device.startswith("cuda") or (device == AUTO and machine.cuda_gpu is not None)
    if backend == AUTO:
        if on_cuda:
            backend = "torch"
            reasons.append(f"backend auto: torch on the CUDA GPU "
                           f"({machine.cuda_gpu or device})")
        elif device not in (AUTO, "cpu"):
            backend = "torch"
            reasons.append(f"backend auto: torch, which runs on device {device}")
        elif machine.openvino_cpu:
            backend = "openvino"
            reasons.append("backend auto: openvino on the CPU"
                           + (" (device cpu)" if machine.cuda_gpu else " (no CUDA GPU)"))
        else:
            backend = "torch"
            reasons.append("backend auto: torch on the CPU (no CUDA GPU, OpenVINO not "
                           "installed)")
    if precision == AUTO:
        precision, why = _auto_precision(machine, backend, on_cuda, backend_device)
        reasons.append(f"precision auto: {precision} ({why})")
    return RuntimeChoice(backend, precision, "; ".join(reasons))


def _auto_precision(machine: Machine, backend: str, on_cuda: bool, backend_device: str):
    """Return (precision, why) for a backend already chosen."""
    cpu_bf16 = "BF16" in machine.openvino_cpu
    cpu_why = ("OpenVINO reports BF16 for this CPU" if cpu_bf16 else
               "OpenVINO does not report BF16 for this CPU" if machine.openvino_cpu else
               "OpenVINO is not installed to report bf16 support")
    if backend == "torch":
        if on_cuda:
            return ("bf16", "the GPU has bf16") if machine.cuda_bf16 else (
                "fp32", "the GPU has no bf16")
        return ("bf16" if cpu_bf16 else "fp32"), cpu_why
    kind = (backend_device or "cpu").split(":")[0].split(".")[0].lower()
    if kind != "cpu":
        return "fp16", f"{backend} on {backend_device}"
    if backend == "openvino":
        return ("bf16" if cpu_bf16 else "fp32"), cpu_why
    return "fp32", "onnxruntime's CPU provider runs fp32 only"
