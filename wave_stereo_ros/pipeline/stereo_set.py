"""One synchronized stereo set (two images, two camera_infos) into engine inputs and back."""

import threading
import time
from concurrent.futures import Executor
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Mapping, Optional

import numpy as np

from ..settings import DEFAULTS, TOPICS
from . import outputs
from .camera_model import StereoCamera
from .errors import ENCODING, IMAGE_SIZE, InputError
from .image_codec import decode_image


def decode_stereo_set(left_image, right_image, left_info, right_info):
    """Return (left RGB, right RGB, StereoCamera), refusing inconsistent sets with InputError."""
    left_encoding = getattr(left_image, 'encoding', 'compressed')
    right_encoding = getattr(right_image, 'encoding', 'compressed')
    if left_encoding != right_encoding:
        raise InputError(
            f'left image is {left_encoding!r} but right is {right_encoding!r}; '
            'publish both rectified images in the same encoding', ENCODING)
    left = decode_image(left_image, 'left')
    right = decode_image(right_image, 'right')
    if left.shape != right.shape:
        raise InputError(
            f'left image is {left.shape[1]}x{left.shape[0]} but right is '
            f'{right.shape[1]}x{right.shape[0]}; rectify both to the same size', IMAGE_SIZE)
    camera = StereoCamera.from_camera_infos(left_info, right_info)
    camera.check_image_size(left.shape[1], left.shape[0])
    return left, right, camera


def thresholded_disparity(result, confidence_threshold: float) -> np.ndarray:
    """Return the engine's disparity with pixels below `confidence_threshold` set to NaN."""
    if confidence_threshold <= 0.0:
        return result.disparity
    return np.where(result.confidence >= confidence_threshold, result.disparity,
                    np.float32(np.nan))


def _setting(name: str):
    """Declare a field that is setting ``name``: its default is the setting's."""
    return field(default=DEFAULTS[name], metadata={'setting': name})


@dataclass(frozen=True)
class OutputSettings:
    """Which messages one frame produces, and how: the node's parameters or replay's options.

    The fields named after a setting default to it (wave_stereo_ros.settings); ``depth``,
    ``color`` and ``confidence`` say whether to build those messages at all (the node: while
    they have subscribers).
    """

    max_disparity: float = _setting('max_disparity')
    confidence_threshold: float = _setting('confidence_threshold')
    point_cloud: bool = _setting('publish_point_cloud')
    point_cloud_color: bool = _setting('point_cloud.use_color')
    min_depth: float = _setting('point_cloud.min_depth')
    max_depth: float = _setting('point_cloud.max_depth')
    decimation: int = _setting('point_cloud.decimation')
    depth: bool = False
    depth_encoding: str = _setting('depth.encoding')
    color: bool = False
    confidence: bool = False

    @classmethod
    def from_settings(cls, values: Mapping[str, Any], **others) -> 'OutputSettings':
        """Build from values keyed by setting name (the node's parameters, a tool's flags).

        Settings missing from ``values`` keep their defaults; ``others`` are fields by their
        own names, and win over ``values``.
        """
        named = {f.name: values[f.metadata['setting']] for f in fields(cls)
                 if f.metadata.get('setting') in values}
        return cls(**{**named, **others})


def emit_frame_outputs(emit: Callable[[str, object], None], msg_header, result, left_rgb,
                       left_info, camera, settings: OutputSettings, *, started: float,
                       decode_ms: float, dropped_frames: int,
                       pool: Optional[Executor] = None) -> None:
    """Build one inferred frame's messages and hand each to ``emit(name, message)`` at once.

    Names are the node's relative topics (settings.TOPICS): 'disparity', 'depth',
    'depth/camera_info' (a copy of ``left_info``), 'points2', 'disparity/color', 'confidence'
    and 'inference_info'. The disparity goes before the point cloud, so its consumers need
    not wait for it; inference_info goes last, because it reports the total time since
    ``started`` (a time.perf_counter() value).

    With a ``pool`` (``emit`` must then be thread-safe), its thread builds every other band
    of the disparity, depth and color planes (outputs.FramePlanes) while this one builds
    the rest; then it builds and emits the cloud while this thread emits the disparity,
    depth, color and confidence images. NumPy, OpenCV and the node's publishing release
    the interpreter lock, so the halves run on two cores. The cloud, the largest message
    (14.7 MB at 720p; its build time is in docs/performance.md), has its thread to itself.
    """
    planes = outputs.FramePlanes(
        thresholded_disparity(result, settings.confidence_threshold),
        outputs.DisparityRange(0.0, float(settings.max_disparity)), camera,
        depth=settings.depth, color=settings.color, point_cloud=settings.point_cloud,
        rgb=left_rgb if settings.point_cloud_color else None, decimation=settings.decimation,
        min_depth=settings.min_depth, max_depth=settings.max_depth,
        confidence=result.confidence if settings.confidence else None)
    planes.build(pool)
    disparity_emitted = threading.Event()

    def emit_cloud() -> float:
        """Build the cloud and emit it once the disparity is out; return its milliseconds."""
        cloud_started = time.perf_counter()
        planes.build_cloud()
        message = planes.cloud_message(msg_header)
        disparity_emitted.wait()
        emit(TOPICS.points, message)
        return (time.perf_counter() - cloud_started) * 1e3

    cloud = None  # a future on the pool
    if pool is not None and settings.point_cloud:
        cloud = pool.submit(emit_cloud)
    try:
        emit(TOPICS.disparity, planes.disparity_message(msg_header))
    finally:  # a failed disparity must not leave the cloud waiting
        disparity_emitted.set()
    if settings.depth:
        emit(TOPICS.depth,
             outputs.depth_image(msg_header, planes.depth, settings.depth_encoding))
        emit(TOPICS.depth_info, outputs.camera_info_copy(msg_header, left_info))
    point_cloud_ms = 0.0
    if cloud is None and settings.point_cloud:
        point_cloud_ms = emit_cloud()
    if settings.color:
        emit(TOPICS.disparity_color, planes.color_message(msg_header))
    if settings.confidence:
        emit(TOPICS.confidence, planes.confidence_message(msg_header))
    if cloud is not None:
        point_cloud_ms = cloud.result()
    emit(TOPICS.inference_info, outputs.inference_info(
        msg_header, result, decode_ms=decode_ms, point_cloud_ms=point_cloud_ms,
        total_ms=(time.perf_counter() - started) * 1e3, dropped_frames=dropped_frames))
