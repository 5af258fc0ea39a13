"""Input bags as dataset_to_bag writes them, and every message of a bag read back."""

from helpers.datasets import CX_LEFT, CX_RIGHT, texture
from helpers.images import shifted_pair
from wave_stereo_ros.offline import dataset_to_bag
from wave_stereo_ros.offline.dataset_to_bag import write_sample
from wave_stereo_ros.offline.datasets._common import finish_sample
from wave_stereo_ros.pipeline.bagio import BagWriter, open_reader, read_messages

START_NS = 1_700_000_000 * 10**9
PERIOD_NS = 100_000_000


def sample(index):
    """Synthetic dataset pair ``index`` as a Sample, the calibration of helpers.datasets."""
    return finish_sample(f"frame{index}", texture(2 * index), texture(2 * index + 1), None, None,
                         500.0, 0.12, CX_LEFT, CX_RIGHT, 12.5)


def write_input_bag(path, frames, storage="mcap", storage_extra=None, compressed=None):
    """Write ``frames`` pairs at 10 Hz as dataset_to_bag does; ``storage_extra(bag)`` adds more."""
    with BagWriter(path, storage) as bag:
        for index in range(frames):
            write_sample(bag, sample(index), START_NS + index * PERIOD_NS, compressed)
        if storage_extra:
            storage_extra(bag)
    return path


def read_bag(path):
    """Every message of a bag as {topic: [(log time, raw), ...]}, plus its connections."""
    reader = open_reader(path)
    messages = {}
    for connection, log_time, raw in read_messages(reader, reader.connections):
        messages.setdefault(connection.topic, []).append((log_time, bytes(raw)))
    connections = {c.topic: c for c in reader.connections}
    reader.close()
    return messages, connections


def write_shifted_pair_bag(path, frames, height=64, width=96):
    """Write ``frames`` shifted pairs with GT as dataset_to_bag does (cx offset 2 px, f 80 px)."""
    samples = [finish_sample(f"shifted{index}", *shifted_pair(index, height, width), None,
                             80.0, 0.1, width / 2, width / 2 - 2.0, height / 2)
               for index in range(frames)]
    assert dataset_to_bag.write_bag(samples, path) == frames
    return path
