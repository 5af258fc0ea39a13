"""StampSynchronizer: message_filters' exact/approximate semantics plus loss counting."""

import threading
from types import SimpleNamespace

import pytest

from wave_stereo_ros.pipeline.errors import InputError
from wave_stereo_ros.pipeline.sync import StampGate, StampSynchronizer, stamp_nanoseconds

MS = 1_000_000


def message(label, stamp_ns):
    stamp = SimpleNamespace(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    return SimpleNamespace(label=label, header=SimpleNamespace(stamp=stamp))


class Recorder:
    def __init__(self):
        self.sets = []

    def __call__(self, *messages):
        self.sets.append(tuple(m.label for m in messages))


def test_stamp_nanoseconds_combines_sec_and_nanosec():
    assert stamp_nanoseconds(message('a', 3_000_000_007)) == 3_000_000_007


def test_exact_emits_only_identical_stamps_in_input_order():
    out = Recorder()
    sync = StampSynchronizer(3, out, queue_size=5)
    sync.add(2, message('c1', 10 * MS))
    sync.add(0, message('a1', 10 * MS))
    sync.add(1, message('b-off', 10 * MS + 1))
    assert out.sets == []
    sync.add(1, message('b1', 10 * MS))
    assert out.sets == [('a1', 'b1', 'c1')]
    assert sync.sets_emitted == 1
    assert sync.pending() == (0, 1, 0)
    assert sync.discarded == (0, 0, 0)


def test_exact_never_matching_stream_emits_nothing_and_counts_every_message():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=3)
    for i in range(10):
        sync.add(0, message(f'a{i}', i * 100 * MS))
        sync.add(1, message(f'b{i}', i * 100 * MS + MS))
    assert out.sets == []
    assert sync.discarded == (7, 7)
    assert sync.pending() == (3, 3)
    assert sync.unpaired() == (10, 10)


def test_queue_overflow_discards_oldest_which_then_cannot_pair():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=2)
    for i in range(3):
        sync.add(0, message(f'a{i}', i * MS))
    assert sync.discarded == (1, 0)
    sync.add(1, message('b0', 0))
    assert out.sets == []
    sync.add(1, message('b1', MS))
    assert out.sets == [('a1', 'b1')]


def test_an_arrival_older_than_a_full_queue_is_discarded_at_once():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=1)
    sync.add(1, message('b5', 5 * MS))
    sync.add(1, message('b1', MS))
    sync.add(0, message('a1', MS))
    assert out.sets == []
    assert sync.discarded == (0, 1)


def test_duplicate_stamp_on_one_input_replaces_and_counts():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=5)
    sync.add(0, message('old', MS))
    sync.add(0, message('new', MS))
    sync.add(1, message('b', MS))
    assert out.sets == [('new', 'b')]
    assert sync.discarded == (1, 0)
    assert sync.unpaired() == (1, 0)


def test_explicit_stamp_overrides_header():
    out = Recorder()
    sync = StampSynchronizer(2, out)
    sync.add(0, message('a', 1), stamp_ns=42)
    sync.add(1, message('b', 2), stamp_ns=42)
    assert out.sets == [('a', 'b')]


def test_approximate_pairs_within_slop_and_prefers_the_closest():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=10, slop=0.010)
    sync.add(1, message('b_far', 100 * MS - 8 * MS))
    sync.add(1, message('b_near', 100 * MS + 2 * MS))
    sync.add(0, message('a', 100 * MS))
    assert out.sets == [('a', 'b_near')]
    assert sync.pending() == (0, 1)


def test_approximate_spread_must_be_strictly_below_slop():
    out = Recorder()
    sync = StampSynchronizer(2, out, slop=0.010)
    sync.add(0, message('a', 0))
    sync.add(1, message('b_at_slop', 10 * MS))
    assert out.sets == []
    sync.add(1, message('b_inside', 10 * MS - 1))
    assert out.sets == [('a', 'b_inside')]


def test_approximate_needs_the_whole_set_within_slop_not_just_pairs():
    # b and c are each within 6 ms of a, but 12 ms apart: no valid set with slop 10 ms.
    out = Recorder()
    sync = StampSynchronizer(3, out, slop=0.010)
    sync.add(1, message('b', 94 * MS))
    sync.add(2, message('c', 106 * MS))
    sync.add(0, message('a', 100 * MS))
    assert out.sets == []
    sync.add(2, message('c2', 99 * MS))
    assert out.sets == [('a', 'b', 'c2')]
    assert sync.pending() == (0, 0, 1)


def test_approximate_falls_back_to_a_farther_candidate_when_the_closest_breaks_the_set():
    # For a at 100: b's closest is 104, but with c at 93 only b at 97 keeps the spread < 10.
    out = Recorder()
    sync = StampSynchronizer(3, out, slop=0.010)
    sync.add(1, message('b104', 104 * MS))
    sync.add(1, message('b97', 97 * MS))
    sync.add(2, message('c93', 93 * MS))
    assert out.sets == []
    sync.add(0, message('a', 100 * MS))
    assert out.sets == [('a', 'b97', 'c93')]


def test_approximate_stream_with_jitter_pairs_everything():
    out = Recorder()
    sync = StampSynchronizer(4, out, queue_size=5, slop=0.006)
    for frame in range(20):
        base = frame * 50 * MS
        for index, jitter in enumerate((0, 3 * MS, -2 * MS, 1 * MS)):
            sync.add(index, message(f'{index}:{frame}', base + jitter))
    assert len(out.sets) == 20
    assert out.sets[7] == ('0:7', '1:7', '2:7', '3:7')
    assert sync.unpaired() == (0, 0, 0, 0)


def test_concurrent_adds_lose_nothing():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=1000)

    def feed(index):
        for i in range(500):
            sync.add(index, message(f'{index}:{i}', i * MS))

    threads = [threading.Thread(target=feed, args=(index,)) for index in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(out.sets) == 500
    assert sync.unpaired() == (0, 0)


@pytest.mark.parametrize('kwargs, text', [
    ({'input_count': 1}, 'input_count'),
    ({'queue_size': 0}, 'queue_size'),
    ({'slop': 0.0}, 'slop'),
    ({'slop': -1.0}, 'slop'),
])
def test_bad_configuration_is_refused_with_the_reason(kwargs, text):
    arguments = {'input_count': 2, 'callback': Recorder(), **kwargs}
    with pytest.raises(ValueError, match=text):
        StampSynchronizer(**arguments)


def test_bad_input_index_is_refused():
    sync = StampSynchronizer(2, Recorder())
    with pytest.raises(IndexError, match='input index 2'):
        sync.add(2, message('x', 0))


# The stamp gate in front of both synchronizers ---------------------------------------------

SEC = 1_000_000_000
NOW = 1_700_000_000 * SEC


def stamped(sec, nanosec):
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec)))


@pytest.mark.parametrize('sec, nanosec, text', [
    (-1, 0, 'header.stamp.sec is -1; ROS stamps cannot be negative'),
    (5, 1_000_000_000, 'header.stamp.nanosec is 1000000000, not below 1e9'),
])
def test_gate_refuses_stamps_ros_time_cannot_hold(sec, nanosec, text):
    gate = StampGate(1.0)
    with pytest.raises(InputError, match=text) as refused:
        gate.admit(stamped(sec, nanosec), 'left/image_rect', NOW)
    assert refused.value.kind == 'stamp'
    assert str(refused.value).startswith('left/image_rect: ')


def test_gate_refuses_stamps_beyond_the_tolerance_ahead_of_now_and_admits_the_rest():
    gate = StampGate(1.0)
    ahead = NOW + 15 * SEC
    with pytest.raises(InputError, match=r'stamp is 15\.000 s ahead .* 1 s tolerated'):
        gate.admit(stamped(ahead // SEC, 0), 'right/camera_info', NOW)
    assert gate.admit(stamped(NOW // SEC + 1, 0), 'x', NOW) == NOW + SEC  # at the limit
    assert gate.admit(stamped(3, 7), 'x', NOW) == 3 * SEC + 7  # the past is always fine
    assert gate.admit(stamped(ahead // SEC, 0), 'x', 0) == ahead  # no clock yet: validity only
    with pytest.raises(ValueError, match='future_tolerance_s must be > 0'):
        StampGate(0.0)


def test_gate_asks_for_a_reset_once_when_the_clock_goes_back_behind_what_it_admitted():
    gate = StampGate(1.0)
    gate.admit(stamped(NOW // SEC, 0), 'x', NOW)
    assert not gate.must_reset(NOW)
    assert not gate.must_reset(NOW - SEC)  # exactly the tolerance behind: still fine
    assert gate.must_reset(NOW - 60 * SEC)  # a bag looped, a simulation restarted
    assert not gate.must_reset(NOW - 60 * SEC)  # it forgot what it had admitted
    gate.admit(stamped(NOW // SEC, 0), 'x', 0)  # admitted before /clock arrived
    assert gate.must_reset(NOW - 10 * SEC)
    assert not gate.must_reset(0)


def test_reset_empties_the_queues_and_counts_them_as_discarded():
    out = Recorder()
    sync = StampSynchronizer(2, out, queue_size=5)
    for i in range(3):
        sync.add(0, message(f'a{i}', i * MS))
    sync.add(1, message('b9', 9 * MS))
    assert sync.reset() == 4
    assert sync.pending() == (0, 0) and sync.discarded == (3, 1)
    sync.add(0, message('a0', 0))
    sync.add(1, message('b0', 0))
    assert out.sets == [('a0', 'b0')]
