"""Numpy stereo pair in, disparity out: backend, precision, padding and resolution scaling."""

import logging
import time
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from ..model import (
    CheckpointError,
    WaveStereo,
    WaveStereoConfig,
    fill_deterministic,
    model_from_checkpoint,
    pgcp_schedule,
)
from ..model.config import validate_iterations, validate_runtime
from ..model.precision import resize_fp32
from ..settings import (
    BACKENDS,
    DEFAULTS,
    RUNTIME_ENGINE_SETTINGS,
    WEIGHT_NAMES,
    check,
    choice_problem,
)
from .backends import OnnxRuntimeBackend, OpenVinoBackend, TorchBackend
from .capabilities import this_machine
from .confidence import confidence_map
from .device import resolve_device, resolve_precision
from .errors import WeightsError
from .export import NetworkSettings, cache_root
from .fusion import fold_batchnorm
from .preprocess import crop_padding, padding_for, resize_pair, validate_pair
from .result import StereoResult
from .runtime_choice import AUTO, choose_runtime
from .scale_upsampling import guided_upsample

log = logging.getLogger(__name__)

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "default.pth"
BUNDLED_WEIGHTS = {name: f"{name}.pth" for name in WEIGHT_NAMES}
"""Names that ``weights`` accepts for the files in ``WEIGHTS_DIR`` (empty = default)."""
WEIGHTS_HELP = (
    "download the authors' released zeroshot.pth (https://github.com/yamanoko-do/WAVE-Stereo) "
    "and pass its path as weights=..., or train weights with wave_stereo_ros.training, "
    f"which writes {DEFAULT_WEIGHTS}")


def _setting(name: str, doc: str) -> property:
    """Make a read-only view of one run-time setting (changed only by ``configure``)."""
    return property(lambda self: self._settings[name], doc=doc)


class StereoEngine:
    """Runs WAVE-Stereo on rectified image pairs.

    Pre-processing is the release's: RGB/255, ImageNet normalisation, padding to multiples
    of 32 at the top and right by edge replication, and cropping back.

    Network resolution: the pair is downscaled (INTER_AREA) by
    s = ``network_scale`` × min(1, 192/``max_disparity``); the exact factor is
    ``network_width / input_width``, reported as ``result.scale``. The disparity comes back
    to the input size ×1/s, bilinearly or (``scale_upsampling="guided"``) by a guided
    filter steered by the full-resolution left image, which keeps depth edges on image
    edges; confidence is resized bilinearly. ``network_scale`` < 1 trades detail for
    roughly s² of the compute; ``max_disparity`` > 192 needs it, because the network sees
    0..192 px at its input resolution. Disparities above ``max_disparity`` (and negative
    ones) are marked invalid: **NaN** with confidence 0.

    Backends (see :mod:`.backends`): ``torch`` (on ``device``), ``onnxruntime`` or
    ``openvino`` (on ``backend_device``; pre/post-processing on the CPU), all returning the
    same :class:`StereoResult`. Defaults of every setting: :mod:`wave_stereo_ros.settings`.

    Weights: a checkpoint path, or a bundled file by name (:data:`BUNDLED_WEIGHTS`:
    ``"default"``, also ``None``/``""``, and ``"compact"``, the CPU-sized variant). Only
    when no file is found for an empty ``weights`` and ``allow_random_weights=True`` does
    it run on seeded random weights (logged as a warning).

    Confidence: see :func:`.confidence.confidence_mass` (cost-volume mass near the answer).
    ``result.timings_ms`` has ``preprocess``, ``network``, ``postprocess``, ``total``.
    Settings are read-only properties; ``configure`` changes the run-time ones.
    """

    def __init__(self, weights: str = DEFAULTS["weights"], device: str = DEFAULTS["device"],
                 precision: str = DEFAULTS["precision"],
                 iterations: int = DEFAULTS["iterations"],
                 max_disparity: float = DEFAULTS["max_disparity"],
                 pgcp_every: int = DEFAULTS["pgcp_every"],
                 upsample_mode: str = DEFAULTS["upsample_mode"],
                 network_scale: float = DEFAULTS["network_scale"],
                 scale_upsampling: str = DEFAULTS["scale_upsampling"],
                 backend: str = DEFAULTS["backend"],
                 backend_device: str = DEFAULTS["backend_device"],
                 allow_random_weights: bool = False, model: Optional[torch.nn.Module] = None,
                 cache_dir: Optional[str] = None):
        """Load ``weights`` (see the class notes), or use ``model`` as given (see from_model).

        ``cache_dir`` holds exported models (default :func:`.export.cache_root`).
        """
        if model is not None and weights:
            raise ValueError("pass either weights (a file) or model (a built network), not both")
        self.runtime_choice = ""
        if AUTO in (backend, precision):
            choice = choose_runtime(this_machine(), backend, precision, device, backend_device)
            backend, precision, self.runtime_choice = (choice.backend, choice.precision,
                                                       choice.reason)
            log.info("%s", choice.reason)
        problem = choice_problem("backend", BACKENDS, backend)  # auto is resolved by now
        if problem:
            raise ValueError(problem)
        if backend == "torch" and backend_device:
            raise ValueError(f"backend_device {backend_device!r} is for the onnxruntime and "
                             f"openvino backends; the torch backend runs on device=...")
        if backend == "torch":
            torch_device = resolve_device(device)
            autocast_dtype = resolve_precision(precision, torch_device)
        elif device in ("auto", "cpu"):
            torch_device = torch.device("cpu")
        else:
            raise ValueError(f"backend {backend} pre/post-processes on the CPU and runs on "
                             f"backend_device; leave device at 'auto' or 'cpu', not {device!r}")
        if model is None:
            model, _ = load_network(weights, allow_random_weights)
        self._model = model.to(torch_device).eval()
        self._device = torch_device
        self._precision = precision
        self._backend_name = backend
        cache = Path(cache_dir) if cache_dir else cache_root()
        threads = torch.get_num_threads()
        if backend == "torch":
            self._backend = TorchBackend(self._model, torch_device, autocast_dtype)
        elif backend == "onnxruntime":
            self._backend = OnnxRuntimeBackend(self._model, cache, backend_device, precision,
                                               threads)
        else:
            self._backend = OpenVinoBackend(self._model, cache, backend_device, precision,
                                            threads)
        self._backend_device = backend_device
        self.network_range = float(model.config.max_disp)
        self._settings = {name: DEFAULTS[name] for name in RUNTIME_ENGINE_SETTINGS}
        self.configure(iterations=iterations, max_disparity=max_disparity,
                       pgcp_every=pgcp_every, upsample_mode=upsample_mode,
                       network_scale=network_scale, scale_upsampling=scale_upsampling)

    @classmethod
    def from_model(cls, model: torch.nn.Module, device: str = DEFAULTS["device"],
                   precision: str = DEFAULTS["precision"], **settings) -> "StereoEngine":
        """Wrap an already built network (e.g. one being trained) without reading files.

        The model is used as is (moved to ``device`` and put in eval mode, not copied), so
        the engine sees later weight updates; engines built from a file fold BatchNorm.
        Exporting backends export the weights as they are when a setting is first used.
        """
        return cls(device=device, precision=precision, model=model, **settings)

    @property
    def device(self) -> str:
        """Where the network runs, e.g. ``"cpu"``, ``"cuda:0"`` or ``"openvino:CPU"``."""
        return self._backend.describe()

    @property
    def precision(self) -> str:
        """``"fp32"``, ``"fp16"`` or ``"bf16"``."""
        return self._precision

    @property
    def backend(self) -> str:
        """``"torch"``, ``"onnxruntime"`` or ``"openvino"``."""
        return self._backend_name

    @property
    def backend_device(self) -> str:
        """The onnxruntime/openvino device as given (empty: the backend's CPU default)."""
        return self._backend_device

    iterations = _setting("iterations", "GRU refinement iterations per frame.")
    max_disparity = _setting("max_disparity", "Largest valid disparity in input pixels.")
    pgcp_every = _setting("pgcp_every", "PGCP period K (0 = off).")
    upsample_mode = _setting("upsample_mode", "The network's final context upsampling.")
    network_scale = _setting("network_scale", "Factor applied to the pair before the network.")
    scale_upsampling = _setting("scale_upsampling", "How a scaled-down disparity returns.")

    def configure(self, iterations: Optional[int] = None,
                  max_disparity: Optional[float] = None, pgcp_every: Optional[int] = None,
                  upsample_mode: Optional[str] = None, network_scale: Optional[float] = None,
                  scale_upsampling: Optional[str] = None) -> None:
        """Change run-time settings between frames (no rebuild); ``None`` keeps a setting.

        All values are checked before any is applied, so a ValueError changes nothing; the
        limits and choices are the settings' (:mod:`wave_stereo_ros.settings`), as the node's
        parameters and the tools' flags have them.
        Exporting backends export once per new network size/setting, then reuse it.
        """
        given = dict(iterations=iterations, max_disparity=max_disparity, pgcp_every=pgcp_every,
                     upsample_mode=upsample_mode, network_scale=network_scale,
                     scale_upsampling=scale_upsampling)
        new = {k: self._settings[k] if v is None else v for k, v in given.items()}
        validate_iterations(new["iterations"])
        validate_runtime(new["pgcp_every"], new["upsample_mode"],
                         self._model.config.context_upsample_sigma)
        for name in ("max_disparity", "network_scale", "scale_upsampling"):
            check(name, new[name])
        for name in ("iterations", "pgcp_every"):
            new[name] = int(new[name])
        for name in ("max_disparity", "network_scale"):
            new[name] = float(new[name])
        self._settings = new

    def network_size(self, height: int, width: int, settings: Optional[dict] = None):
        """(h, w) the network runs at for an input of ``height``×``width`` (before padding)."""
        settings = self._settings if settings is None else settings
        s = settings["network_scale"] * min(1.0, self.network_range / settings["max_disparity"])
        if s == 1.0:
            return height, width
        return max(1, round(height * s)), max(1, round(width * s))

    def infer(self, left: np.ndarray, right: np.ndarray, color_order: str = "rgb"
              ) -> StereoResult:
        """Disparity (px, NaN = invalid) and confidence for one rectified pair at its size."""
        start = time.perf_counter()
        settings = self._settings  # one frame, one set of settings, whatever configure does
        left, right = validate_pair(left, right, color_order)
        height, width = left.shape[:2]
        net_h, net_w = self.network_size(height, width, settings)
        scale = net_w / width
        small_left, small_right = resize_pair(left, right, (net_h, net_w))
        pad = padding_for((net_h, net_w))
        exported = NetworkSettings(net_h + pad[0], net_w + pad[1], settings["iterations"],
                                  settings["pgcp_every"], settings["upsample_mode"])
        padded = [np.pad(image, ((pad[0], 0), (0, pad[1]), (0, 0)), mode="edge")[None]
                  for image in (small_left, small_right)]
        with torch.inference_mode():
            t_net = time.perf_counter()
            disparity, mass = self._backend.run(*padded, exported)
            t_post = time.perf_counter()
            disparity = crop_padding(disparity, pad)
            confidence = crop_padding(confidence_map(mass, (exported.height, exported.width)),
                                      pad)
            if scale != 1.0:
                confidence = resize_fp32(confidence, (height, width))
                if settings["scale_upsampling"] == "guided":
                    disparity = guided_upsample(disparity, small_left, left) / scale
                else:
                    disparity = resize_fp32(disparity, (height, width)) / scale
            invalid = ~((disparity >= 0) & (disparity <= settings["max_disparity"]))
            disparity = disparity.masked_fill(invalid, float("nan"))
            confidence = confidence.masked_fill(invalid, 0.0)
            disparity = disparity[0, 0].cpu().numpy()
            confidence = confidence[0, 0].cpu().numpy()
        end = time.perf_counter()
        return StereoResult(
            disparity=disparity, confidence=confidence, network_size=(net_h, net_w),
            scale=scale, iterations=settings["iterations"],
            pgcp_injections=len(pgcp_schedule(settings["iterations"], settings["pgcp_every"])),
            device=self.device, precision=self.precision,
            timings_ms={"preprocess": 1e3 * (t_net - start), "network": 1e3 * (t_post - t_net),
                        "postprocess": 1e3 * (end - t_post), "total": 1e3 * (end - start)})


def weights_path(weights) -> Path:
    """Resolve ``weights``: empty or ``default``, ``compact`` (bundled files), else a path.

    A file that happens to be called ``compact`` in the working folder is ``./compact``.
    """
    if not weights or weights == "default":
        return DEFAULT_WEIGHTS
    if weights in BUNDLED_WEIGHTS:
        return WEIGHTS_DIR / BUNDLED_WEIGHTS[weights]
    return Path(weights)


def load_network(weights, allow_random_weights: bool):
    """Return (inference-ready network with BatchNorm folded, weights path or None if random)."""
    path = weights_path(weights)
    if not path.is_file():
        if weights or not allow_random_weights:
            raise WeightsError(f"no weights file at {path}: {WEIGHTS_HELP}")
        log.warning("no weights at %s: running with seeded random weights "
                    "(allow_random_weights=True); the disparity is meaningless", path)
        return fold_batchnorm(fill_deterministic(WaveStereo(WaveStereoConfig()))), None
    try:
        model, _ = model_from_checkpoint(path)
    except CheckpointError as exc:
        raise WeightsError(f"{exc}. To fix: {WEIGHTS_HELP}") from None
    log.info("loaded weights from %s", path)
    return fold_batchnorm(model), path
