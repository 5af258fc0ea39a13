"""The node's two synchronizer paths, message_filters and our fallback, pair identically.

Both are driven through the adapters stereo_node uses (wave_stereo_ros.ros.stereo_inputs), on
the same seeded streams of messages: sets in order with lone, duplicate, late, early and
jittered messages mixed in. The message_filters cases need the real package (a ROS install,
or ../shared/ros-src/install.sh in the tests' setup).
"""

import random
from types import SimpleNamespace

import pytest
from builtin_interfaces.msg import Time

from wave_stereo_ros.ros import stereo_inputs

MS = 1_000_000
HAS_MESSAGE_FILTERS = stereo_inputs.message_filters is not None
IMPLEMENTATIONS = [
    pytest.param(stereo_inputs._OwnSync, id='fallback'),
    pytest.param(stereo_inputs._MessageFiltersSync, id='message_filters',
                 marks=pytest.mark.skipif(not HAS_MESSAGE_FILTERS,
                                          reason='message_filters is not installed')),
]


def message(label, stamp_ns):
    sec, nanosec = divmod(stamp_ns, 10**9)
    header = SimpleNamespace(stamp=Time(sec=sec, nanosec=nanosec))
    return SimpleNamespace(label=label, header=header)


def run(sync_class, stream, queue_size, slop):
    sets = []
    sync = sync_class(lambda *msgs: sets.append(tuple(m.label for m in msgs)), queue_size, slop)
    for index, msg in stream:
        sync.add(index, msg, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    return sets


def mixed_stream(seed, jitter_ms):
    """Make sets 50 ms apart, jittered per input, with a disturbance after most of them."""
    rng = random.Random(seed)
    stream = []
    for frame in range(300):
        base = 10**12 + frame * 50 * MS
        for index in rng.sample(range(4), 4):  # arrival order varies
            stamp = base + rng.randint(-jitter_ms, jitter_ms) * MS
            stream.append((index, message(f'{frame}:{index}', stamp)))
        disturbance = rng.randrange(6)
        index = rng.randrange(4)
        if disturbance == 0:  # a lone message
            stream.append((index, message(f'lone{frame}', base + 25 * MS)))
        elif disturbance == 1:  # a duplicate stamp, replacing the queued one
            stream.append((index, message(f'dup{frame}', base)))
        elif disturbance == 2:  # a message from the past
            stream.append((index, message(f'late{frame}', base - 5000 * MS)))
        elif disturbance == 3:  # a message slightly ahead
            stream.append((index, message(f'early{frame}', base + 410 * MS)))
    return stream


@pytest.mark.skipif(not HAS_MESSAGE_FILTERS, reason='message_filters is not installed')
@pytest.mark.parametrize('slop, jitter_ms', [(None, 0), (0.01, 0), (0.01, 3), (0.004, 3)])
@pytest.mark.parametrize('seed', [0, 1, 2])
def test_both_implementations_emit_the_same_sets(seed, slop, jitter_ms):
    stream = mixed_stream(seed, jitter_ms)
    ours = run(stereo_inputs._OwnSync, stream, 5, slop)
    theirs = run(stereo_inputs._MessageFiltersSync, stream, 5, slop)
    assert len(ours) >= 90  # a jitter close to the slop leaves many frames unpaired
    assert ours == theirs


@pytest.mark.parametrize('sync_class', IMPLEMENTATIONS)
@pytest.mark.parametrize('slop', [None, 0.01])
def test_unjittered_sets_all_pair_despite_lone_duplicate_and_past_messages(sync_class, slop):
    stream = mixed_stream(7, 0)
    sets = run(sync_class, stream, 10, slop)
    assert sets == [tuple(f'{frame}:{index}' for index in range(4)) for frame in range(300)]


@pytest.mark.parametrize('sync_class', IMPLEMENTATIONS)
def test_future_stamped_burst_stalls_an_ungated_synchronizer(sync_class):
    """Why the node gates stamps: with the smallest stamp evicted, the present cannot pair."""
    stream = [(0, message(f'future{i}', 10**12 + 15_000 * MS + i * MS)) for i in range(5)]
    for frame in range(20):
        stamp = 10**12 + frame * 50 * MS
        stream += [(index, message(f'{frame}:{index}', stamp)) for index in range(4)]
    assert run(sync_class, stream, 5, None) == []
