"""``replay_bag INPUT_BAG OUTPUT_BAG``: run recorded stereo through the node's pipeline, offline.

Every pair is processed whatever the engine's speed (there is no live-rate dropping here):
inputs are read in log-time order and paired by the node's synchronizer
(:mod:`wave_stereo_ros.pipeline.sync`, exact or approximate), each set is decoded, inferred and
turned into the node's messages by :mod:`wave_stereo_ros.pipeline.outputs`, and the CDR is
written with the input's header and the input's log time. Input topics (all of them, ground
truth included) are copied unless ``--no-copy-inputs``. Bad input never stops a replay: a
message that does not decode, or whose stamp the node would refuse (invalid, or further ahead
of the bag's log time than ``--future-stamp-tolerance``), is rejected; a set the node would
skip is skipped; both are counted by kind with an example reason, as are unpaired messages.
The output bag is closed on success, error and Ctrl-C alike. An MCAP recording cut off
mid-write is replayed up to the cut, and the run says where it was cut.
"""

import argparse
import queue
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np
from tqdm import tqdm

from ..pipeline import outputs
from ..pipeline.bagio import (
    DEFAULT_STORAGE,
    STORAGES,
    TRUNCATED_INPUT_STATUS,
    BagError,
    BagWriter,
    decode_recorded,
    image_topic,
    open_reader,
    read_messages,
    topic_connections,
    truncation,
)
from ..pipeline.errors import INFERENCE, MESSAGE, InputError
from ..pipeline.stereo_set import OutputSettings, decode_stereo_set, emit_frame_outputs
from ..pipeline.sync import StampGate, StampSynchronizer
from ..pipeline.typestore import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE
from ..settings import (
    DEFAULTS,
    ENGINE,
    NAMESPACE,
    OUTPUT,
    SYNC,
    TOPICS,
    absolute_topic,
    add_arguments,
    chosen,
)
from .parameters_file import add_parameters_file_argument, parse_with_parameters_file

DEFAULT_OUTPUT = OutputSettings(depth=True, confidence=True)
"""What a replay writes unless told otherwise: the node's outputs but disparity/color."""


@dataclass
class ReplayOptions:
    """What to read, how to pair, and what to write; defaults are the node's."""

    left_topic: str = absolute_topic(TOPICS.left_image)
    right_topic: str = absolute_topic(TOPICS.right_image)
    left_info_topic: str = absolute_topic(TOPICS.left_info)
    right_info_topic: str = absolute_topic(TOPICS.right_info)
    namespace: str = NAMESPACE
    approximate: bool = DEFAULTS["approximate_sync"]
    slop: float = DEFAULTS["slop"]
    queue_size: int = DEFAULTS["queue_size"]
    future_stamp_tolerance: float = DEFAULTS["future_stamp_tolerance"]
    copy_inputs: bool = True
    storage: str = DEFAULT_STORAGE
    output: OutputSettings = DEFAULT_OUTPUT
    progress: Optional[bool] = None
    """Progress bar: None shows it on a terminal only."""

    def input_topics(self) -> List[str]:
        """Return the four synchronized inputs in the synchronizer's order."""
        return [self.left_topic, self.right_topic, self.left_info_topic, self.right_info_topic]

    def output_topic(self, name: str) -> str:
        """Where the node (``<namespace>/stereo_node``) would publish output ``name``."""
        return absolute_topic(name, self.namespace)


@dataclass
class ReplaySummary:
    """Counts and timings of one replay, printed at the end and returned to callers."""

    messages_read: Dict[str, int] = field(default_factory=dict)
    paired: int = 0
    processed: int = 0
    skipped: Counter = field(default_factory=Counter)
    """Skipped pairs per kind of reason (wave_stereo_ros.pipeline.errors)."""
    rejected: Counter = field(default_factory=Counter)
    """Input messages refused before pairing, per kind of reason."""
    examples: Dict[str, str] = field(default_factory=dict)
    """The first reason seen of each kind."""
    unpaired: Dict[str, int] = field(default_factory=dict)
    latencies_ms: List[float] = field(default_factory=list)
    engine_ms: List[float] = field(default_factory=list)
    wall_s: float = 0.0
    interrupted: bool = False
    error: Optional[str] = None
    output_unfinished: bool = False
    """The output bag could not be closed (a full disk): it holds what reached the disk."""
    truncated: Optional[str] = None
    """Where the input recording was cut off, if it was (every message before it is used)."""
    output_counts: Dict[str, int] = field(default_factory=dict)

    @property
    def throughput_hz(self) -> float:
        """Processed pairs per second of wall time (reading and writing included)."""
        return self.processed / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def engine_throughput_hz(self) -> float:
        """Pairs per second of engine time alone, to compare the replay's overhead against."""
        total = sum(self.engine_ms) / 1e3
        return len(self.engine_ms) / total if total > 0 else 0.0

    def report(self, output_bag) -> str:
        """Return the human-readable end-of-run summary."""
        lines = []
        if self.truncated:
            lines.append(f"replay_bag: the input bag was cut off: {self.truncated}; every "
                         f"pair before the cut was replayed.")
        if self.interrupted:
            lines.append(f"replay_bag: interrupted; {self.processed} pairs written to "
                         f"{output_bag} (bag closed and valid).")
        if self.error and self.output_unfinished:
            lines.append(f"replay_bag: stopped by an error: {self.error}; {self.processed} "
                         f"pairs were processed, and {output_bag} holds those that reached "
                         "the disk.")
        elif self.error:
            lines.append(f"replay_bag: stopped by an error: {self.error}; {self.processed} "
                         f"pairs written to {output_bag} (bag closed and valid).")
        reads = ", ".join(f"{topic} {count}" for topic, count in self.messages_read.items())
        lines.append(f"messages read: {reads}")
        pairs_read = min(self.messages_read.values(), default=0)
        lines.append(f"pairs: read {pairs_read}, paired {self.paired}, processed "
                     f"{self.processed}, skipped {sum(self.skipped.values())}; messages "
                     f"rejected {sum(self.rejected.values())}")
        for what, counts in (("skipped", self.skipped), ("rejected", self.rejected)):
            for kind, count in counts.most_common():
                lines.append(f"  {what} {count} ({kind}), e.g. {self.examples[kind]}")
        unpaired = {topic: count for topic, count in self.unpaired.items() if count}
        if unpaired:
            lines.append("unpaired messages: " + ", ".join(
                f"{topic} {count}" for topic, count in unpaired.items()))
        lines.append(f"throughput: {self.throughput_hz:.2f} pairs/s over {self.wall_s:.2f} s "
                     f"(engine alone {self.engine_throughput_hz:.2f} pairs/s)")
        if self.latencies_ms:
            p50, p90, p99 = np.percentile(self.latencies_ms, [50, 90, 99])
            lines.append(f"latency per pair: p50 {p50:.1f} ms, p90 {p90:.1f} ms, "
                         f"p99 {p99:.1f} ms, max {max(self.latencies_ms):.1f} ms")
        return "\n".join(lines)

    def count(self, counts: Counter, kind: str, reason: str) -> None:
        """Count one skipped pair or rejected message (`counts`) under its kind."""
        counts[kind] += 1
        self.examples.setdefault(kind, reason)


class _BagWriterThread:
    """Serialises and writes in a background thread, so the engine never waits for the disk.

    The thread owns the bag from creation to close (sqlite3 connections are bound to the
    thread that opened them). Jobs run in submission order, so the output keeps the input's
    order; the queue is short, which bounds memory. A failed job stops further writing and
    its error is raised in the submitting thread; the bag is closed whatever happened.
    """

    def __init__(self, path, storage: str, depth: int = 4):
        self.path = path
        self.error: Optional[BaseException] = None
        self.close_error = ""
        self.counts: Dict[str, int] = {}
        self._jobs: "queue.Queue" = queue.Queue(maxsize=depth)
        self._opened = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(path, storage),
                                        name="replay_writer", daemon=True)
        self._thread.start()
        self._opened.wait()
        if self.error is not None:
            self._thread.join()
            raise self.error

    def submit(self, job: Callable[[BagWriter], None]) -> None:
        """Queue ``job(bag)``; a failure of an earlier job is raised here as a BagError."""
        if self.error is not None:
            raise BagError(self.failure())
        self._jobs.put(job)

    def failure(self) -> str:
        """Describe the job error that stopped writing, and a failure to close the bag."""
        failures = [f"writing {self.path} failed ({type(self.error).__name__}: {self.error})"
                    ] if self.error is not None else []
        return "; ".join(failures + ([self.close_error] if self.close_error else []))

    def _run(self, path, storage) -> None:
        try:
            bag = BagWriter(path, storage)
        except BaseException as error:  # reported by the constructor
            self.error = error
            self._opened.set()
            return
        self._opened.set()
        try:
            with bag:
                while (job := self._jobs.get()) is not None:
                    if self.error is None:
                        try:
                            job(bag)
                        except BaseException as error:  # handed to the submitting thread
                            self.error = error
        except BagError as error:  # closing failed: a disk still full
            self.close_error = str(error)
        self.counts = dict(bag.counts)

    def finish(self) -> None:
        """Write everything queued so far, close the bag and stop the thread."""
        self._jobs.put(None)
        self._thread.join()


class _Replayer:
    """One replay run: pairs sets as they arrive, runs each through the engine, queues output."""

    def __init__(self, engine, options: ReplayOptions, writer: _BagWriterThread,
                 summary: ReplaySummary):
        self.engine, self.options, self.writer, self.summary = engine, options, writer, summary
        self.ready: List[tuple] = []
        self.sync = StampSynchronizer(
            4, lambda *messages: self.ready.append(messages), options.queue_size,
            options.slop if options.approximate else None)
        self.gate = StampGate(options.future_stamp_tolerance)

    def add(self, index: int, topic: str, message, log_time: int) -> None:
        """Feed one input message; process every set it completes.

        The bag's log time is "now" for the stamp gate, as the bag's clock is for a node
        under use_sim_time.
        """
        if self.gate.must_reset(log_time):
            self.sync.reset()
        try:
            stamp = self.gate.admit(message, topic, log_time)
        except InputError as error:
            self.summary.count(self.summary.rejected, error.kind, str(error))
            return
        self.sync.add(index, (message, log_time), stamp)
        while self.ready:
            items = self.ready.pop(0)
            self.summary.paired += 1
            self.process([message for message, _ in items], max(t for _, t in items))

    def process(self, messages, log_time: int) -> None:
        """Decode and infer here; build and write the node's messages on the writer thread."""
        summary = self.summary
        started = time.perf_counter()
        try:
            left, right, camera = decode_stereo_set(*messages)
        except InputError as error:
            summary.count(summary.skipped, error.kind, str(error))
            return
        decoded = time.perf_counter()
        try:
            result = self.engine.infer(left, right, color_order="rgb")
        except Exception as error:  # as in the node, an engine failure skips the pair only
            summary.count(summary.skipped, INFERENCE,
                          f"inference failed ({type(error).__name__}): {error}")
            return
        summary.engine_ms.append((time.perf_counter() - decoded) * 1e3)
        self.writer.submit(lambda bag: self.write_outputs(
            bag, outputs.copy_header(messages[0].header), left, messages[2], camera, result,
            log_time, started, (decoded - started) * 1e3))

    def write_outputs(self, bag, header, left, left_info, camera, result, log_time, started,
                      decode_ms):
        """Build the node's messages for one inferred pair and write them at ``log_time``."""
        emit_frame_outputs(
            lambda name, message: bag.write(self.options.output_topic(name), log_time, message),
            header, result, left, left_info, camera, self.options.output, started=started,
            decode_ms=decode_ms, dropped_frames=0)
        self.summary.processed += 1
        self.summary.latencies_ms.append((time.perf_counter() - started) * 1e3)


def _output_topics(options: ReplayOptions) -> set:
    return {options.output_topic(name) for name in TOPICS.outputs}


def _stream(reader, connections, index_of, copied, replayer, writer, summary, options) -> None:
    """Copy and pair every message in log-time order; the part that Ctrl-C may cut short."""
    progress = tqdm(read_messages(reader, connections),
                    total=sum(c.msgcount for c in connections), unit="msg", desc="replay_bag",
                    disable=None if options.progress is None else not options.progress)
    for connection, log_time, raw in progress:
        if connection.topic in copied:
            writer.submit(lambda bag, topic=connection.topic, t=log_time, raw=raw:
                          bag.write_raw(topic, t, raw))
        index = index_of.get(connection.id)
        if index is not None:
            summary.messages_read[connection.topic] += 1
            try:
                message = decode_recorded(raw, connection.msgtype, connection.topic)
            except BagError as error:
                summary.count(summary.rejected, MESSAGE, str(error))
                continue
            replayer.add(index, connection.topic, message, log_time)
            progress.set_postfix(pairs=summary.processed, refresh=False)


def replay(input_bag, output_bag, engine, options: Optional[ReplayOptions] = None
           ) -> ReplaySummary:
    """Replay ``input_bag`` through ``engine`` into a new ``output_bag``; return the summary.

    ``engine`` is anything with ``infer(left, right, color_order) -> StereoResult`` (the real
    StereoEngine or a test stub). Missing topics, wrong types and corrupt bags raise BagError
    before anything is written; bad messages are counted and passed over; a write failure, an
    unreadable bag or Ctrl-C mid-run ends the run with the bag closed and the summary saying
    so (``error``/``interrupted``), so ``summary.processed`` pairs are safely in the output.
    """
    options = options or ReplayOptions()
    summary = ReplaySummary()
    reader = open_reader(input_bag)
    summary.truncated = truncation(reader)
    try:
        names = [connection.topic for connection in reader.connections]
        topics = [image_topic(names, topic) if index < 2 else topic
                  for index, topic in enumerate(options.input_topics())]
        index_of = {connection.id: index for index, topic in enumerate(topics)
                    for connection in topic_connections(
                        reader, topic, [IMAGE, COMPRESSED_IMAGE] if index < 2 else [CAMERA_INFO])}
        produced = _output_topics(options)
        copied = {c.topic for c in reader.connections
                  if options.copy_inputs and c.topic not in produced}
        connections = [c for c in reader.connections if c.id in index_of or c.topic in copied]
        summary.messages_read = dict.fromkeys(topics, 0)
        started = time.perf_counter()
        writer = _BagWriterThread(output_bag, options.storage)
        replayer = _Replayer(engine, options, writer, summary)
        try:
            for connection in connections:
                if connection.topic in copied:
                    writer.submit(lambda bag, connection=connection: bag.copy_topic(connection))
            _stream(reader, connections, index_of, copied, replayer, writer, summary, options)
        except KeyboardInterrupt:
            summary.interrupted = True
        except (BagError, RuntimeError, OSError) as error:
            summary.error = str(error)
        finally:
            writer.finish()
            summary.output_unfinished = bool(writer.close_error)
            if writer.error is not None or writer.close_error:  # its account, closing included
                failure = writer.failure()
                summary.error = (failure if summary.error is None or summary.error in failure
                                 else f"{summary.error}; {failure}")
            summary.wall_s = time.perf_counter() - started
            summary.unpaired = dict(zip(topics, replayer.sync.unpaired()))
            summary.output_counts = writer.counts
    finally:
        reader.close()
    return summary


def build_parser() -> argparse.ArgumentParser:
    """Describe the command line."""
    defaults = ReplayOptions()
    parser = argparse.ArgumentParser(
        prog="replay_bag", description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("input_bag", help="rosbag2 folder with rectified pairs and camera_infos")
    parser.add_argument("output_bag", help="new rosbag2 folder for the results")
    engine = parser.add_argument_group("engine")
    add_parameters_file_argument(engine)
    add_arguments(engine, ENGINE)
    engine.add_argument("--allow-random-weights", action="store_true",
                        help="run untrained weights when none exist (numbers are meaningless)")
    topics = parser.add_argument_group("topics")
    topics.add_argument("--left-topic", default=defaults.left_topic)
    topics.add_argument("--right-topic", default=defaults.right_topic)
    topics.add_argument("--left-info-topic", default=defaults.left_info_topic)
    topics.add_argument("--right-info-topic", default=defaults.right_info_topic)
    topics.add_argument("--namespace", default=defaults.namespace,
                        help="outputs go to <namespace>/disparity, /points2, ... as the node's")
    sync = parser.add_argument_group("pairing")
    sync.add_argument("--approximate", action="store_true",
                      help="pair stamps that differ by less than --slop instead of exactly")
    add_arguments(sync, SYNC)
    out = parser.add_argument_group("output")
    out.add_argument("--no-copy-inputs", dest="copy_inputs", action="store_false",
                     help="do not copy the input bag's topics into the output")
    out.add_argument("--storage", choices=tuple(STORAGES), default=defaults.storage)
    out.add_argument("--no-point-cloud", dest="point_cloud", action="store_false")
    out.add_argument("--no-point-cloud-color", dest="point_cloud_color", action="store_false")
    add_arguments(out, OUTPUT)
    out.add_argument("--no-depth", dest="depth", action="store_false",
                     help="do not write depth and depth/camera_info")
    out.add_argument("--no-confidence", dest="confidence", action="store_false")
    out.add_argument("--color", action="store_true", help="also write disparity/color")
    return parser


def options_from_args(args) -> ReplayOptions:
    """Map parsed arguments onto ReplayOptions, refusing inconsistent values."""
    if not args.min_depth < args.max_depth:
        raise ValueError(f"--min-depth ({args.min_depth}) must be below --max-depth "
                         f"({args.max_depth})")
    output = OutputSettings.from_settings(
        chosen(args, OUTPUT), max_disparity=float(args.max_disparity),
        point_cloud=args.point_cloud, point_cloud_color=args.point_cloud_color,
        depth=args.depth, color=args.color, confidence=args.confidence)
    return ReplayOptions(
        left_topic=args.left_topic, right_topic=args.right_topic,
        left_info_topic=args.left_info_topic, right_info_topic=args.right_info_topic,
        namespace=args.namespace, approximate=args.approximate, slop=args.slop,
        queue_size=args.queue_size, future_stamp_tolerance=args.future_stamp_tolerance,
        copy_inputs=args.copy_inputs, storage=args.storage, output=output)


def build_engine(args):
    """Build the real StereoEngine (imported here so --help never loads torch)."""
    from ..inference import StereoEngine

    return StereoEngine(allow_random_weights=args.allow_random_weights, **chosen(args, ENGINE))


def main(argv=None) -> int:
    """Entry point of the ``replay_bag`` executable.

    Exits 0 when done, 1 on an error, 3 (TRUNCATED_INPUT_STATUS) when the input was cut
    off and everything before the cut was replayed, 130 on Ctrl-C.
    """
    args = parse_with_parameters_file(build_parser(), argv)
    try:
        options = options_from_args(args)
        engine = build_engine(args)
        choice = getattr(engine, "runtime_choice", "")  # what auto chose, and why
        print(f"replay_bag: engine on {engine.device} ({engine.precision})"
              + (f" [{choice}]" if choice else ""), file=sys.stderr)
        summary = replay(args.input_bag, args.output_bag, engine, options)
    except KeyboardInterrupt:
        print("replay_bag: interrupted before the replay started; nothing written.",
              file=sys.stderr)
        return 130
    except (BagError, ValueError, ImportError, RuntimeError, OSError) as error:
        print(f"replay_bag: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    print(summary.report(args.output_bag))
    if summary.interrupted:
        return 130
    if summary.error:
        return 1
    return TRUNCATED_INPUT_STATUS if summary.truncated else 0


if __name__ == "__main__":
    sys.exit(main())
