"""Keep exceptions from leaving the node's callbacks.

An exception that escapes an rclpy callback ends `executor.spin()`, and so the node; one that
escapes inside message_filters' synchronizer leaves its lock held, and so stalls it. Every
callback the node owns is therefore wrapped: the error is counted per kind (callback and
exception type), the newest is kept for /diagnostics, its traceback is logged the first time
that kind occurs, and the callback returns a fallback value instead.
"""

import functools
import threading
import traceback
from collections import Counter
from typing import Any, Callable, Dict


class CallbackGuard:
    """Wraps callbacks; `total`, `by_kind()` and `last_error` say what went wrong."""

    def __init__(self, logger):
        """Log through `logger` (an rclpy logger, or anything with `.error(str)`)."""
        self._logger = logger
        self._lock = threading.Lock()
        self._counts: Counter = Counter()
        self.last_error = ''

    @property
    def total(self) -> int:
        """Exceptions caught so far, all kinds together."""
        with self._lock:
            return sum(self._counts.values())

    def by_kind(self) -> Dict[str, int]:
        """Exceptions caught per kind, e.g. {'diagnostics timer: KeyError': 2}."""
        with self._lock:
            return dict(self._counts)

    def wrap(self, name: str, callback: Callable[..., Any],
             fallback: Callable[[Exception], Any] = lambda error: None) -> Callable[..., Any]:
        """Return `callback` guarded; on an exception it returns `fallback(exception)`."""

        @functools.wraps(callback)
        def guarded(*args, **kwargs):
            try:
                return callback(*args, **kwargs)
            except Exception as error:  # noqa: BLE001 - the point is to catch everything
                self.record(name, error)
                return fallback(error)

        return guarded

    def record(self, name: str, error: Exception) -> None:
        """Count `error` raised in callback `name`; log the traceback on a kind's first time."""
        kind = f'{name}: {type(error).__name__}'
        with self._lock:
            first = kind not in self._counts
            self._counts[kind] += 1
            self.last_error = f'{kind}: {error}'
        if first:
            self._logger.error(
                f'unexpected error in {name}; the node keeps running, and further errors of '
                f'this kind are only counted (callback_errors on /diagnostics):\n'
                f'{traceback.format_exc()}')
