"""Numpy stereo pair in, disparity out: device, precision, padding and disparity-range scaling."""

import logging
import numbers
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
from ..model.config import validate_runtime
from ..model.precision import resize_fp32
from .confidence import cost_volume_confidence
from .device import resolve_device, resolve_precision
from .errors import WeightsError
from .fusion import fold_batchnorm
from .preprocess import crop_padding, padding_for, resize_pair, to_network_input, validate_pair
from .result import StereoResult

log = logging.getLogger(__name__)

DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "default.pth"
WEIGHTS_HELP = (
    "download the authors' released zeroshot.pth (https://github.com/yamanoko-do/WAVE-Stereo) "
    "and pass its path as weights=..., or train weights with wave_stereo_ros.training, "
    f"which writes {DEFAULT_WEIGHTS}")


class StereoEngine:
    """Runs WAVE-Stereo on rectified image pairs.

    Pre-processing is the release's: RGB/255, ImageNet normalisation, padding to multiples
    of 32 at the top and right by edge replication, and cropping back.

    ``max_disparity``: the network sees 0..192 px of disparity at its input resolution.
    Above 192 the images are downscaled by s = 192/max_disparity (INTER_AREA; the exact
    factor is ``network_width / input_width``, reported as ``result.scale``) and the
    disparity is resized back bilinearly and multiplied by 1/s. That covers the range at
    roughly s² of the compute, but with 1/s coarser disparity steps and detail. At or
    below 192 the network runs natively and disparities above ``max_disparity`` are
    marked invalid: **NaN** with confidence 0 (as are negative ones).

    Weights: a checkpoint path, or ``None``/``""`` for the bundled
    ``wave_stereo_ros/weights/default.pth``. Only when no file is found and
    ``allow_random_weights=True`` does it run on seeded random weights (logged as a warning).

    Confidence: see :func:`cost_volume_confidence` (cost-volume mass near the answer).
    ``result.timings_ms`` has ``preprocess``, ``network``, ``postprocess``, ``total``.
    """

    def __init__(self, weights: Optional[str] = None, device: str = "auto",
                 precision: str = "fp32", iterations: int = 8, max_disparity: float = 192,
                 pgcp_every: int = 3, upsample_mode: str = "consistency_guided",
                 allow_random_weights: bool = False, model: Optional[torch.nn.Module] = None):
        """Load ``weights`` (see the class notes), or use ``model`` as given (see from_model)."""
        if model is not None and weights:
            raise ValueError("pass either weights (a file) or model (a built network), not both")
        torch_device = resolve_device(device)
        autocast_dtype = resolve_precision(precision, torch_device)
        if model is None:
            model = _build_model(weights, allow_random_weights)
        self._model = model.to(torch_device).eval()
        self._device = torch_device
        self._precision = precision
        self._autocast_dtype = autocast_dtype
        self.network_range = float(model.config.max_disp)
        self.configure(iterations=iterations, max_disparity=max_disparity,
                       pgcp_every=pgcp_every, upsample_mode=upsample_mode)

    @classmethod
    def from_model(cls, model: torch.nn.Module, device: str = "auto", precision: str = "fp32",
                   **settings) -> "StereoEngine":
        """Wrap an already built network (e.g. one being trained) without reading files.

        The model is used as is (moved to ``device`` and put in eval mode, not copied), so
        the engine sees later weight updates; engines built from a file fold BatchNorm.
        """
        return cls(device=device, precision=precision, model=model, **settings)

    @property
    def device(self) -> str:
        """Where the network runs, e.g. ``"cpu"`` or ``"cuda:0"``."""
        return str(self._device)

    @property
    def precision(self) -> str:
        """``"fp32"``, ``"fp16"`` or ``"bf16"``."""
        return self._precision

    def configure(self, iterations: Optional[int] = None,
                  max_disparity: Optional[float] = None, pgcp_every: Optional[int] = None,
                  upsample_mode: Optional[str] = None) -> None:
        """Change settings between frames (no rebuild); ``None`` keeps a setting.

        All values are checked before any is applied, so a ValueError changes nothing.
        """
        iterations = self.iterations if iterations is None else iterations
        max_disparity = self.max_disparity if max_disparity is None else max_disparity
        pgcp_every = self.pgcp_every if pgcp_every is None else pgcp_every
        upsample_mode = self.upsample_mode if upsample_mode is None else upsample_mode
        if (isinstance(iterations, bool) or not isinstance(iterations, numbers.Integral)
                or iterations < 1):
            raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
        if (isinstance(max_disparity, bool) or not isinstance(max_disparity, numbers.Real)
                or not np.isfinite(max_disparity) or max_disparity <= 0):
            raise ValueError(f"max_disparity must be a positive number of pixels, "
                             f"got {max_disparity!r}")
        validate_runtime(pgcp_every, upsample_mode, self._model.config.context_upsample_sigma)
        self.iterations = int(iterations)
        self.max_disparity = float(max_disparity)
        self.pgcp_every = int(pgcp_every)
        self.upsample_mode = upsample_mode
        self._model.config.tf_refine_every = self.pgcp_every
        self._model.config.context_upsample_mode = upsample_mode

    def network_size(self, height: int, width: int):
        """(h, w) the network runs at for an input of ``height``×``width`` (before padding)."""
        if self.max_disparity <= self.network_range:
            return height, width
        s = self.network_range / self.max_disparity
        return max(1, round(height * s)), max(1, round(width * s))

    def infer(self, left: np.ndarray, right: np.ndarray, color_order: str = "rgb"
              ) -> StereoResult:
        """Disparity (px, NaN = invalid) and confidence for one rectified pair at its size."""
        start = time.perf_counter()
        left, right = validate_pair(left, right, color_order)
        height, width = left.shape[:2]
        net_h, net_w = self.network_size(height, width)
        scale = net_w / width
        left, right = resize_pair(left, right, (net_h, net_w))
        pad = padding_for((net_h, net_w))
        with torch.inference_mode():
            x_left = to_network_input(left, self._device, pad)
            x_right = to_network_input(right, self._device, pad)
            self._sync()
            t_net = time.perf_counter()
            with torch.autocast(self._device.type, dtype=self._autocast_dtype,
                                enabled=self._precision != "fp32"):
                pred = self._model(x_left, x_right, iterations=self.iterations)
            self._sync()
            t_post = time.perf_counter()
            disparity = crop_padding(pred.disparity.float(), pad)
            confidence = crop_padding(cost_volume_confidence(
                pred.prob.float(), pred.coarse_disparity, x_left.shape[-2:]), pad)
            if scale != 1.0:
                disparity = resize_fp32(disparity, (height, width)) / scale
                confidence = resize_fp32(confidence, (height, width))
            invalid = ~((disparity >= 0) & (disparity <= self.max_disparity))
            disparity = disparity.masked_fill(invalid, float("nan"))
            confidence = confidence.masked_fill(invalid, 0.0)
            disparity = disparity[0, 0].cpu().numpy()
            confidence = confidence[0, 0].cpu().numpy()
        end = time.perf_counter()
        return StereoResult(
            disparity=disparity, confidence=confidence, network_size=(net_h, net_w),
            scale=scale, iterations=self.iterations,
            pgcp_injections=len(pgcp_schedule(self.iterations, self.pgcp_every)),
            device=self.device, precision=self.precision,
            timings_ms={"preprocess": 1e3 * (t_net - start), "network": 1e3 * (t_post - t_net),
                        "postprocess": 1e3 * (end - t_post), "total": 1e3 * (end - start)})

    def _sync(self):
        if self._device.type == "cuda":
            torch.cuda.synchronize(self._device)


def _build_model(weights, allow_random_weights: bool) -> WaveStereo:
    path = Path(weights) if weights else DEFAULT_WEIGHTS
    if not path.is_file():
        if weights or not allow_random_weights:
            raise WeightsError(f"no weights file at {path}: {WEIGHTS_HELP}")
        log.warning("no weights at %s: running with seeded random weights "
                    "(allow_random_weights=True); the disparity is meaningless", path)
        return fold_batchnorm(fill_deterministic(WaveStereo(WaveStereoConfig())))
    try:
        model, _ = model_from_checkpoint(path)
    except CheckpointError as exc:
        raise WeightsError(f"{exc}. To fix: {WEIGHTS_HELP}") from None
    log.info("loaded weights from %s", path)
    return fold_batchnorm(model)
