"""The engine's answer for one stereo pair, shared by the node, replay and evaluation."""

from dataclasses import dataclass, field
from typing import Dict, Tuple

import numpy as np


@dataclass
class StereoResult:
    """Disparity and confidence at the input resolution, plus how they were computed.

    `disparity` is H×W float32 in pixels of the input image (d = xL − xR); pixels the
    engine marks invalid are NaN. `confidence` is H×W float32 in [0, 1].
    """

    disparity: np.ndarray
    confidence: np.ndarray
    network_size: Tuple[int, int]
    scale: float
    iterations: int
    pgcp_injections: int
    device: str
    precision: str
    timings_ms: Dict[str, float] = field(default_factory=dict)
