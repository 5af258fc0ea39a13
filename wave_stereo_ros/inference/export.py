"""ONNX export of WAVE-Stereo at one size and setting (the command is tools/export.py).

An export fixes what a runtime needs fixed: the network size (static shapes, H and W
multiples of 32), the iterations (the loop is unrolled), the PGCP period and the upsampling
mode. Beside ``MODEL.onnx`` it writes ``MODEL.json``: the weights' sha256, every setting,
the opset, the torch/onnx versions, the input/output layout, the model file's size and
sha256 and, from the command, the agreement with torch (:func:`compare_with_torch`).
The engine's onnxruntime/openvino backends export on demand into a cache keyed by those
settings and the weights (:func:`cached_export`), which trusts a cached file only while
it matches that hash.
"""

import fcntl
import hashlib
import json
import logging
import os
import warnings
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path
from typing import Dict, NamedTuple, Optional, Tuple

import numpy as np
import torch
from torch import nn

from ..model.config import validate_iterations, validate_runtime
from ..model.export_ops import fp32_anchors
from ..settings import DEFAULTS
from .confidence import confidence_mass
from .preprocess import normalize_and_pad

OPSET = 17
INPUTS = ("left", "right")
OUTPUTS = ("disparity", "confidence_mass")
ANCHOR = "fp32_anchor"
"""Third output: a scalar that keeps precision-sensitive parts fp32 (see keep_fp32)."""
FORMAT = "wave_stereo_ros.onnx/1"

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NetworkSettings:
    """What one run of the network is fixed to; every backend takes them per call.

    An export is specialised for one such value, which is (with the weights) its cache key.
    """

    height: int
    width: int
    iterations: int = DEFAULTS["iterations"]
    pgcp_every: int = DEFAULTS["pgcp_every"]
    upsample_mode: str = DEFAULTS["upsample_mode"]
    preprocess: bool = True
    opset: int = OPSET

    def __post_init__(self):
        """Reject settings no export can have, before any tracing starts."""
        for side in (self.height, self.width):
            if isinstance(side, bool) or not isinstance(side, int) or side < 32 or side % 32:
                raise ValueError(f"network size must be multiples of 32 (>= 32), got "
                                 f"{self.height}x{self.width}")
        validate_iterations(self.iterations)
        validate_runtime(self.pgcp_every, self.upsample_mode, 1.0)
        if self.opset < 17:
            raise ValueError(f"opset must be >= 17, got {self.opset}")

    def name(self) -> str:
        """File stem that spells out every setting, e.g. ``384x640_it8_pgcp3_cg_u8_op17``."""
        mode = "cg" if self.upsample_mode == "consistency_guided" else "std"
        inputs = "u8" if self.preprocess else "f32"
        return (f"{self.height}x{self.width}_it{self.iterations}_pgcp{self.pgcp_every}_{mode}_"
                f"{inputs}_op{self.opset}")


class DeployedStereo(nn.Module):
    """The network with its run-time settings fixed, as an export sees it.

    Inputs ``left``/``right``: with ``preprocess``, uint8 1×H×W×3 RGB (numpy's layout;
    /255 and ImageNet normalisation happen in the graph), otherwise the normalised
    1×3×H×W floats of :func:`normalize_and_pad`. Outputs: ``disparity`` 1×1×H×W (px) and
    ``confidence_mass`` 1×1×H/4×W/4 (:func:`confidence_mass`; the engine resizes it).
    """

    def __init__(self, model: nn.Module, settings: NetworkSettings):
        super().__init__()
        self.model = model
        self.settings = settings

    def forward(self, left: torch.Tensor, right: torch.Tensor):
        """Run the fixed-setting network on one pair."""
        if self.settings.preprocess:
            left = normalize_and_pad(left.permute(0, 3, 1, 2), (0, 0))
            right = normalize_and_pad(right.permute(0, 3, 1, 2), (0, 0))
        with fp32_anchors() as anchors:
            pred = self.model(left, right, iterations=self.settings.iterations,
                              pgcp_every=self.settings.pgcp_every,
                              upsample_mode=self.settings.upsample_mode)
        anchor = sum(x.float().mean() for x in anchors)
        return pred.disparity, confidence_mass(pred.prob, pred.coarse_disparity), anchor


def example_inputs(settings: NetworkSettings, left: Optional[np.ndarray] = None,
                   right: Optional[np.ndarray] = None):
    """Torch inputs of the export's layout from uint8 H×W×3 images (zeros when not given)."""
    shape = (settings.height, settings.width, 3)
    pair = [np.zeros(shape, np.uint8) if image is None else image for image in (left, right)]
    tensors = [torch.from_numpy(np.ascontiguousarray(image))[None] for image in pair]
    if settings.preprocess:
        return tuple(tensors)
    return tuple(normalize_and_pad(t.permute(0, 3, 1, 2), (0, 0)) for t in tensors)


def state_sha256(model: nn.Module) -> str:
    """Hash of the network's parameters and buffers as they will be exported."""
    digest = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def file_sha256(path) -> str:
    """sha256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def export_onnx(model: nn.Module, path, settings: NetworkSettings, weights_sha256: str,
                **metadata) -> Dict:
    """Write ``path`` (static-shape ONNX, checked with onnx.checker) and its metadata JSON.

    Returns the metadata.

    ``model`` must be on the CPU in fp32 (the engine's, BatchNorm already folded).
    Extra keyword arguments are added to the metadata.
    """
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    traced = path.with_name(f".{path.stem}.traced.onnx")
    deployed = DeployedStereo(model.eval(), settings).eval()
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        # Tracing notes on shape checks and constants, and that the TorchScript exporter is
        # the legacy one: static shapes are the point here, and it needs no onnxscript.
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", module="torch.onnx")
        warnings.filterwarnings("ignore", message="You are using the legacy TorchScript")
        torch.onnx.export(deployed, example_inputs(settings), str(traced), dynamo=False,
                          opset_version=settings.opset, input_names=list(INPUTS),
                          output_names=[*OUTPUTS, ANCHOR], do_constant_folding=True)
    try:
        fold_shapes(traced, path)
    finally:
        traced.unlink(missing_ok=True)
    info = {
        "format": FORMAT, "weights_sha256": weights_sha256, **asdict(settings),
        "context_upsample_sigma": model.config.context_upsample_sigma,
        "config": model.config.to_dict(),
        "inputs": ("uint8 1xHxWx3 RGB" if settings.preprocess
                   else "float32 1x3xHxW, /255 and ImageNet-normalised"),
        "outputs": {"disparity": "float32 1x1xHxW px",
                    "confidence_mass": "float32 1x1xH/4xW/4, resize bilinearly",
                    ANCHOR: "float32 scalar, ignore (keeps the warp fp32 in OpenVINO)"},
        "torch_version": torch.__version__, "onnx_version": onnx.__version__,
        "model_bytes": path.stat().st_size, "model_sha256": file_sha256(path), **metadata,
    }
    metadata_path(path).write_text(json.dumps(info, indent=2) + "\n")
    return info


def fold_shapes(source: Path, target: Path) -> None:
    """Fold the trace's shape arithmetic into constants so every tensor has a static shape.

    The tracer records sizes as Shape/Gather chains; ONNX Runtime's basic (standard-ops
    only) optimisation folds them for the fixed input size. Then onnx infers and records
    every shape, and onnx.checker checks the result.
    """
    import onnx
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_BASIC
    options.optimized_model_filepath = str(target)
    onnxruntime.InferenceSession(str(source), options, providers=["CPUExecutionProvider"])
    folded = onnx.load(str(target))
    used = {node.domain for node in folded.graph.node}
    kept = [opset for opset in folded.opset_import if opset.domain in used]
    del folded.opset_import[:]
    folded.opset_import.extend(kept)
    folded = onnx.shape_inference.infer_shapes(folded, strict_mode=True, data_prop=True)
    onnx.checker.check_model(folded, full_check=True)
    onnx.save(folded, str(target))


def metadata_path(onnx_path) -> Path:
    """Where the metadata JSON of an exported model lies."""
    return Path(onnx_path).with_suffix(".json")


def cache_root() -> Path:
    """``$ROS_HOME/wave_stereo_ros`` when ROS_HOME is set, else the user's cache folder."""
    if os.environ.get("ROS_HOME"):
        return Path(os.environ["ROS_HOME"]) / "wave_stereo_ros"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "wave_stereo_ros"


class CachedExport(NamedTuple):
    """A model in the cache: its path, whether this call exported it, its file's sha256."""

    path: Path
    exported: bool
    sha256: str


def cached_export(model: nn.Module, settings: NetworkSettings, root: Optional[Path] = None,
                  weights_sha256: Optional[str] = None,
                  rejected: Optional[str] = None) -> CachedExport:
    """Return the ONNX model for these weights and settings, exported unless cached intact.

    A cached model counts only while its size and sha256 match its metadata. One that does
    not (cut short, overwritten, or from a cache older than that check), or whose sha256 is
    ``rejected`` (a runtime could not load it), is logged, moved aside as
    ``NAME.onnx.damaged-TIME`` with its metadata, and exported again. An export is written
    under a temporary name, flushed to disk and renamed, the model before its metadata. A
    lock file per model makes a second process wait for the first one's export and reuse it.
    """
    digest = weights_sha256 or state_sha256(model)
    path = (root or cache_root()) / "onnx" / digest[:16] / f"{settings.name()}.onnx"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        sha256, problem = _verify(path)
        if sha256 and sha256 == rejected:
            problem = "was rejected by the runtime"
        elif sha256:
            return CachedExport(path, False, sha256)
        if problem:
            log.warning("cached model %s %s: moved aside (name + %s), exporting it again",
                        path, problem, _move_aside(path))
        partial = partial_path(path)
        info = export_onnx(model, partial, settings, digest, weights_sha256_of="state_dict")
        publish((partial, path), (metadata_path(partial), metadata_path(path)))
    return CachedExport(path, True, info["model_sha256"])


def _verify(path: Path) -> Tuple[Optional[str], str]:
    """Return (the model's sha256, "") if it matches its metadata, else (None, why not)."""
    meta = metadata_path(path)
    if not path.exists() and not meta.exists():
        return None, ""
    try:
        info = json.loads(meta.read_text())
        expected = (info["model_bytes"], info["model_sha256"])
    except FileNotFoundError:
        return None, "has no metadata"
    except (OSError, ValueError, KeyError, TypeError) as error:
        return None, f"has unusable metadata ({type(error).__name__}: {error})"
    if not path.is_file():
        return None, "is missing beside its metadata"
    size = path.stat().st_size
    if size != expected[0]:
        return None, f"has {size} bytes, its metadata says {expected[0]}"
    sha256 = file_sha256(path)
    if sha256 != expected[1]:
        return None, "does not match the sha256 in its metadata"
    return sha256, ""


def _move_aside(path: Path) -> str:
    """Rename the model and its metadata to ``*.damaged-TIME``; return that suffix.

    Only the latest damaged pair is kept to look at: a cache that breaks again and again
    (a failing disk, a runtime that rejects every export) must not fill the disk with copies.
    """
    suffix = f".damaged-{datetime.now():%Y%m%dT%H%M%S.%f}"
    for source in (path, metadata_path(path)):
        for older in source.parent.glob(f"{source.name}.damaged-*"):
            older.unlink(missing_ok=True)
        if source.exists():
            source.replace(source.with_name(source.name + suffix))
    return suffix


def partial_path(path: Path) -> Path:
    """Where this process writes ``path`` before :func:`publish` (hidden, one per process)."""
    return path.with_name(f".{path.stem}.{os.getpid()}{path.suffix}")


def publish(*moves: Tuple[Path, Path]) -> None:
    """Rename each written file over its target, flushed, then flush the folder.

    A reader of the cache then sees the old file or the whole new one, also after a power loss.
    """
    for source, target in moves:
        fsync_path(source)
        source.replace(target)
    fsync_path(moves[-1][1].parent)


def fsync_path(path: Path) -> None:
    """Flush a file's (or a folder's) data to disk, so a rename after it survives a power loss."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def compare_with_torch(model: nn.Module, onnx_path, settings: NetworkSettings, left, right):
    """Run the ONNX model with ONNX Runtime (CPU) and torch on one pair; return |Δ| stats."""
    import onnxruntime

    inputs = example_inputs(settings, left, right)
    with torch.inference_mode():
        expected = [t.numpy() for t in DeployedStereo(model.eval(), settings)(*inputs)[:2]]
    session = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = session.run(list(OUTPUTS), {n: t.numpy() for n, t in zip(INPUTS, inputs)})
    report = {}
    for name, ours, reference in zip(OUTPUTS, got, expected):
        diff = np.abs(ours.astype(np.float64) - reference)
        report[name] = {"max_abs": float(diff.max()), "mean_abs": float(diff.mean()),
                        "within_0.01": float((diff <= 0.01).mean())}
    return report
