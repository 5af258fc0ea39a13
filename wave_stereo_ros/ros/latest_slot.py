"""A one-item mailbox between the subscription callbacks and the inference worker.

Keeping only the newest stereo set bounds latency at any input rate: a set that was still
waiting when a newer one arrived is stale, so it is replaced and counted as dropped.
"""

import threading
from typing import Any, Optional


class LatestSlot:
    """Hold at most one item; `put` replaces a waiting item and counts it as dropped."""

    def __init__(self):
        """Start empty and open."""
        self._condition = threading.Condition()
        self._item: Optional[Any] = None
        self._has_item = False
        self._closed = False
        self._dropped = 0

    @property
    def dropped(self) -> int:
        """Items replaced before the worker took them."""
        with self._condition:
            return self._dropped

    def put(self, item: Any) -> None:
        """Offer the newest item without blocking; an older waiting item is dropped."""
        with self._condition:
            if self._has_item:
                self._dropped += 1
            self._item, self._has_item = item, True
            self._condition.notify()

    def take(self, timeout: Optional[float] = None) -> Optional[Any]:
        """Wait for an item and remove it; None after `timeout` seconds or once closed."""
        with self._condition:
            self._condition.wait_for(lambda: self._has_item or self._closed, timeout)
            if self._closed or not self._has_item:
                return None
            item, self._item, self._has_item = self._item, None, False
            return item

    def close(self) -> None:
        """Wake the worker for good; later takes return None."""
        with self._condition:
            self._closed = True
            self._condition.notify_all()
