"""``evaluate RESULTS_BAG``: score replayed disparity against ground truth, per frame and in total.

``evaluate --bundled-sample`` instead scores the engine's weights and OpenCV StereoSGBM side
by side on the bundled Motorcycle pair (:mod:`.bundled_sample`), the check of the default
weights.

Ground truth comes from a topic (``--gt-topic``, in the results bag or ``--gt-bag``) matched by
header stamp — a stereo_msgs/DisparityImage, or a 32FC1 Image holding raw ``d`` (non-finite or
≤ 0 = unknown) — or from dataset files (``--gt-dir`` + ``--format``) matched through the scene
names that ``dataset_to_bag`` logged on ``/stereo/gt/scene``.

Convention: scoring is in the dataset's raw ``d = xL − xR``. A DisparityImage stores
``d' = d − (cx_left − cx_right)`` (stereo_image_proc's rule, so ``Z = f·T/d'``), and pixels
outside [min_disparity, max_disparity] are invalid; evaluation adds ``cx_left − cx_right``
back, taken from the camera_info topics at that stamp (replay copies them), else from the
dataset's calibration, else from ``--cx-offset``. Metrics: see
:mod:`wave_stereo_ros.offline.metrics`; a ground-truth frame without any prediction (a
skipped pair) counts as all holes.

A bag cut off mid-write is scored up to the cut, the summary lists it under
``truncated_inputs``, and the command exits with TRUNCATED_INPUT_STATUS (3). Results are
written under temporary names and renamed, so a full disk leaves each file whole or absent,
and the error names the file.
"""

import argparse
import bisect
import csv
import heapq
import json
import math
import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from tqdm import tqdm

from ..pipeline.bagio import (
    TRUNCATED_INPUT_STATUS,
    BagError,
    decode_recorded,
    open_reader,
    read_messages,
    topic_connections,
    truncation,
)
from ..pipeline.sync import stamp_nanoseconds
from ..pipeline.typestore import DISPARITY_IMAGE, IMAGE
from ..settings import TOPICS, absolute_topic
from .bundled_sample import add_sample_arguments, compare_on_bundled_sample
from .dataset_to_bag import GT_DISPARITY, GT_NONOCC, GT_SCENE
from .datasets import FORMATS, DatasetError, find_scenes
from .metrics import ErrorCounts, error_counts, total
from .parameters_file import parse_with_parameters_file
from .visualize import (
    ERROR_SCALE_PX,
    colorize_disparity,
    colorize_error,
    plot_per_frame,
    write_figure,
)

METRIC_KEYS = ("epe", "bad1", "bad2", "bad3", "d1", "density")


class EvaluationError(ValueError):
    """Evaluation cannot proceed; the message says what is missing and how to supply it."""


def float_image(image, topic: str) -> np.ndarray:
    """Decode a 32FC1 sensor_msgs/Image (honouring step and byte order) as H×W float32."""
    if image.encoding != "32FC1":
        raise EvaluationError(
            f"{topic} holds {image.encoding!r} images, but disparity is read from 32FC1 images "
            "(raw disparity in px, 0 or NaN = unknown) or stereo_msgs/DisparityImage; convert "
            "the ground truth (dataset_to_bag writes 32FC1) or pass --gt-dir with --format.")
    height, width, step = int(image.height), int(image.width), int(image.step)
    data = np.frombuffer(image.data, dtype=np.uint8)
    if step < 4 * width or data.size != step * height:
        raise EvaluationError(f"{topic}: 32FC1 image of {width}x{height} has step {step} and "
                              f"{data.size} bytes; it is malformed.")
    rows = data.reshape(height, step)[:, :4 * width]
    dtype = np.dtype(">f4" if image.is_bigendian else "<f4")
    return rows.copy().view(dtype).reshape(height, width).astype(np.float32)


def published_disparity(message, topic: str) -> np.ndarray:
    """Return a DisparityImage's d' with NaN wherever the message marks it invalid."""
    disparity = float_image(message.image, topic)
    with np.errstate(invalid="ignore"):
        valid = (disparity >= message.min_disparity) & (disparity <= message.max_disparity)
    return np.where(valid, disparity, np.float32(np.nan))


@dataclass
class FrameScore:
    """One evaluated frame."""

    stamp: int
    scene: str
    counts: ErrorCounts
    noc: Optional[ErrorCounts]
    missing_prediction: bool = False


@dataclass
class _Pending:
    parts: Dict[str, object] = field(default_factory=dict)
    last_log_time: int = 0


@dataclass
class EvaluationOptions:
    """Where to find predictions and ground truth, and what to write."""

    disparity_topic: str = absolute_topic(TOPICS.disparity)
    gt_topic: Optional[str] = None
    gt_bag: Optional[str] = None
    gt_dir: Optional[str] = None
    format: Optional[str] = None
    left_info_topic: str = absolute_topic(TOPICS.left_info)
    right_info_topic: str = absolute_topic(TOPICS.right_info)
    scene_topic: str = GT_SCENE
    nonocc_topic: str = GT_NONOCC
    cx_offset: Optional[float] = None
    roi: Optional[tuple] = None
    max_images: int = 20
    progress: Optional[bool] = None


class _Evaluator:
    """Streams the bag(s) once, joining predictions and ground truth by stamp."""

    def __init__(self, options: EvaluationOptions, output: Path):
        self.options, self.output = options, output
        self.pending: Dict[int, _Pending] = {}
        self.infos: Dict[str, Dict[int, float]] = {"left": {}, "right": {}}
        self.scenes: Dict[int, str] = {}
        self.dataset = None
        if options.gt_dir:
            self.dataset = {scene.name: scene for scene in find_scenes(options.format,
                                                                       options.gt_dir)}
        self.scores: List[FrameScore] = []
        self.unmatched_predictions = 0
        self.images_written = 0

    # Reading ------------------------------------------------------------------------

    def feed(self, topic: str, msgtype: str, log_time: int, raw) -> None:
        """Take one message of any relevant topic, then close frames the stream has passed."""
        options = self.options
        if topic == options.scene_topic:
            self.scenes[log_time] = decode_recorded(raw, msgtype, topic).data
            self._part(log_time, "scene", True, log_time)
        else:
            message = decode_recorded(raw, msgtype, topic)
            stamp = stamp_nanoseconds(message)
            if topic == options.disparity_topic:
                self._part(stamp, "prediction", published_disparity(message, topic), log_time)
            elif topic == options.gt_topic:
                gt = (published_disparity(message, topic) if msgtype == DISPARITY_IMAGE
                      else float_image(message, topic))
                self._part(stamp, "gt", gt, log_time)
                self._part(stamp, "gt_shifted", msgtype == DISPARITY_IMAGE, log_time)
            elif topic == options.nonocc_topic:
                image = np.frombuffer(message.data, np.uint8).reshape(message.height, -1)
                self._part(stamp, "nonocc", image[:, :message.width] > 0, log_time)
            elif topic in (options.left_info_topic, options.right_info_topic):
                side = "left" if topic == options.left_info_topic else "right"
                self.infos[side][stamp] = float(np.asarray(message.p)[2])
        for stamp in [s for s, p in self.pending.items()
                      if p.last_log_time < log_time and self._complete(p)]:
            self._finish(stamp, self.pending.pop(stamp))

    def _part(self, stamp, name, value, log_time) -> None:
        pending = self.pending.setdefault(stamp, _Pending())
        pending.parts[name] = value
        pending.last_log_time = max(pending.last_log_time, log_time)

    def _complete(self, pending: _Pending) -> bool:
        parts = pending.parts
        return "prediction" in parts and ("gt" in parts if self.dataset is None
                                          else "scene" in parts)

    def finish_all(self) -> None:
        """Close what is left at the end: GT without prediction counts as all holes."""
        for stamp in sorted(self.pending):
            pending = self.pending.pop(stamp)
            parts = pending.parts
            has_gt = "gt" in parts if self.dataset is None else "scene" in parts
            if self._complete(pending):
                self._finish(stamp, pending)
            elif has_gt:
                self._finish(stamp, pending, missing=True)
            elif "prediction" in parts:
                self.unmatched_predictions += 1

    # Scoring ------------------------------------------------------------------------

    def _cx_offset(self, stamp: int, sample) -> float:
        """cx_left − cx_right at ``stamp``: camera_infos first, then dataset, then option."""
        lefts, rights = self.infos["left"], self.infos["right"]
        if lefts and rights:
            return _nearest(lefts, stamp) - _nearest(rights, stamp)
        if sample is not None:
            return sample.cx_offset
        if self.options.cx_offset is not None:
            return self.options.cx_offset
        raise EvaluationError(
            "cannot undo the DisparityImage's (cx_left − cx_right) shift: no "
            f"{self.options.left_info_topic}/{self.options.right_info_topic} in the bag(s). "
            "Replay without --no-copy-inputs, pass --gt-bag INPUT_BAG, or give --cx-offset PX "
            "(0 when both cameras share cx).")

    def _finish(self, stamp: int, pending: _Pending, missing: bool = False) -> None:
        parts, sample = pending.parts, None
        scene = self.scenes.get(stamp, "")
        if self.dataset is not None:
            if scene not in self.dataset:
                raise EvaluationError(
                    f"scene {scene!r} (stamp {stamp}) is not in {self.options.gt_dir}; pass the "
                    "same PATH that dataset_to_bag was given.")
            sample = self.dataset[scene].load()
            if sample.disparity is None:
                raise EvaluationError(f"scene {scene!r} has no ground truth in "
                                      f"{self.options.gt_dir}.")
        cx_offset = self._cx_offset(stamp, sample)
        if sample is not None:
            gt, nonocc = sample.disparity, sample.nonocc
        else:
            gt = parts["gt"] + np.float32(cx_offset) if parts["gt_shifted"] else parts["gt"]
            if not parts["gt_shifted"]:
                gt = np.where(gt > 0, gt, np.float32(np.nan))
            nonocc = parts.get("nonocc")
        if missing:
            prediction = np.full(gt.shape, np.nan, np.float32)
        else:
            prediction = parts["prediction"] + np.float32(cx_offset)
        for what, array in (("ground truth", gt), ("non-occlusion mask", nonocc)):
            if array is not None and array.shape != prediction.shape:
                raise EvaluationError(
                    f"frame {scene or stamp}: the prediction is "
                    f"{prediction.shape[1]}x{prediction.shape[0]} but its {what} is "
                    f"{array.shape[1]}x{array.shape[0]}; score results against ground truth "
                    "of the images they were computed from (the same dataset and size).")
        region = self._region(gt.shape)
        counts = error_counts(prediction, gt, region)
        noc = None if nonocc is None else error_counts(
            prediction, gt, nonocc if region is None else nonocc & region)
        self.scores.append(FrameScore(stamp, scene, counts, noc, missing))
        if self.images_written < self.options.max_images:
            self._pictures(len(self.scores) - 1, scene or str(stamp), prediction, gt, region,
                           counts)

    def _region(self, shape) -> Optional[np.ndarray]:
        if self.options.roi is None:
            return None
        x, y, width, height = self.options.roi
        region = np.zeros(shape, bool)
        region[y:y + height, x:x + width] = True
        return region

    def _pictures(self, index: int, label: str, prediction, gt, region, counts) -> None:
        known = gt[np.isfinite(gt)]
        low, high = (float(known.min()), float(known.max())) if known.size else (0.0, 1.0)
        stem = f"{index:05d}_{label.replace('/', '_')}"
        evaluated = np.isfinite(gt) if region is None else np.isfinite(gt) & region
        m = counts.metrics()
        scores = (f"EPE {m['epe']:.2f} px, bad-1 {m['bad1']:.1f} %, bad-3 {m['bad3']:.1f} %, "
                  f"D1 {m['d1']:.1f} %, density {m['density']:.1f} %")
        with _written(self.output / f"{stem}_disparity.png") as path:
            write_figure(path, colorize_disparity(prediction, low, high), "turbo", low, high,
                         "disparity (px)",
                         f"{label}: predicted disparity (black = invalid)\n{scores}")
        with _written(self.output / f"{stem}_error.png") as path:
            write_figure(path, colorize_error(np.abs(prediction - gt), evaluated), "inferno",
                         0.0, ERROR_SCALE_PX, "|error| (px)",
                         f"{label}: |prediction - ground truth| (white = hole, black = not "
                         f"scored)\n{scores}")
        self.images_written += 1


def _nearest(values: Dict[int, float], stamp: int) -> float:
    """Value at the stamp closest to ``stamp`` (camera_infos rarely change)."""
    if stamp in values:
        return values[stamp]
    stamps = sorted(values)
    position = bisect.bisect_left(stamps, stamp)
    neighbours = stamps[max(0, position - 1):position + 1]
    return values[min(neighbours, key=lambda s: abs(s - stamp))]


def _streams(options: EvaluationOptions, results_bag, readers):
    """Open the bag(s) and return one log-time-ordered stream of the relevant messages."""
    wanted = {options.disparity_topic, options.scene_topic, options.nonocc_topic,
              options.left_info_topic, options.right_info_topic}
    if options.gt_topic:
        wanted.add(options.gt_topic)
    paths = [results_bag] + ([options.gt_bag] if options.gt_bag else [])
    streams = []
    for path in paths:
        reader = open_reader(path)
        readers.append(reader)
        streams.append((reader, [c for c in reader.connections if c.topic in wanted]))
    topic_connections(streams[0][0], options.disparity_topic, [DISPARITY_IMAGE])
    if options.gt_topic:
        gt_reader = streams[-1][0]
        topic_connections(gt_reader, options.gt_topic, [DISPARITY_IMAGE, IMAGE])
    elif not any(c.topic == options.scene_topic for _, conns in streams for c in conns):
        raise EvaluationError(
            f"no {options.scene_topic} topic in the bag(s) to match frames to {options.gt_dir}; "
            "evaluate a bag made by dataset_to_bag (replayed with its inputs copied), or pass "
            "--gt-bag with the dataset_to_bag output.")
    total_messages = sum(c.msgcount for _, conns in streams for c in conns)
    merged = heapq.merge(*(read_messages(reader, conns) for reader, conns in streams),
                         key=lambda item: item[1])
    return merged, total_messages


def evaluate(results_bag, output_dir, options: EvaluationOptions) -> dict:
    """Evaluate ``results_bag``; write metrics.csv, summary.json and PNGs; return the summary."""
    if bool(options.gt_topic) == bool(options.gt_dir):
        raise EvaluationError("give exactly one ground-truth source: --gt-topic TOPIC "
                              "[--gt-bag BAG], or --gt-dir PATH --format FORMAT.")
    if options.gt_dir and options.format not in FORMATS:
        raise EvaluationError(f"--gt-dir needs --format, one of {', '.join(FORMATS)}.")
    output = Path(output_dir)
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise EvaluationError(f"cannot create the output folder {output}: "
                              f"{error.strerror or error}; choose another --output.") from None
    evaluator = _Evaluator(options, output)
    readers = []
    try:
        merged, total_messages = _streams(options, results_bag, readers)
        for connection, log_time, raw in tqdm(merged, total=total_messages, unit="msg",
                                              desc="evaluate",
                                              disable=None if options.progress is None
                                              else not options.progress):
            evaluator.feed(connection.topic, connection.msgtype, log_time, raw)
        evaluator.finish_all()
    finally:
        for reader in readers:
            reader.close()
    if not evaluator.scores:
        raise EvaluationError(
            f"no frame of {results_bag} could be matched to ground truth (predictions on "
            f"{options.disparity_topic}: {evaluator.unmatched_predictions} unmatched); check "
            "--disparity-topic and the ground-truth source.")
    cuts = [cut for cut in map(truncation, readers) if cut]
    return _write_results(evaluator, output, cuts)


@contextmanager
def _written(path: Path):
    """Yield a temporary path that becomes ``path`` once written; say which file failed.

    A failed write (a full disk, a read-only folder, or the writer itself raising) removes
    the temporary file, so no half-written result is ever left, under either name.
    """
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")  # keeps the format known
    try:
        yield partial
        with partial.open("rb") as written:
            os.fsync(written.fileno())  # on the disk before it gets the real name
        partial.replace(path)
    except OSError as error:
        partial.unlink(missing_ok=True)
        raise EvaluationError(f"cannot write {path}: {error.strerror or error}; free space "
                              "there or choose another --output folder.") from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


def _row(score: FrameScore) -> dict:
    row = {"stamp": score.stamp, "scene": score.scene,
           "missing_prediction": int(score.missing_prediction), **score.counts.metrics()}
    if score.noc is not None:
        row.update({f"noc_{key}": value for key, value in score.noc.metrics().items()})
    return row


def _json_number(value):
    return None if isinstance(value, float) and math.isnan(value) else value


def _write_results(evaluator: _Evaluator, output: Path, cuts: List[str]) -> dict:
    scores = sorted(evaluator.scores, key=lambda score: score.stamp)
    rows = [_row(score) for score in scores]
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with _written(output / "metrics.csv") as path, path.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=["frame"] + columns)
        writer.writeheader()
        for index, row in enumerate(rows):
            writer.writerow({"frame": index, **row})
    overall = total(score.counts for score in scores).metrics()
    summary = {key: _json_number(overall[key]) for key in METRIC_KEYS}
    summary.update(frames=len(scores), pixels=overall["pixels"],
                   missing_predictions=sum(score.missing_prediction for score in scores),
                   unmatched_predictions=evaluator.unmatched_predictions,
                   convention="raw d = xL - xR; bad-N/D1 count holes, EPE over predicted pixels")
    noc_scores = [score.noc for score in scores if score.noc is not None]
    if noc_scores:
        noc = total(noc_scores).metrics()
        summary["noc"] = {key: _json_number(noc[key]) for key in METRIC_KEYS + ("pixels",)}
        summary["noc"]["frames"] = len(noc_scores)
    if cuts:
        summary["truncated_inputs"] = cuts
    with _written(output / "summary.json") as path:
        path.write_text(json.dumps(summary, indent=2) + "\n")
    with _written(output / "per_frame_error.png") as path:
        plot_per_frame(path, [row["scene"] or str(row["stamp"]) for row in rows],
                       [row["epe"] for row in rows], [row["bad3"] for row in rows],
                       [row["d1"] for row in rows])
    return summary


def format_summary(summary: dict) -> str:
    """Render the totals as the short table evaluate prints."""
    def line(label, values):
        cells = []
        for key in METRIC_KEYS:
            value = values.get(key)
            unit = " px" if key == "epe" else " %"
            cells.append(f"{key} {'n/a' if value is None else f'{value:.3f}{unit}'}")
        return f"{label}: " + ", ".join(cells)
    lines = [f"frames: {summary['frames']} ({summary['missing_predictions']} without "
             f"prediction, {summary['unmatched_predictions']} predictions without GT)",
             line("all", summary)]
    if "noc" in summary:
        lines.append(line("noc", summary["noc"]))
    for cut in summary.get("truncated_inputs", ()):
        lines.append(f"input cut off, scored up to the cut: {cut}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """Describe the command line."""
    defaults = EvaluationOptions()
    parser = argparse.ArgumentParser(
        prog="evaluate", description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("results_bag", nargs="?", help="bag written by replay_bag")
    parser.add_argument("--gt-topic", help=f"ground-truth topic, e.g. {GT_DISPARITY}")
    parser.add_argument("--gt-bag", help="bag holding --gt-topic (default: the results bag)")
    parser.add_argument("--gt-dir", help="dataset folder given to dataset_to_bag")
    parser.add_argument("--format", choices=FORMATS, help="layout of --gt-dir")
    parser.add_argument("--output", help="folder for metrics.csv, summary.json and PNGs "
                        "(default: RESULTS_BAG_evaluation)")
    parser.add_argument("--disparity-topic", default=defaults.disparity_topic)
    parser.add_argument("--left-info-topic", default=defaults.left_info_topic)
    parser.add_argument("--right-info-topic", default=defaults.right_info_topic)
    parser.add_argument("--scene-topic", default=defaults.scene_topic)
    parser.add_argument("--nonocc-topic", default=defaults.nonocc_topic,
                        help="mono8 mask (non-zero = non-occluded) for the noc metrics")
    parser.add_argument("--cx-offset", type=float,
                        help="cx_left − cx_right in px when no camera_info is recorded")
    parser.add_argument("--roi", type=int, nargs=4, metavar=("X", "Y", "W", "H"),
                        help="score only this region of interest")
    parser.add_argument("--max-images", type=int, default=defaults.max_images,
                        help="write disparity/error PNGs for the first N frames")
    add_sample_arguments(parser)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``evaluate`` executable."""
    parser = build_parser()
    args = parse_with_parameters_file(parser, argv)
    if args.bundled_sample:
        if args.results_bag:
            parser.error("give either RESULTS_BAG or --bundled-sample, not both")
        return compare_on_bundled_sample(args)
    if not args.results_bag:
        parser.error("RESULTS_BAG is required (or --bundled-sample for the sample check)")
    output = args.output or f"{str(args.results_bag).rstrip('/')}_evaluation"
    options = EvaluationOptions(
        disparity_topic=args.disparity_topic, gt_topic=args.gt_topic, gt_bag=args.gt_bag,
        gt_dir=args.gt_dir, format=args.format, left_info_topic=args.left_info_topic,
        right_info_topic=args.right_info_topic, scene_topic=args.scene_topic,
        nonocc_topic=args.nonocc_topic, cx_offset=args.cx_offset,
        roi=tuple(args.roi) if args.roi else None, max_images=args.max_images)
    try:
        summary = evaluate(args.results_bag, output, options)
    except (EvaluationError, BagError, DatasetError) as error:
        print(f"evaluate: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("evaluate: interrupted; nothing summarised.", file=sys.stderr)
        return 130
    print(format_summary(summary))
    print(f"evaluate: wrote metrics.csv, summary.json and PNGs to {output}")
    return TRUNCATED_INPUT_STATUS if "truncated_inputs" in summary else 0


if __name__ == "__main__":
    sys.exit(main())
