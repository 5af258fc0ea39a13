"""``dataset_to_bag FORMAT PATH OUTPUT_BAG``: benchmark folders to bags that ``replay_bag`` reads.

Per sample, all stamped alike (one frame every ``1/--rate`` s from ``--start-time``):

- ``/stereo/left/image_rect``, ``/stereo/right/image_rect`` (rgb8) and their ``camera_info``
  with P built from the dataset's calibration (right ``P[0,3] = −f·T``, each camera its own cx);
- ``/stereo/gt/disparity``: the ground truth as a stereo_msgs/DisparityImage, built like the
  node's output, i.e. ``d' = d − (cx_left − cx_right)`` with unknown pixels below
  ``min_disparity``;
- ``/stereo/gt/nonocc`` (mono8, 255 = non-occluded) where the dataset has that mask;
- ``/stereo/gt/scene`` (std_msgs/String): the sample's name, logged at the frame's stamp, so
  ``evaluate --gt-dir`` can find the files of each frame.
"""

import argparse
import sys
from typing import Iterable, Optional

import numpy as np
from tqdm import tqdm

from ..pipeline.bagio import DEFAULT_STORAGE, STORAGES, BagError, BagWriter
from ..pipeline.camera_model import StereoCamera
from ..pipeline.image_codec import COMPRESSED_CODECS, compressed_image_message, image_message
from ..pipeline.outputs import DisparityRange, disparity_image, header
from ..pipeline.typestore import CAMERA_INFO, message_class
from ..settings import TOPICS, absolute_topic
from .datasets import FORMATS, DatasetError, StereoSample, find_scenes

LEFT_IMAGE, RIGHT_IMAGE, LEFT_INFO, RIGHT_INFO = (absolute_topic(name)
                                                  for name in TOPICS.inputs)
"""The node's inputs under the default namespace (settings.NAMESPACE)."""
GT_DISPARITY = absolute_topic("gt/disparity")
GT_NONOCC = absolute_topic("gt/nonocc")
GT_SCENE = absolute_topic("gt/scene")
"""The ground truth, beside the inputs; evaluate reads these names from here."""
LEFT_FRAME = "stereo_left_optical_frame"
RIGHT_FRAME = "stereo_right_optical_frame"
DEFAULT_START_S = 1_700_000_000
DEFAULT_RATE_HZ = 10.0


def camera_info(msg_header, sample: StereoSample, right: bool):
    """Build the rectified sensor_msgs/CameraInfo of one camera of ``sample``."""
    f, cy = sample.focal_px, sample.cy
    cx = sample.cx_right if right else sample.cx_left
    tx = -f * sample.baseline_m if right else 0.0
    height, width = sample.left_rgb.shape[:2]
    return message_class(CAMERA_INFO)(
        header=msg_header, height=height, width=width, distortion_model="plumb_bob",
        d=np.zeros(5), k=np.array([f, 0, cx, 0, f, cy, 0, 0, 1], dtype=np.float64),
        r=np.eye(3).reshape(-1), p=np.array([f, 0, cx, tx, 0, f, cy, 0, 0, 0, 1, 0],
                                            dtype=np.float64),
        binning_x=0, binning_y=0,
        roi=message_class("sensor_msgs/msg/RegionOfInterest")(
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def ground_truth_range(disparity: np.ndarray) -> DisparityRange:
    """Return a raw range holding every known GT value, so none of them is marked invalid."""
    known = disparity[np.isfinite(disparity)]
    if known.size == 0:
        return DisparityRange(0.0, 1.0)
    return DisparityRange(min(0.0, float(known.min())), float(known.max()))


def write_sample(bag: BagWriter, sample: StereoSample, stamp: int,
                 compressed: Optional[str] = None) -> None:
    """Write one sample's pair, camera_infos and ground truth, all at ``stamp`` (ns).

    With ``compressed`` ('jpeg' or 'png') the pair goes to ``<image topic>/compressed`` as
    image_transport's compressed plugin publishes it, instead of raw rgb8.
    """
    sec, nanosec = divmod(stamp, 1_000_000_000)
    left_header, right_header = header(sec, nanosec, LEFT_FRAME), header(sec, nanosec, RIGHT_FRAME)
    left_info = camera_info(left_header, sample, right=False)
    right_info = camera_info(right_header, sample, right=True)
    for topic, image_header, rgb in ((LEFT_IMAGE, left_header, sample.left_rgb),
                                     (RIGHT_IMAGE, right_header, sample.right_rgb)):
        if compressed is None:
            bag.write(topic, stamp, image_message(image_header, rgb, "rgb8"))
        else:
            bag.write(f"{topic}/compressed", stamp,
                      compressed_image_message(image_header, rgb, compressed))
    bag.write(LEFT_INFO, stamp, left_info)
    bag.write(RIGHT_INFO, stamp, right_info)
    bag.write(GT_SCENE, stamp, message_class("std_msgs/msg/String")(data=sample.name))
    if sample.disparity is not None:
        camera = StereoCamera.from_camera_infos(left_info, right_info)
        bag.write(GT_DISPARITY, stamp, disparity_image(
            left_header, sample.disparity, camera, ground_truth_range(sample.disparity)))
    if sample.nonocc is not None:
        mask = np.where(sample.nonocc, np.uint8(255), np.uint8(0))
        bag.write(GT_NONOCC, stamp, image_message(left_header, mask, "mono8"))


def write_bag(samples: Iterable[StereoSample], output_bag, storage: str = DEFAULT_STORAGE,
              start_ns: int = DEFAULT_START_S * 1_000_000_000, rate_hz: float = DEFAULT_RATE_HZ,
              total=None, compressed: Optional[str] = None) -> int:
    """Write ``samples`` as consecutive frames into a new bag; return how many were written."""
    period_ns = int(round(1e9 / rate_hz))
    written = 0
    with BagWriter(output_bag, storage) as bag:
        for index, sample in enumerate(tqdm(samples, total=total, unit="pair",
                                            desc="dataset_to_bag", disable=None)):
            write_sample(bag, sample, start_ns + index * period_ns, compressed)
            written += 1
    return written


def build_parser() -> argparse.ArgumentParser:
    """Describe the command line."""
    parser = argparse.ArgumentParser(
        prog="dataset_to_bag", description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("format", choices=FORMATS, help="dataset layout")
    parser.add_argument("path", help="dataset root (every scene) or one scene folder")
    parser.add_argument("output_bag", help="new rosbag2 folder to create")
    parser.add_argument("--storage", choices=tuple(STORAGES), default=DEFAULT_STORAGE,
                        help="rosbag2 storage plugin")
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                        help="frames per second of the synthetic stamps")
    parser.add_argument("--start-time", type=float, default=DEFAULT_START_S,
                        help="stamp of the first frame, seconds since the epoch")
    parser.add_argument("--limit", type=int, default=None, help="write at most N samples")
    parser.add_argument("--compressed", choices=COMPRESSED_CODECS, default=None,
                        help="write the images as CompressedImage on <topic>/compressed")
    return parser


def main(argv=None) -> int:
    """Entry point of the ``dataset_to_bag`` executable."""
    args = build_parser().parse_args(argv)
    if not args.rate > 0:
        print("dataset_to_bag: --rate must be > 0", file=sys.stderr)
        return 2
    try:
        scenes = find_scenes(args.format, args.path)[:args.limit]
        written = write_bag((scene.load() for scene in scenes), args.output_bag, args.storage,
                            int(args.start_time * 1e9), args.rate, total=len(scenes),
                            compressed=args.compressed)
    except (DatasetError, BagError, ValueError) as error:
        print(f"dataset_to_bag: {error}", file=sys.stderr)
        return 1
    print(f"dataset_to_bag: wrote {written} {args.format} pairs to {args.output_bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
