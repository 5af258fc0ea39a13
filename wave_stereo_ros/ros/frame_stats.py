"""Rolling per-frame statistics that feed /diagnostics."""

import threading
import time
from collections import Counter, deque
from typing import Dict, Optional

import numpy as np


class FrameStats:
    """Output rate, latency percentiles, skips and rejections by kind, and the last error."""

    def __init__(self, window: int = 100, clock=time.monotonic):
        """Keep the last `window` frames; `clock` returns seconds (injectable for tests)."""
        self._clock = clock
        self._finished_at = deque(maxlen=window)
        self._latency_ms = deque(maxlen=window)
        self._lock = threading.Lock()
        self.processed = 0
        self.skipped = 0
        self.rejected = 0
        self._by_kind: Counter = Counter()
        self.last_error = ''
        self.last_error_at: Optional[float] = None

    def record_frame(self, latency_ms: float) -> None:
        """Count one published frame and how long it took from arrival to publication."""
        with self._lock:
            self.processed += 1
            self._finished_at.append(self._clock())
            self._latency_ms.append(latency_ms)

    def record_skip(self, kind: str, reason: str) -> None:
        """Count one stereo set that was skipped, remembering why."""
        with self._lock:
            self.skipped += 1
            self._note_problem(kind, reason)

    def record_rejection(self, kind: str, reason: str) -> None:
        """Count one input message refused before synchronization, remembering why."""
        with self._lock:
            self.rejected += 1
            self._note_problem(kind, reason)

    def _note_problem(self, kind: str, reason: str) -> None:
        self._by_kind[kind] += 1
        self.last_error = reason
        self.last_error_at = self._clock()

    def problems_by_kind(self) -> Dict[str, int]:
        """Skipped sets plus rejected messages, per kind of reason."""
        with self._lock:
            return dict(self._by_kind)

    def seconds_since_error(self) -> Optional[float]:
        """Age of the last error, or None if there never was one."""
        with self._lock:
            return None if self.last_error_at is None else self._clock() - self.last_error_at

    def rate_hz(self) -> float:
        """Return published frames per second over the window (0 until two are out)."""
        with self._lock:
            if len(self._finished_at) < 2:
                return 0.0
            span = self._finished_at[-1] - self._finished_at[0]
            return (len(self._finished_at) - 1) / span if span > 0 else 0.0

    def latency_percentiles_ms(self) -> Dict[str, float]:
        """p50, p90 and p99 arrival-to-publication latency over the window (empty if none)."""
        with self._lock:
            if not self._latency_ms:
                return {}
            values = np.percentile(np.asarray(self._latency_ms), [50, 90, 99])
        return {f'p{p}': float(v) for p, v in zip((50, 90, 99), values)}
