"""replay_bag: every pair processed and written, counts reported, bags readable everywhere.

Read-back goes through rosbags and through ``rclpy.serialization.deserialize_message`` into
the real generated message classes; type hashes are checked against the ones rosidl wrote
into the installed ``share/<package>/msg/*.json`` files, which is what ``ros2 bag`` compares.
"""

import errno
import io
import json
import os
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers.bags import (
    PERIOD_NS,
    START_NS,
    read_bag,
    sample,
    write_input_bag,
    write_shifted_pair_bag,
)
from helpers.datasets import CX_LEFT, CX_RIGHT, HEIGHT, WIDTH, texture
from helpers.engines import ErrorPatternEngine
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String
from stereo_msgs.msg import DisparityImage

from wave_stereo_ros.msg import StereoInferenceInfo
from wave_stereo_ros.offline import evaluate, replay_bag
from wave_stereo_ros.offline.dataset_to_bag import camera_info
from wave_stereo_ros.offline.datasets._common import finish_sample
from wave_stereo_ros.offline.replay_bag import DEFAULT_OUTPUT, ReplayOptions, replay
from wave_stereo_ros.pipeline.bagio import (
    TRUNCATED_INPUT_STATUS,
    BagError,
    BagWriter,
    open_reader,
    read_messages,
    truncation,
)
from wave_stereo_ros.pipeline.image_codec import image_message
from wave_stereo_ros.pipeline.outputs import header
from wave_stereo_ros.pipeline.typestore import IMAGE, deserialize
from wave_stereo_ros.tools.fuzz_inputs import FuzzInputs

REPO = Path(__file__).resolve().parents[1]
OUTPUTS = {"/stereo/disparity": DisparityImage, "/stereo/depth": Image,
           "/stereo/depth/camera_info": CameraInfo, "/stereo/points2": PointCloud2,
           "/stereo/confidence": Image,
           "/stereo/stereo_node/inference_info": StereoInferenceInfo}
INPUTS = {"/stereo/left/image_rect": Image, "/stereo/right/image_rect": Image,
          "/stereo/left/camera_info": CameraInfo, "/stereo/right/camera_info": CameraInfo,
          "/stereo/gt/scene": String}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_every_pair_is_processed_and_written_with_the_input_stamps(tmp_path, storage):
    input_bag = write_input_bag(tmp_path / "in", 7, storage)
    engine = ErrorPatternEngine()
    summary = replay(input_bag, tmp_path / "out", engine, ReplayOptions(storage=storage))
    assert (summary.paired, summary.processed, engine.calls) == (7, 7, 7)
    assert not summary.skipped and not any(summary.unpaired.values())
    assert summary.messages_read == {topic: 7 for topic in list(INPUTS)[:4]}
    messages, connections = read_bag(tmp_path / "out")
    stamps = [START_NS + i * PERIOD_NS for i in range(7)]
    for topic in list(OUTPUTS) + list(INPUTS):
        assert [log_time for log_time, _ in messages[topic]] == stamps, topic
    for log_time, raw in messages["/stereo/disparity"]:
        message = deserialize(raw, "stereo_msgs/msg/DisparityImage")
        assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == log_time
        assert message.header.frame_id == "stereo_left_optical_frame"
    assert summary.output_counts["/stereo/disparity"] == 7
    report = summary.report(tmp_path / "out")
    assert "pairs: read 7, paired 7, processed 7, skipped 0" in report
    assert "latency per pair: p50" in report


def test_output_bag_reads_back_into_rclpy_classes_with_ros2_bag_metadata(tmp_path):
    input_bag = write_input_bag(tmp_path / "in", 2)
    replay(input_bag, tmp_path / "out", ErrorPatternEngine(),
           ReplayOptions(output=replace(DEFAULT_OUTPUT, color=True)))
    messages, connections = read_bag(tmp_path / "out")
    for topic, cls in {**OUTPUTS, **INPUTS, "/stereo/disparity/color": Image}.items():
        for _, raw in messages[topic]:
            message = deserialize_message(raw, cls)
            assert isinstance(message, cls)
    disparity = deserialize_message(messages["/stereo/disparity"][0][1], DisparityImage)
    assert (disparity.f, disparity.t) == pytest.approx((500.0, 0.12))
    assert disparity.image.encoding == "32FC1" and disparity.image.width == WIDTH
    values = np.frombuffer(bytes(disparity.image.data), np.float32).reshape(HEIGHT, WIDTH)
    engine_answer = ErrorPatternEngine().infer(texture(0), texture(1)).disparity
    shifted = engine_answer - (CX_LEFT - CX_RIGHT)  # d' = d − (cx_l − cx_r)
    valid = np.isfinite(engine_answer)
    np.testing.assert_allclose(values[valid], shifted[valid], rtol=1e-6)
    assert np.all(values[~valid] < disparity.min_disparity)
    cloud = deserialize_message(messages["/stereo/points2"][0][1], PointCloud2)
    assert (cloud.height, cloud.width) == (HEIGHT, WIDTH)
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"]
    depth = deserialize_message(messages["/stereo/depth"][0][1], Image)
    assert (depth.encoding, depth.header) == ("32FC1", disparity.header)
    metres = np.frombuffer(bytes(depth.data), np.float32).reshape(HEIGHT, WIDTH)
    z = np.frombuffer(bytes(cloud.data), np.float32).reshape(HEIGHT, WIDTH, 4)[..., 2]
    np.testing.assert_array_equal(np.isnan(metres), np.isnan(z))
    np.testing.assert_allclose(metres[valid], 500.0 * 0.12 / shifted[valid], rtol=1e-6)
    np.testing.assert_array_equal(metres[valid], z[valid])
    depth_info = deserialize_message(messages["/stereo/depth/camera_info"][0][1], CameraInfo)
    left_info = deserialize_message(messages["/stereo/left/camera_info"][0][1], CameraInfo)
    assert depth_info.header == depth.header
    assert (list(depth_info.p), list(depth_info.k), depth_info.width) == (
        list(left_info.p), list(left_info.k), left_info.width)
    info = deserialize_message(messages["/stereo/stereo_node/inference_info"][0][1],
                               StereoInferenceInfo)
    assert (info.device, info.precision, info.iterations, info.pgcp_injections) == (
        "stub", "fp32", 8, 2)

    metadata = yaml.safe_load((tmp_path / "out" / "metadata.yaml").read_text())
    info = metadata["rosbag2_bagfile_information"]
    assert info["version"] == 9
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    for topic, cls in {**OUTPUTS, **INPUTS}.items():
        json_file = rosidl_description(cls.__module__.split(".")[0], cls.__name__)
        expected = json.loads(json_file.read_text())["type_hashes"][0]["hash_string"]
        assert hashes[topic] == expected == connections[topic].digest, topic


def test_depth_in_millimetres_with_zero_for_invalid_and_beyond_the_limits(tmp_path):
    input_bag = write_input_bag(tmp_path / "in", 1)
    replay(input_bag, tmp_path / "out", ErrorPatternEngine(),
           ReplayOptions(output=replace(DEFAULT_OUTPUT, depth_encoding="16UC1",
                                        max_depth=0.895)))
    messages, _ = read_bag(tmp_path / "out")
    depth = deserialize_message(messages["/stereo/depth"][0][1], Image)
    assert depth.encoding == "16UC1" and depth.step == 2 * WIDTH
    millimetres = np.frombuffer(bytes(depth.data), np.uint16).reshape(HEIGHT, WIDTH)
    engine_answer = ErrorPatternEngine().infer(texture(0), texture(1)).disparity
    with np.errstate(invalid="ignore", divide="ignore"):
        metres = 500.0 * 0.12 / (engine_answer - (CX_LEFT - CX_RIGHT))
        kept = np.isfinite(metres) & (metres <= 0.895)
    assert 0 < kept.sum() < np.isfinite(metres).sum()  # the limit cuts some pixels
    np.testing.assert_array_equal(millimetres[~kept], 0)
    np.testing.assert_allclose(millimetres[kept], np.rint(metres[kept] * 1000), atol=1)


def rosidl_description(package, name):
    """Locate the type description rosidl generated for package/msg/name (ament index)."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package)) / "msg" / f"{name}.json"


def test_topics_of_types_unknown_to_us_are_copied_with_their_own_definition(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("uint32 count\nstring note", "my_pkg/msg/Blob"))
    source = write_input_bag(tmp_path / "plain", 1)
    with_custom = tmp_path / "in"
    reader = open_reader(source)
    writer = Writer(with_custom, version=9)
    writer.open()
    copies = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                          rihs01=c.digest) for c in reader.connections}
    blob = writer.add_connection("/robot/blob", "my_pkg/msg/Blob", typestore=store)
    for connection, log_time, raw in read_messages(reader, reader.connections):
        writer.write(copies[connection.id], log_time, raw)
    raw_blob = store.serialize_cdr(store.types["my_pkg/msg/Blob"](count=7, note="hi"),
                                   "my_pkg/msg/Blob")
    writer.write(blob, START_NS, raw_blob)
    writer.close()
    reader.close()

    summary = replay(with_custom, tmp_path / "out", ErrorPatternEngine(), ReplayOptions())
    assert summary.processed == 1
    messages, connections = read_bag(tmp_path / "out")
    assert messages["/robot/blob"] == [(START_NS, bytes(raw_blob))]
    assert connections["/robot/blob"].digest == store.hash_rihs01("my_pkg/msg/Blob")
    assert "uint32 count" in connections["/robot/blob"].msgdef.data


def test_unpaired_and_inconsistent_inputs_are_counted_with_reasons(tmp_path):
    def extras(bag):
        lonely = START_NS + 50 * PERIOD_NS  # a left image nobody pairs with
        bag.write("/stereo/left/image_rect", lonely,
                  image_message(header(lonely // 10**9, lonely % 10**9, "l"), texture(5), "rgb8"))
        bad = START_NS + 60 * PERIOD_NS  # a set whose camera_info has the wrong width
        sec, nsec = divmod(bad, 10**9)
        hl, hr = header(sec, nsec, "l"), header(sec, nsec, "r")
        wide = finish_sample("wide", texture(1, width=WIDTH + 2), texture(2, width=WIDTH + 2),
                             None, None, 500.0, 0.12, CX_LEFT, CX_RIGHT, 12.5)
        bag.write("/stereo/left/image_rect", bad, image_message(hl, texture(3), "rgb8"))
        bag.write("/stereo/right/image_rect", bad, image_message(hr, texture(4), "rgb8"))
        bag.write("/stereo/left/camera_info", bad, camera_info(hl, wide, right=False))
        bag.write("/stereo/right/camera_info", bad, camera_info(hr, wide, right=True))

    input_bag = write_input_bag(tmp_path / "in", 3, storage_extra=extras)
    summary = replay(input_bag, tmp_path / "out", ErrorPatternEngine(), ReplayOptions())
    assert (summary.paired, summary.processed) == (4, 3)
    assert summary.unpaired["/stereo/left/image_rect"] == 1
    assert sum(summary.unpaired.values()) == 1
    assert summary.skipped == {"image_size": 1}
    assert f"camera_info says {WIDTH + 2}x{HEIGHT}" in summary.examples["image_size"]
    report = summary.report(tmp_path / "out")
    assert "unpaired messages: /stereo/left/image_rect 1" in report
    assert "skipped 1 (image_size), e.g. image is" in report


def test_approximate_pairing_with_slop(tmp_path):
    def right_late(bag):
        for index in range(4):
            stamp = START_NS + 500 * PERIOD_NS + index * PERIOD_NS
            late = stamp + 3_000_000  # right image and info 3 ms after the left
            for topic, at, frame in (("left", stamp, "l"), ("right", late, "r")):
                h = header(at // 10**9, at % 10**9, frame)
                bag.write(f"/stereo/{topic}/image_rect", at,
                          image_message(h, texture(index), "rgb8"))
                bag.write(f"/stereo/{topic}/camera_info", at,
                          camera_info(h, sample(0), right=topic == "right"))

    input_bag = write_input_bag(tmp_path / "in", 0, storage_extra=right_late)
    exact = replay(input_bag, tmp_path / "exact", ErrorPatternEngine(), ReplayOptions())
    assert exact.paired == 0 and sum(exact.unpaired.values()) == 16
    approximate = replay(input_bag, tmp_path / "approx", ErrorPatternEngine(),
                         ReplayOptions(approximate=True, slop=0.01))
    assert (approximate.paired, approximate.processed) == (4, 4)
    assert not any(approximate.unpaired.values())
    messages, _ = read_bag(tmp_path / "approx")
    stamps = [deserialize(raw, "stereo_msgs/msg/DisparityImage").header.stamp.nanosec
              for _, raw in messages["/stereo/disparity"]]
    assert len(stamps) == 4 and all(s % PERIOD_NS == 0 for s in stamps)  # the left's stamp


def test_interrupt_mid_run_leaves_a_closed_readable_bag(tmp_path):
    class InterruptThird(ErrorPatternEngine):
        def infer(self, left, right, color_order="rgb"):
            if self.calls == 2:
                raise KeyboardInterrupt
            return super().infer(left, right, color_order)

    input_bag = write_input_bag(tmp_path / "in", 6)
    summary = replay(input_bag, tmp_path / "out", InterruptThird(), ReplayOptions())
    assert summary.interrupted and summary.processed == 2
    assert "interrupted; 2 pairs written" in summary.report(tmp_path / "out")
    messages, _ = read_bag(tmp_path / "out")
    assert len(messages["/stereo/disparity"]) == 2
    for _, raw in messages["/stereo/disparity"]:
        deserialize_message(raw, DisparityImage)


def test_a_corrupt_message_mid_run_is_counted_and_the_replay_goes_on(tmp_path, capsys,
                                                                    monkeypatch):
    def garbage(bag):
        stamp = START_NS + PERIOD_NS // 2  # between the first and second pair
        bag.write_raw("/stereo/left/image_rect", stamp, b"\x00\x01\x00\x00\x07")

    input_bag = write_input_bag(tmp_path / "in", 3, storage_extra=garbage)
    monkeypatch.setattr(replay_bag, "build_engine", lambda args: ErrorPatternEngine())
    assert replay_bag.main([str(input_bag), str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "processed 3, skipped 0; messages rejected 1" in out
    assert "rejected 1 (message), e.g. message on /stereo/left/image_rect does not decode" in out
    messages, _ = read_bag(tmp_path / "out")
    assert len(messages["/stereo/disparity"]) == 3


def test_a_bag_of_hostile_messages_is_replayed_to_the_end_with_every_valid_pair(tmp_path):
    """The fuzz stream the node is tested with, recorded: rejected and skipped, never fatal."""
    fuzz = FuzzInputs(seed=5, height=HEIGHT, width=WIDTH, clock_ns=lambda: START_NS)
    topics = list(INPUTS)[:4]
    valid, log_time = [], START_NS
    with BagWriter(tmp_path / "in", "mcap") as bag:
        for topic in topics:
            bag.add_topic(topic, "sensor_msgs/msg/" + INPUTS[topic].__name__)
        for _ in range(120):
            item = fuzz.item()
            log_time += PERIOD_NS
            for index, msg in item.messages:
                bag.write_raw(topics[index], log_time, serialize_message(msg))
            if item.answered:
                valid.append((item.stamp.sec, item.stamp.nanosec))
    summary = replay(tmp_path / "in", tmp_path / "out", ErrorPatternEngine(), ReplayOptions())
    assert summary.error is None and not summary.interrupted
    assert summary.processed == len(valid) == 30
    assert set(summary.rejected) == {"stamp"}
    assert {"encoding", "image_layout", "image_size", "calibration"} <= set(summary.skipped)
    messages, _ = read_bag(tmp_path / "out")
    written = [deserialize(raw, "stereo_msgs/msg/DisparityImage").header.stamp
               for _, raw in messages["/stereo/disparity"]]
    assert [(stamp.sec, stamp.nanosec) for stamp in written] == valid


CHILD = """
import sys, time
from helpers.engines import ErrorPatternEngine
from wave_stereo_ros.offline import replay_bag

class Slow(ErrorPatternEngine):
    def infer(self, left, right, color_order="rgb"):
        print("inferring", self.calls, flush=True)
        time.sleep(0.3)
        return super().infer(left, right, color_order)

replay_bag.build_engine = lambda args: Slow()
sys.exit(replay_bag.main(sys.argv[1:]))
"""


def test_ctrl_c_on_the_command_line_closes_the_bag_and_says_how_many(tmp_path, spawn):
    input_bag = write_input_bag(tmp_path / "in", 40)
    env = {"PYTHONPATH": os.pathsep.join([str(REPO / "test"), os.environ.get("PYTHONPATH", "")])}
    child = spawn([sys.executable, "-c", CHILD, str(input_bag), str(tmp_path / "out")],
                  env=env, cwd=REPO)
    deadline = time.monotonic() + 60
    while "inferring 3" not in child.output():
        assert time.monotonic() < deadline and child.process.poll() is None, child.output()
        time.sleep(0.05)
    os.killpg(child.process.pid, 2)  # SIGINT, as Ctrl-C sends it to the foreground group
    assert child.wait(30) == 130
    output = child.output()
    written = int(output.split("interrupted; ")[1].split(" pairs written")[0])
    assert 3 <= written < 40, output
    assert "(bag closed and valid)" in output
    messages, _ = read_bag(tmp_path / "out")
    assert len(messages["/stereo/disparity"]) == written


def test_missing_topic_wrong_type_and_corrupt_bag_fail_clearly(tmp_path, capsys):
    input_bag = write_input_bag(tmp_path / "in", 1)
    with pytest.raises(BagError, match="topic /cam/left is not in the bag; it has: .*"
                                       "/stereo/left/image_rect"):
        replay(input_bag, tmp_path / "a", ErrorPatternEngine(),
               ReplayOptions(left_topic="/cam/left"))
    with pytest.raises(BagError, match="has type sensor_msgs/msg/CameraInfo, expected "
                                       "sensor_msgs/msg/Image"):
        replay(input_bag, tmp_path / "b", ErrorPatternEngine(),
               ReplayOptions(left_topic="/stereo/left/camera_info"))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()

    with pytest.raises(BagError, match="no such bag"):
        replay(tmp_path / "nothing", tmp_path / "c", ErrorPatternEngine())
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "metadata.yaml").write_text("rosbag2_bagfile_information: [not, a, bag]\n")
    with pytest.raises(BagError, match="cannot open as a rosbag2 bag"):
        replay(garbage, tmp_path / "d", ErrorPatternEngine())


def test_command_line_reports_and_exit_codes(tmp_path, capsys, monkeypatch):
    input_bag = write_input_bag(tmp_path / "in", 3)
    monkeypatch.setattr(replay_bag, "build_engine", lambda args: ErrorPatternEngine())
    assert replay_bag.main([str(input_bag), str(tmp_path / "out"), "--no-copy-inputs",
                            "--no-point-cloud"]) == 0
    out = capsys.readouterr().out
    assert "pairs: read 3, paired 3, processed 3, skipped 0" in out and "throughput:" in out
    messages, _ = read_bag(tmp_path / "out")
    assert set(messages) == {"/stereo/disparity", "/stereo/depth", "/stereo/depth/camera_info",
                             "/stereo/confidence", "/stereo/stereo_node/inference_info"}
    assert replay_bag.main([str(input_bag), str(tmp_path / "out")]) == 1
    assert "exists already" in capsys.readouterr().err
    assert replay_bag.main([str(input_bag), str(tmp_path / "x"), "--min-depth", "5",
                            "--max-depth", "1"]) == 1
    assert "--min-depth (5.0) must be below --max-depth" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        replay_bag.main(["--help"])
    assert "--no-copy-inputs" in capsys.readouterr().out


@pytest.mark.parametrize("codec", ["png", "jpeg"])
def test_compressed_image_bags_from_dataset_to_bag_replay_like_raw_ones(tmp_path, codec):
    write_input_bag(tmp_path / "in", 3, compressed=codec)
    topics = {c.topic: c.msgtype for c in open_reader(tmp_path / "in").connections}
    assert topics["/stereo/left/image_rect/compressed"] == "sensor_msgs/msg/CompressedImage"
    assert "/stereo/left/image_rect" not in topics
    engine = ErrorPatternEngine()
    summary = replay(tmp_path / "in", tmp_path / "out", engine, ReplayOptions())
    assert (summary.paired, summary.processed) == (3, 3)
    assert summary.messages_read["/stereo/left/image_rect/compressed"] == 3
    assert engine.calls == 3
    messages, _ = read_bag(tmp_path / "out")
    assert len(messages["/stereo/disparity"]) == 3


def end_offsets(bag, raw_by_pair):
    """File offset just past each pair's last message, found by its (unique) bytes."""
    data = next(Path(bag).glob("*.mcap")).read_bytes()
    ends = []
    for raws in raw_by_pair:
        found = [data.find(raw) for raw in raws]
        assert min(found) >= 0
        ends.append(max(start + len(raw) for start, raw in zip(found, raws)))
    return ends


def test_a_12_pair_mcap_bag_cut_at_half_replays_every_pair_before_the_cut(tmp_path, capsys,
                                                                          monkeypatch):
    input_bag = write_input_bag(tmp_path / "in", 12)
    messages, _ = read_bag(input_bag)
    pairs = list(zip(*(messages[topic] for topic in list(INPUTS)[:4])))
    ends = end_offsets(input_bag, [[raw for _, raw in pair] for pair in pairs])
    mcap = next(input_bag.glob("*.mcap"))
    cut = mcap.stat().st_size // 2
    mcap.write_bytes(mcap.read_bytes()[:cut])
    whole = [pair[0][0] for pair, end in zip(pairs, ends) if end <= cut]
    assert 0 < len(whole) < 12

    summary = replay(input_bag, tmp_path / "out", ErrorPatternEngine())
    assert summary.error is None and summary.processed == len(whole)
    assert "mcap is cut off mid-write" in summary.truncated
    assert f"{len(whole) * 5} complete messages recovered" in summary.truncated  # 5 topics
    reader = open_reader(tmp_path / "out")  # closed properly: rosbags reads it, no recovery
    assert truncation(reader) is None
    reader.close()
    out, _ = read_bag(tmp_path / "out")
    assert [log_time for log_time, _ in out["/stereo/disparity"]] == whole
    assert "every pair before the cut was replayed" in summary.report(tmp_path / "out")

    monkeypatch.setattr(replay_bag, "build_engine", lambda args: ErrorPatternEngine())
    assert replay_bag.main([str(input_bag), str(tmp_path / "again")]) == TRUNCATED_INPUT_STATUS
    assert f"processed {len(whole)}" in capsys.readouterr().out


def test_an_mcap_recording_without_metadata_or_footer_is_read_whole(tmp_path):
    input_bag = write_input_bag(tmp_path / "in", 3)
    expected, _ = read_bag(input_bag)
    (input_bag / "metadata.yaml").unlink()  # a recorder killed after its last chunk
    mcap = next(input_bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:-30])  # the footer and closing magic are gone
    reader = open_reader(input_bag)
    assert "ends after its last message" in truncation(reader)
    assert f"all {3 * 5} messages read" in truncation(reader)
    reader.close()
    messages, connections = read_bag(input_bag)
    assert messages == expected
    assert connections["/stereo/left/image_rect"].msgtype == IMAGE
    assert connections["/stereo/left/image_rect"].msgcount == 3


def test_bags_that_hold_nothing_readable_fail_clearly(tmp_path):
    cut_sqlite = write_input_bag(tmp_path / "db", 4, "sqlite3")
    db3 = next(cut_sqlite.glob("*.db3"))
    db3.write_bytes(db3.read_bytes()[: db3.stat().st_size // 2])
    with pytest.raises(BagError, match="cannot open as a rosbag2 bag"):
        replay(cut_sqlite, tmp_path / "a", ErrorPatternEngine())
    not_mcap = write_input_bag(tmp_path / "noise", 1)
    mcap = next(not_mcap.glob("*.mcap"))
    mcap.write_bytes(np.random.default_rng(0).bytes(mcap.stat().st_size))
    with pytest.raises(BagError, match="cannot open as a rosbag2 bag"):
        replay(not_mcap, tmp_path / "b", ErrorPatternEngine())
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


class FileOnASmallDisk(io.FileIO):
    """A file whose writes share ``disk["free"]`` bytes; past them they fail with ENOSPC."""

    def __init__(self, path, mode, disk):
        super().__init__(path, mode.replace("b", ""))
        self.disk = disk

    def write(self, data):
        if self.disk["free"] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written = super().write(memoryview(data)[:self.disk["free"]])  # partial, as a disk's
        self.disk["free"] -= written
        return written


def fill_disk_after(monkeypatch, folder, room):
    """Leave ``room`` bytes in all for files opened for writing in ``folder``."""
    real_open, disk = Path.open, {"free": room}

    def open_on_a_small_disk(self, mode="r", *args, **kwargs):
        if self.parent == Path(folder) and ("w" in mode or "x" in mode):
            raw = io.BufferedWriter(FileOnASmallDisk(self, mode, disk))
            return raw if "b" in mode else io.TextIOWrapper(raw, newline=kwargs.get("newline"))
        return real_open(self, mode, *args, **kwargs)

    monkeypatch.setattr(Path, "open", open_on_a_small_disk)


def test_a_full_disk_stops_replay_naming_the_bag_and_leaves_what_it_wrote_readable(
        tmp_path, capsys, monkeypatch):
    input_bag = write_input_bag(tmp_path / "in", 40)
    replay(input_bag, tmp_path / "whole", ErrorPatternEngine())
    reference, _ = read_bag(tmp_path / "whole")
    size = next((tmp_path / "whole").glob("*.mcap")).stat().st_size
    assert size > 2**20  # so the disk fills while chunks are written mid-run, not only at close
    thread_errors = []
    monkeypatch.setattr(threading, "excepthook", thread_errors.append)
    fill_disk_after(monkeypatch, tmp_path / "full", size // 2)
    monkeypatch.setattr(replay_bag, "build_engine", lambda args: ErrorPatternEngine())

    assert replay_bag.main([str(input_bag), str(tmp_path / "full")]) == 1
    out, err = capsys.readouterr()
    assert f"writing {tmp_path / 'full'} failed (OSError: [Errno 28] No space left" in out
    assert f"cannot finish bag {tmp_path / 'full'}" in out and "Traceback" not in out + err
    assert "holds those that reached the disk" in out
    assert not thread_errors
    messages, _ = read_bag(tmp_path / "full")  # no metadata.yaml, no index: recovered
    disparities = messages["/stereo/disparity"]
    assert 0 < len(disparities) < 40
    assert disparities == reference["/stereo/disparity"][:len(disparities)]


def test_a_full_disk_stops_evaluate_naming_the_file_and_leaves_no_partial_file(
        tmp_path, capsys, monkeypatch):
    replay(write_shifted_pair_bag(tmp_path / "in", 3), tmp_path / "results",
           ErrorPatternEngine())
    arguments = [str(tmp_path / "results"), "--gt-topic", "/stereo/gt/disparity",
                 "--max-images", "0"]
    assert evaluate.main(arguments + ["--output", str(tmp_path / "roomy")]) == 0
    metrics = (tmp_path / "roomy" / "metrics.csv").stat().st_size
    fill_disk_after(monkeypatch, tmp_path / "full", metrics + 10)
    assert evaluate.main(arguments + ["--output", str(tmp_path / "full")]) == 1
    _, err = capsys.readouterr()
    assert f"cannot write {tmp_path / 'full' / 'summary.json'}: No space left on device" in err
    assert (tmp_path / "full" / "metrics.csv").read_bytes() == (
        tmp_path / "roomy" / "metrics.csv").read_bytes()
    assert sorted(p.name for p in (tmp_path / "full").iterdir()) == ["metrics.csv"]


def test_evaluate_scores_a_cut_off_results_bag_up_to_the_cut_and_says_so(tmp_path, capsys):
    replay(write_shifted_pair_bag(tmp_path / "in", 6), tmp_path / "results",
           ErrorPatternEngine())
    mcap = next((tmp_path / "results").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    assert evaluate.main([str(tmp_path / "results"), "--gt-topic", "/stereo/gt/disparity",
                          "--max-images", "0", "--output", str(tmp_path / "scores")]
                         ) == TRUNCATED_INPUT_STATUS
    assert "input cut off, scored up to the cut: " in capsys.readouterr().out
    summary = json.loads((tmp_path / "scores" / "summary.json").read_text())
    assert "is cut off mid-write" in summary["truncated_inputs"][0]
    assert 0 < summary["frames"] < 6


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_an_mcap_file_as_rosbag2_records_it_cut_at_half_keeps_its_complete_chunks(
        tmp_path, compression):
    # The MCAP project's own writer, laid out as rosbag2's recorder writes: schemas and
    # channels before the chunks, small chunks, and no metadata.yaml (the recorder was killed).
    source, _ = read_bag(write_input_bag(tmp_path / "in", 12))
    left = source["/stereo/left/image_rect"]
    recording = tmp_path / "recording"
    recording.mkdir()
    path = recording / "recording_0.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=4096, compression=CompressionType[compression.upper()])
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(IMAGE, "ros2msg", b"# sensor_msgs/msg/Image")
        channel = writer.register_channel("/stereo/left/image_rect", "cdr", schema,
                                          {"offered_qos_profiles": ""})
        for log_time, raw in left:
            writer.add_message(channel, log_time, raw, log_time)
        writer.finish()
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])

    messages, connections = read_bag(recording)
    recovered = messages["/stereo/left/image_rect"]
    assert 0 < len(recovered) < 12 and recovered == left[:len(recovered)]
    assert connections["/stereo/left/image_rect"].msgtype == IMAGE
    reader = open_reader(recording)
    assert ("the cut chunk is zstd-compressed" in truncation(reader)) == (compression == "zstd")
    reader.close()
