"""Inference engine: numpy images in, disparity and confidence out (see :class:`StereoEngine`)."""

from .engine import DEFAULT_WEIGHTS, StereoEngine
from .errors import WeightsError
from .result import StereoResult

__all__ = ["DEFAULT_WEIGHTS", "StereoEngine", "StereoResult", "WeightsError"]
