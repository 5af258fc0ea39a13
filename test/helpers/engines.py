"""Deterministic stand-ins for StereoEngine: the offline tools' and the node's.

- ``ErrorPatternEngine`` answers the synthetic datasets' ground truth (``helpers.datasets``)
  plus a known error per row class: +0.5, −1.5, +2.5, −3.25 px and a hole (NaN), cycling over
  rows, whatever the pair; ``calls`` counts its inferences.
- ``StubEngine`` (built by ``StubFactory`` the way stereo_node builds StereoEngine) matches
  the pair with a winner-take-all search, exact on ``helpers.stereo_messages.synthetic_pair``,
  and has switches for delay, blocking and failure.
"""

import threading
import time

import cv2
import numpy as np

from helpers.datasets import ground_truth
from wave_stereo_ros.inference.result import StereoResult

ROW_ERRORS = (0.5, -1.5, 2.5, -3.25, np.nan)


class ErrorPatternEngine:
    """Deterministic stand-in for StereoEngine: ground truth plus the row-class errors."""

    device = "stub"
    precision = "fp32"

    def __init__(self):
        self.calls = 0

    def configure(self, **settings):
        pass

    def infer(self, left, right, color_order="rgb"):
        assert color_order == "rgb" and left.dtype == np.uint8 and left.shape == right.shape
        self.calls += 1
        height, width = left.shape[:2]
        prediction = np.nan_to_num(ground_truth(height, width), nan=61.0)
        prediction += np.array(ROW_ERRORS, np.float32)[np.arange(height) % 5][:, None]
        return StereoResult(disparity=prediction.astype(np.float32),
                            confidence=np.full((height, width), 0.5, np.float32),
                            network_size=(height, width), scale=1.0, iterations=8,
                            pgcp_injections=2, device=self.device, precision=self.precision,
                            timings_ms={"total": 1.0})


def winner_take_all(left, right, max_disparity):
    """Integer disparity by 5x1 SAD matching; NaN where no shift matches exactly."""
    gray_left = left.astype(np.float32).mean(axis=2)
    gray_right = right.astype(np.float32).mean(axis=2)
    height, width = gray_left.shape
    costs = np.full((max_disparity + 1, height, width), np.inf, dtype=np.float32)
    for d in range(min(max_disparity, width - 1) + 1):
        difference = np.abs(gray_left[:, d:] - gray_right[:, :width - d])
        costs[d, :, d:] = cv2.boxFilter(difference, -1, (5, 1), borderType=cv2.BORDER_REPLICATE)
    best = costs.argmin(axis=0)
    best_cost = costs.min(axis=0)
    disparity = np.where(best_cost < 0.5, best.astype(np.float32), np.float32(np.nan))
    confidence = np.where(np.isfinite(best_cost), np.exp(-best_cost / 8.0), 0.0)
    return disparity, confidence.astype(np.float32)


class StubEngine:
    """Deterministic StereoEngine stand-in with switches for delay and failure."""

    def __init__(self, weights, device, precision, backend, backend_device, **settings):
        self.device = 'stub' if device == 'auto' else device
        self.precision = 'fp32' if precision == 'auto' else precision  # as a CPU without bf16
        self.backend = 'stub' if backend == 'auto' else backend
        self.settings = settings  # the run-time ones: iterations, max_disparity, ...
        self.delay_s = 0.0
        self.gate = threading.Event()  # cleared: infer waits until the test sets it
        self.gate.set()
        self.inferring = False
        self.error = None
        self.confidence = None  # a test-chosen confidence map replaces the computed one
        self.crop_result = False  # misbehave: return results one row short
        self.frames = 0
        self.sizes = []  # (height, width) of every pair it was given, warm-ups too

    def configure(self, **settings):
        if settings.get('upsample_mode', 'standard') not in ('standard', 'consistency_guided'):
            raise ValueError(f"unknown upsample_mode {settings['upsample_mode']!r}")
        self.settings.update(settings)

    def infer(self, left, right, color_order='rgb'):
        assert color_order == 'rgb' and left.dtype == np.uint8 and left.shape[2] == 3
        self.sizes.append(left.shape[:2])
        if self.error is not None:
            raise self.error
        self.inferring = True
        self.gate.wait()
        time.sleep(self.delay_s)
        self.inferring = False
        started = time.perf_counter()
        disparity, confidence = winner_take_all(left, right, self.settings['max_disparity'])
        if self.confidence is not None:
            confidence = self.confidence
        if self.crop_result:
            disparity, confidence = disparity[1:], confidence[1:]
        self.frames += 1
        iterations, every = self.settings['iterations'], self.settings['pgcp_every']
        return StereoResult(
            disparity=disparity, confidence=confidence, network_size=left.shape[:2], scale=1.0,
            iterations=iterations,
            pgcp_injections=0 if every == 0 else len(range(0, iterations, every)),
            device=self.device, precision=self.precision,
            timings_ms={'total': (time.perf_counter() - started) * 1e3 + self.delay_s * 1e3})


class StubFactory:
    """Builds StubEngines like StereoEngine's constructor; refuses the device 'tpu'.

    A build waits while `gate` is cleared (`waiting` says so), to test builds in progress.
    """

    def __init__(self):
        self.engines = []
        self.gate = threading.Event()
        self.gate.set()
        self.waiting = False

    def __call__(self, **arguments):
        self.waiting = True
        self.gate.wait()
        self.waiting = False
        if arguments['device'] == 'tpu':
            raise ValueError("device 'tpu' is not supported; use 'auto', 'cpu' or 'cuda[:N]'")
        self.engines.append(StubEngine(**arguments))
        return self.engines[-1]

    @property
    def current(self):
        return self.engines[-1]
