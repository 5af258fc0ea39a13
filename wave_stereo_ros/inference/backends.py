"""Runtimes behind the engine: torch eager, ONNX Runtime and OpenVINO, one call shape.

Each backend takes the padded uint8 pair (1×H×W×3 RGB numpy) and the run-time settings and
returns torch tensors on the CPU or the torch device: disparity 1×1×H×W and the
confidence mass 1×1×H/4×W/4. The exported ones compile one model per (size, settings),
exported on first use into the on-disk cache (:func:`.export.cached_export`) and kept
compiled in memory, so a settings change costs one export once and nothing after. A cached
model the runtime cannot load is moved aside and exported again, once.
A requested device or precision the machine cannot run is a ValueError, never a fallback.
"""

import logging
import re
import shutil
from pathlib import Path
from typing import Dict

import numpy as np
import torch

from .capabilities import ONNXRUNTIME_PROVIDERS, OPENVINO_CAPABILITY, openvino_capabilities
from .confidence import confidence_mass
from .export import INPUTS, OUTPUTS, NetworkSettings, cached_export, partial_path, publish
from .preprocess import normalize_and_pad

log = logging.getLogger(__name__)


class TorchBackend:
    """PyTorch eager with autocast; pads in torch (replicate) like the release."""

    def __init__(self, model: torch.nn.Module, device: torch.device, autocast_dtype):
        self.model = model
        self.device = device
        self.autocast_dtype = autocast_dtype

    def describe(self) -> str:
        """Device string reported in results."""
        return str(self.device)

    def prepare(self, image: np.ndarray) -> torch.Tensor:
        """uint8 1×H×W×3 → normalised 1×3×H×W on the device."""
        x = torch.from_numpy(np.ascontiguousarray(image)).to(self.device)
        return normalize_and_pad(x.permute(0, 3, 1, 2), (0, 0))

    def run(self, left: np.ndarray, right: np.ndarray, settings: NetworkSettings):
        """Disparity and confidence mass for one padded pair."""
        x_left, x_right = self.prepare(left), self.prepare(right)
        with torch.autocast(self.device.type, dtype=self.autocast_dtype,
                            enabled=self.autocast_dtype != torch.float32):
            pred = self.model(x_left, x_right, iterations=settings.iterations,
                              pgcp_every=settings.pgcp_every,
                              upsample_mode=settings.upsample_mode)
        mass = confidence_mass(pred.prob.float(), pred.coarse_disparity)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        return pred.disparity.float(), mass


class ExportedBackend:
    """Shared part of the ONNX-based backends: export on demand, compile once per setting."""

    def __init__(self, model: torch.nn.Module, cache: Path):
        self.model = model
        self.cache = cache
        self.compiled: Dict[NetworkSettings, object] = {}
        self.exports = 0

    def run(self, left: np.ndarray, right: np.ndarray, settings: NetworkSettings):
        """Disparity and confidence mass for one padded pair."""
        runner = self.compiled.get(settings)
        if runner is None:
            log.info("%s: first frame at network size %dx%d, %d iterations: exporting (or "
                     "reading the cache) and compiling, which takes seconds once",
                     type(self).__name__, settings.height, settings.width, settings.iterations)
            runner = self.compiled[settings] = self.load(settings)
        outputs = self.infer(runner, {INPUTS[0]: left, INPUTS[1]: right})
        return tuple(torch.from_numpy(np.asarray(x, np.float32)) for x in outputs)

    def load(self, settings: NetworkSettings):
        """Compile the cached or exported model; one the runtime rejects is exported again."""
        name = type(self).__name__
        cached = None
        for retry in (False, True):
            cached = cached_export(self.model, settings, self.cache,
                                   rejected=cached.sha256 if retry else None)
            self.exports += cached.exported
            log.info("%s %s model %s", "exported" if cached.exported else "reusing cached", name,
                     cached.path)
            try:
                return self.compile(cached.path)
            except ValueError:
                raise  # a device or precision this machine lacks: no file is to blame
            except Exception as error:  # each runtime has its own types for an unreadable file
                if retry:
                    raise RuntimeError(
                        f"{name} cannot load {cached.path} even after exporting it again: "
                        f"{error}\nIf the cache is damaged, delete {self.cache} and restart; "
                        f"otherwise this runtime cannot run the export (use backend torch)"
                    ) from error
                log.warning("%s could not load %s, exporting it again: %s", name, cached.path,
                            error)
                self.discard_compiled(cached.path)


_ORT_DEVICE = re.compile(r"^(cpu|cuda|tensorrt)(?::(\d+))?$")
_ORT_PRECISIONS = {"cpu": ("fp32",), "cuda": ("fp32", "fp16"), "tensorrt": ("fp32", "fp16")}


class OnnxRuntimeBackend(ExportedBackend):
    """ONNX Runtime with exactly one execution provider: ``cpu``, ``cuda[:N]``, ``tensorrt[:N]``.

    fp16 on CUDA converts the graph with onnxruntime's float16 tool (inputs/outputs stay as
    they are); on TensorRT it enables TensorRT's fp16 kernels. CPU fallback of unsupported
    nodes is disabled, so a GPU provider either runs the whole graph or fails to load.
    """

    def __init__(self, model, cache: Path, device: str, precision: str, threads: int):
        import onnxruntime

        super().__init__(model, cache)
        self.ort = onnxruntime
        match = _ORT_DEVICE.match(device or "cpu")
        if not match:
            raise ValueError(f"onnxruntime backend_device must be cpu, cuda[:N] or "
                             f"tensorrt[:N], got {device!r}")
        self.kind, self.index = match.group(1), int(match.group(2) or 0)
        self.provider = ONNXRUNTIME_PROVIDERS[self.kind]
        available = onnxruntime.get_available_providers()
        if self.provider not in available:
            raise ValueError(f"onnxruntime has no {self.provider} on this machine (available: "
                             f"{', '.join(available)}); install onnxruntime-gpu with matching "
                             f"CUDA/TensorRT libraries, or use backend_device cpu")
        if precision not in _ORT_PRECISIONS[self.kind]:
            hint = " (bf16 on a CPU: use backend openvino or torch)" if precision == "bf16" else ""
            raise ValueError(f"onnxruntime {self.kind} runs "
                             f"{' or '.join(_ORT_PRECISIONS[self.kind])}, not {precision}{hint}")
        self.precision = precision
        self.threads = threads

    def describe(self) -> str:
        """Device string reported in results."""
        return f"onnxruntime:{self.kind}" + (f":{self.index}" if self.kind != "cpu" else "")

    def compile(self, path: Path):
        """One InferenceSession on the requested provider only."""
        options = self.ort.SessionOptions()
        options.intra_op_num_threads = self.threads
        options.graph_optimization_level = self.ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if self.kind != "cpu":
            options.add_session_config_entry("session.disable_cpu_ep_fallback", "1")
        model = str(path)
        if self.kind == "cuda" and self.precision == "fp16":
            model = str(self._fp16_copy(path))
        session = self.ort.InferenceSession(
            model, options, providers=[(self.provider, self.provider_options(path))])
        if session.get_providers()[0] != self.provider:
            raise ValueError(f"onnxruntime did not load {self.provider} "
                             f"(got {session.get_providers()})")
        return session

    def provider_options(self, path: Path) -> Dict[str, str]:
        """Return the provider's options for the model at ``path``: its GPU, TensorRT's cache."""
        if self.kind == "cpu":
            return {}
        options = {"device_id": str(self.index)}
        if self.kind == "tensorrt":
            # Engines go in a folder of the model's own, which discard_compiled can clear.
            options.update(trt_fp16_enable=str(self.precision == "fp16"),
                           trt_engine_cache_enable="True",
                           trt_engine_cache_path=str(self._engine_folder(path)),
                           trt_engine_cache_prefix=self.precision)
        return options

    @staticmethod
    def _engine_folder(path: Path) -> Path:
        return path.with_name(f"{path.stem}.tensorrt")

    @staticmethod
    def _fp16_path(path: Path) -> Path:
        return path.with_name(f"{path.stem}.fp16.onnx")

    def discard_compiled(self, path: Path) -> None:
        """Delete what was built from ``path``, which would keep a damaged model's faults.

        That is the CUDA fp16 copy and TensorRT's engines, kept in a folder beside the model.
        """
        self._fp16_path(path).unlink(missing_ok=True)
        shutil.rmtree(self._engine_folder(path), ignore_errors=True)

    @classmethod
    def _fp16_copy(cls, path: Path) -> Path:
        """Convert the fp32 export to fp16 once, written like an export (own name, flushed)."""
        target = cls._fp16_path(path)
        if not target.is_file():
            import onnx
            from onnxruntime.transformers.float16 import convert_float_to_float16

            converted = convert_float_to_float16(onnx.load(str(path)), keep_io_types=True)
            partial = partial_path(target)
            onnx.save(converted, str(partial))
            publish((partial, target))
        return target

    def infer(self, session, feeds):
        """Run one session."""
        return session.run(list(OUTPUTS), feeds)


_OV_HINTS = {"fp32": "f32", "bf16": "bf16", "fp16": "f16"}


class OpenVinoBackend(ExportedBackend):
    """OpenVINO on ``CPU``, ``GPU[.N]`` or ``NPU``; precision through INFERENCE_PRECISION_HINT.

    Under bf16/fp16 the exported graph's ``fp32_anchor`` output keeps the feature warp's
    positions and gathers in fp32 (see ``model.export_ops.keep_fp32``): OpenVINO has no
    per-node precision override, but keeps a graph's tail in fp32. Compiled models are
    cached in ``CACHE_DIR``, so a restart skips compilation.
    """

    def __init__(self, model, cache: Path, device: str, precision: str, threads: int):
        import openvino

        super().__init__(model, cache)
        self.core = openvino.Core()
        self.device = device or "CPU"
        family = self.device.split(".")[0]
        available = self.core.available_devices
        if self.device not in available and family not in {d.split(".")[0] for d in available}:
            raise ValueError(f"OpenVINO device {self.device!r} is not available on this machine "
                             f"(available: {', '.join(available)})")
        hint = _OV_HINTS.get(precision)
        capabilities = openvino_capabilities(self.device)
        if hint is None or OPENVINO_CAPABILITY[precision] not in capabilities:
            raise ValueError(f"OpenVINO {self.device} cannot run {precision} (its capabilities: "
                             f"{', '.join(capabilities)})")
        self.precision = precision
        self.config = {"INFERENCE_PRECISION_HINT": hint, "PERFORMANCE_HINT": "LATENCY",
                       # One folder per precision: OpenVINO's blob key ignores the hint, and
                       # a blob compiled for one precision misbehaves when loaded for another.
                       "CACHE_DIR": str(cache / "openvino" / precision)}
        if family == "CPU":
            self.config["INFERENCE_NUM_THREADS"] = threads

    def describe(self) -> str:
        """Device string reported in results."""
        return f"openvino:{self.device}"

    def compile(self, path: Path):
        """Compile (or load from CACHE_DIR) the ONNX model; return an infer request."""
        return self.core.compile_model(str(path), self.device, self.config).create_infer_request()

    def discard_compiled(self, path: Path) -> None:
        """Delete this precision's compiled blobs (CACHE_DIR), in case one is what failed."""
        shutil.rmtree(self.config["CACHE_DIR"], ignore_errors=True)

    def infer(self, request, feeds):
        """Run one request; outputs are copied out of OpenVINO's buffers."""
        request.infer(feeds)
        return [request.get_output_tensor(i).data.copy() for i in range(len(OUTPUTS))]
