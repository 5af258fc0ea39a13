"""Group messages from N inputs by header stamp, as message_filters does, and count losses.

The node uses this when `message_filters` is not importable, and `replay_bag` always uses it
so that offline runs pair messages exactly as a live node would. The semantics follow the
Python `message_filters` synchronizers of ROS 2 Jazzy:

- every input has its own queue of at most `queue_size` messages keyed by stamp; when a queue
  overflows, its oldest message is discarded; a second message with a stamp already queued on
  the same input replaces the first;
- exact mode (`slop=None`) emits a set when all inputs hold a message with the same stamp;
- approximate mode (`slop` seconds > 0) looks, for every new message, for one message per
  other input whose stamp lies within `slop` of it, trying the closest stamps first, and emits
  the first combination whose stamp spread is strictly below `slop`.

Messages used in a set leave their queues; older ones stay until they are pushed out. Unlike
message_filters, this class reports what it lost: `discarded` counts, per input, messages that
left a queue without being paired, and `pending()` counts what still waits, so that at the end
of a stream `unpaired()` = discarded + pending is every message that never reached a set.

Eviction policy, and why a stamp gate stands in front. Evicting the smallest stamp (as
message_filters does, and so this class too) lets a burst of unpaired messages stamped in
the future fill a queue; from then on every present-time arrival is the smallest and is
evicted at once, so nothing pairs until the clock passes the burst. Both synchronizers are
therefore fed through a :class:`StampGate`, which refuses stamps that are invalid (negative
`sec`, `nanosec` ≥ 1e9) or more than a tolerance ahead of the clock ("now" is the node's ROS
clock, which is the bag's clock under `use_sim_time`, or a bag's log time offline), and which
tells its owner to reset the synchronizer when messages already queued have become that far
ahead because the clock went back (a looping bag, a restarted simulation). A stall then lasts
at most the tolerance.
"""

import threading
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from .errors import STAMP, InputError

NANOSECONDS_PER_SECOND = 1_000_000_000


def stamp_nanoseconds(msg: Any) -> int:
    """Return `msg.header.stamp` as integer nanoseconds (rclpy and rosbags messages alike)."""
    stamp = msg.header.stamp
    return int(stamp.sec) * NANOSECONDS_PER_SECOND + int(stamp.nanosec)


def checked_stamp_nanoseconds(msg: Any, name: str) -> int:
    """Return the stamp in nanoseconds, refusing what ROS time cannot represent.

    rclpy.time.Time rejects a negative `sec` with ValueError (inside message_filters, while
    it holds its lock), and `nanosec` ≥ 1e9 is not a normalised stamp. `name` labels the input.
    """
    stamp = msg.header.stamp
    if int(stamp.sec) < 0:
        raise InputError(f'{name}: header.stamp.sec is {stamp.sec}; ROS stamps cannot be '
                         'negative (fix the driver\'s clock or stamping)', STAMP)
    if int(stamp.nanosec) >= NANOSECONDS_PER_SECOND:
        raise InputError(f'{name}: header.stamp.nanosec is {stamp.nanosec}, not below 1e9; '
                         'carry whole seconds into sec', STAMP)
    return stamp_nanoseconds(msg)


class StampGate:
    """Admit messages to a synchronizer only when their stamps cannot stall it.

    A stamp more than `future_tolerance_s` ahead of "now" is refused. When the clock reads
    zero (`use_sim_time` before the first /clock message) there is no "now" yet and stamps are
    only checked for validity; `must_reset` then catches anything queued meanwhile.
    """

    def __init__(self, future_tolerance_s: float):
        """Refuse stamps more than `future_tolerance_s` (> 0) seconds ahead of the clock."""
        if not future_tolerance_s > 0:
            raise ValueError(f'future_tolerance_s must be > 0, got {future_tolerance_s}')
        self._tolerance_ns = int(round(future_tolerance_s * NANOSECONDS_PER_SECOND))
        self._newest_admitted: Optional[int] = None

    def admit(self, msg: Any, name: str, now_ns: int) -> int:
        """Return the message's stamp (ns) if it may be queued; raise InputError otherwise."""
        stamp = checked_stamp_nanoseconds(msg, name)
        if now_ns > 0 and stamp > now_ns + self._tolerance_ns:
            raise InputError(
                f'{name}: stamp is {(stamp - now_ns) / NANOSECONDS_PER_SECOND:.3f} s ahead of '
                f'this node\'s clock, more than the {self._tolerance_ns / 1e9:g} s tolerated '
                '(future_stamp_tolerance); synchronize the camera\'s clock with this '
                'machine (chrony/PTP), or under use_sim_time publish /clock', STAMP)
        if self._newest_admitted is None or stamp > self._newest_admitted:
            self._newest_admitted = stamp
        return stamp

    def must_reset(self, now_ns: int) -> bool:
        """Tell whether something admitted earlier is now too far ahead (the clock went back).

        The caller then resets its synchronizer; the gate forgets what it admitted.
        """
        if (now_ns > 0 and self._newest_admitted is not None
                and self._newest_admitted > now_ns + self._tolerance_ns):
            self._newest_admitted = None
            return True
        return False


class StampSynchronizer:
    """Emit one callback per complete set of N time-matched messages.

    `callback(*messages)` receives one message per input, in input order. It runs while the
    synchronizer's lock is held (as in message_filters), so it should only hand the set on.
    """

    def __init__(
        self,
        input_count: int,
        callback: Callable[..., None],
        queue_size: int = 10,
        slop: Optional[float] = None,
    ):
        """Create a synchronizer for `input_count` inputs; `slop=None` means exact stamps.

        Raises ValueError for fewer than two inputs, a queue_size below 1 or a slop that is
        not a positive number of seconds.
        """
        if input_count < 2:
            raise ValueError(f"input_count must be at least 2 to synchronize, got {input_count}")
        if queue_size < 1:
            raise ValueError(f"queue_size must be at least 1, got {queue_size}")
        if slop is not None and not slop > 0.0:
            raise ValueError(
                f"slop must be > 0 seconds for approximate sync (use slop=None for exact "
                f"stamps), got {slop}"
            )
        self._callback = callback
        self._queue_size = queue_size
        self._slop_ns = None if slop is None else int(round(slop * NANOSECONDS_PER_SECOND))
        self._queues: List[Dict[int, Any]] = [{} for _ in range(input_count)]
        self._discarded = [0] * input_count
        self._sets_emitted = 0
        self._lock = threading.Lock()

    @property
    def sets_emitted(self) -> int:
        """How many complete sets reached the callback."""
        return self._sets_emitted

    @property
    def discarded(self) -> Tuple[int, ...]:
        """Per input, messages that left their queue without ever being part of a set."""
        with self._lock:
            return tuple(self._discarded)

    def pending(self) -> Tuple[int, ...]:
        """Per input, messages still queued and waiting for partners."""
        with self._lock:
            return tuple(len(queue) for queue in self._queues)

    def unpaired(self) -> Tuple[int, ...]:
        """Per input, every message not (yet) in a set: discarded plus pending."""
        with self._lock:
            return tuple(d + len(q) for d, q in zip(self._discarded, self._queues))

    def reset(self) -> int:
        """Empty every queue, counting the messages as discarded; return how many there were."""
        with self._lock:
            cleared = 0
            for index, queue in enumerate(self._queues):
                self._discarded[index] += len(queue)
                cleared += len(queue)
                queue.clear()
            return cleared

    def add(self, index: int, msg: Any, stamp_ns: Optional[int] = None) -> None:
        """Queue `msg` on input `index` and emit a set if it completes one.

        The stamp defaults to the message's `header.stamp`; pass `stamp_ns` for messages
        whose time comes from elsewhere (for example a bag's receive time).
        """
        if not 0 <= index < len(self._queues):
            raise IndexError(f"input index {index} is outside 0..{len(self._queues) - 1}")
        stamp = stamp_nanoseconds(msg) if stamp_ns is None else int(stamp_ns)
        with self._lock:
            queue = self._queues[index]
            if stamp in queue:
                self._discarded[index] += 1
            queue[stamp] = msg
            while len(queue) > self._queue_size:
                del queue[min(queue)]
                self._discarded[index] += 1
            if stamp not in queue:
                return
            if self._slop_ns is None:
                chosen = self._exact_match(stamp)
            else:
                chosen = self._approximate_match(index, stamp)
            if chosen is None:
                return
            messages = [q.pop(s) for q, s in zip(self._queues, chosen)]
            self._sets_emitted += 1
            self._callback(*messages)

    def _exact_match(self, stamp: int) -> Optional[Sequence[int]]:
        """Return the stamps of a set at exactly `stamp`, if every input holds one."""
        if all(stamp in queue for queue in self._queues):
            return [stamp] * len(self._queues)
        return None

    def _approximate_match(self, index: int, stamp: int) -> Optional[Sequence[int]]:
        """Return the first closest-first combination around `stamp` with spread < slop."""
        candidates = []
        for other, queue in enumerate(self._queues):
            if other == index:
                candidates.append([stamp])
                continue
            near = sorted((s for s in queue if abs(s - stamp) < self._slop_ns),
                          key=lambda s: abs(s - stamp))
            if not near:
                return None
            candidates.append(near)
        return self._first_within_slop(candidates, [])

    def _first_within_slop(self, candidates: List[List[int]], prefix: List[int]):
        """Walk the combinations in closest-first order, pruning spreads already too wide."""
        if len(prefix) == len(candidates):
            return list(prefix)
        for stamp in candidates[len(prefix)]:
            chosen = prefix + [stamp]
            if max(chosen) - min(chosen) < self._slop_ns:
                found = self._first_within_slop(candidates, chosen)
                if found is not None:
                    return found
        return None
