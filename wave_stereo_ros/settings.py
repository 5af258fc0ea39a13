"""Every setting the node's parameters and the tools' flags share, written once (stdlib only).

A :class:`Setting` has a name (the stereo_node parameter's), a default, a one-line help, and
either ``choices`` or a numeric ``limits`` range, inclusive. ``ros/parameters.py`` turns the
records into ROS parameter descriptors; the command-line tools turn them into argparse groups
with :func:`add_arguments` and read them back with :func:`chosen`; the engine and the model
check values with :func:`check`. Each tuple of choices is defined here once, and so are the
node's topic names (:data:`TOPICS`, :func:`absolute_topic`). The module imports nothing of
the package, so reading a default never loads torch or rclpy.
"""

import argparse
import numbers
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

BACKENDS = ("torch", "onnxruntime", "openvino")
SCALE_UPSAMPLINGS = ("bilinear", "guided")
UPSAMPLE_MODES = ("consistency_guided", "standard")
"""The network's final upsampling (WaveStereoConfig.context_upsample_mode)."""
DEPTH_ENCODINGS = ("32FC1", "16UC1")
"""REP 118 depth images: metres as float with NaN invalid, or millimetres with 0 invalid."""
IMAGE_TRANSPORTS = ("raw", "compressed")
WEIGHT_NAMES = ("default", "compact")
"""Names of the weight files shipped in wave_stereo_ros/weights (``NAME.pth``)."""


@dataclass(frozen=True)
class Setting:
    """One setting: its default, help text and allowed values.

    ``runtime``: an engine setting that ``StereoEngine.configure`` may change between frames;
    the others are fixed when the engine is built.
    """

    name: str
    default: Any
    help: str
    runtime: bool = True
    choices: Tuple[str, ...] = ()
    limits: Optional[Tuple[float, float]] = None

    @property
    def flag(self) -> str:
        """Return the command-line flag: ``point_cloud.max_depth`` is ``--max-depth``."""
        name = self.name.removeprefix("point_cloud.")
        return "--" + name.replace(".", "-").replace("_", "-")

    @property
    def dest(self) -> str:
        """Return the argparse attribute of :attr:`flag`."""
        return self.flag[2:].replace("-", "_")

    def problem(self, value, label: Optional[str] = None) -> Optional[str]:
        """Say why ``value`` is not allowed, or return None.

        The text names the setting, or ``label`` where the caller knows it by another name
        (a model config field). A value outside ``limits`` includes anything not a number.
        """
        name = label or self.name
        if self.choices:
            return choice_problem(name, self.choices, value)
        if self.limits is not None and (isinstance(value, bool)
                                        or not isinstance(value, numbers.Real)
                                        or not self.limits[0] <= value <= self.limits[1]):
            return f"{name} must be in {self.limits[0]:g}..{self.limits[1]:g}, got {value!r}"
        return None


def choice_problem(name: str, choices: Sequence[str], value) -> Optional[str]:
    """Say why ``value`` is not one of ``choices``, or return None (node and tools alike)."""
    if value in choices:
        return None
    return f"{name} must be one of {', '.join(choices)}, got {value!r}"


ENGINE = (
    Setting("weights", "", "Checkpoint path (.pth), or a bundled set by name: "
            f"{WEIGHT_NAMES[0]} (also empty) or {WEIGHT_NAMES[1]} (the CPU-sized "
            "variant).", False),
    Setting("device", "auto", "torch backend: auto, cpu, cuda or cuda:N "
            "(other backends pre/post-process on the CPU).", False),
    Setting("precision", "auto", "auto (the fastest this machine reports: bf16 on a CUDA GPU "
            "that has it and on CPUs whose OpenVINO reports BF16, else fp32), fp32, fp16 (CUDA, "
            "TensorRT, OpenVINO GPU/NPU) or bf16 (CPU; torch, OpenVINO).", False,
            ("auto", "fp32", "fp16", "bf16")),
    Setting("backend", "auto", "Inference runtime: auto (torch on a CUDA GPU, else OpenVINO "
            "on the CPU), torch, onnxruntime or openvino.", False, ("auto",) + BACKENDS),
    Setting("backend_device", "", "Device of the onnxruntime/openvino backend: "
            "onnxruntime cpu, cuda[:N] or tensorrt[:N]; openvino CPU, GPU[.N] or NPU; "
            "empty = cpu / CPU.", False),
    Setting("iterations", 8, "Refinement iterations per frame (the paper uses 8).",
            limits=(1, 32)),
    Setting("max_disparity", 192, "Largest disparity in input pixels; above 192 the "
            "input is scaled down.", limits=(16, 1024)),
    Setting("pgcp_every", 3, "Inject PGCP global context every K iterations; 0 = off.",
            limits=(0, 32)),
    Setting("upsample_mode", "consistency_guided",
            "Final upsampling: consistency_guided or standard.", choices=UPSAMPLE_MODES),
    Setting("network_scale", 1.0, "Run the network on the pair scaled by s (0.05 <= s <= 1) "
            "and bring the disparity back x1/s.", limits=(0.05, 1.0)),
    Setting("scale_upsampling", "bilinear", "How a scaled-down disparity returns to the "
            "camera size: bilinear, or guided (edge-aware, by the left image).",
            choices=SCALE_UPSAMPLINGS),
)
"""The inference engine's settings (StereoEngine's keyword arguments)."""

SYNC = (
    Setting("slop", 0.01, "Largest stamp spread of an approximate set, in seconds.",
            limits=(0.0001, 1.0)),
    Setting("queue_size", 10, "Messages kept per input while waiting for partners.",
            limits=(1, 100)),
    Setting("future_stamp_tolerance", 1.0, "Inputs stamped more than this many seconds "
            "ahead of the clock (a bag's log time offline) are rejected, so they cannot "
            "stall synchronization.", limits=(0.001, 86400.0)),
)
"""How inputs are paired, live and in replay_bag."""

OUTPUT = (
    Setting("point_cloud.min_depth", 0.0, "Points nearer than this (m) become NaN.",
            limits=(0.0, 1000.0)),
    Setting("point_cloud.max_depth", 100.0, "Points farther than this (m) become NaN.",
            limits=(0.0, 1000.0)),
    Setting("point_cloud.decimation", 1, "Keep every N-th row and column in the cloud.",
            limits=(1, 16)),
    Setting("depth.encoding", "32FC1", "Depth image (REP 118): 32FC1 in metres, NaN = "
            "invalid, or 16UC1 in millimetres, 0 = invalid.", choices=DEPTH_ENCODINGS),
    Setting("confidence_threshold", 0.0,
            "Pixels whose confidence is below this are published as invalid.",
            limits=(0.0, 1.0)),
)
"""What the published messages contain, live and in replay_bag."""

NODE = (
    Setting("engine_failures_before_rebuild", 3, "Failed inferences in a row after which "
            "/diagnostics reports ERROR and the engine is rebuilt with the same settings.",
            limits=(1, 1000)),
    Setting("warmup_width", 0, "Camera width (with warmup_height) to export and compile the "
            "network for at start-up and after each engine build, so that no camera frame "
            "waits for it; 0: the first frame of each size does it.", limits=(0, 8192)),
    Setting("warmup_height", 0, "Camera height for the warm-up (see warmup_width); 0: none.",
            limits=(0, 8192)),
    Setting("approximate_sync", False,
            "Pair inputs whose stamps differ by less than slop instead of exactly."),
    Setting("reliable_qos", False,
            "Subscribe reliably (needed for bag playback) instead of SensorData QoS."),
    Setting("image_transport", "raw", "Subscribe to raw images, or to <image topic>"
            "/compressed (jpeg/png from image_transport's compressed plugin).",
            choices=IMAGE_TRANSPORTS),
    Setting("publish_point_cloud", True, "Publish points2 while it has subscribers."),
    Setting("point_cloud.use_color", True, "Add the packed rgb field from the left image."),
)
"""The parameters only stereo_node has (replay_bag has flags of its own for some)."""

SETTINGS: Dict[str, Setting] = {s.name: s for s in ENGINE + SYNC + OUTPUT + NODE}
DEFAULTS: Dict[str, Any] = {name: s.default for name, s in SETTINGS.items()}
RUNTIME_ENGINE_SETTINGS = tuple(s.name for s in ENGINE if s.runtime)


def check(name: str, value, label: Optional[str] = None) -> None:
    """Raise ValueError with :meth:`Setting.problem`'s text if setting ``name`` refuses it."""
    problem = SETTINGS[name].problem(value, label)
    if problem:
        raise ValueError(problem)


NODE_NAME = "stereo_node"
NAMESPACE = "/stereo"
"""The node's namespace in launch/stereo.launch.py, and where the offline tools put topics."""


@dataclass(frozen=True)
class Topics:
    """stereo_node's topic names, relative to its namespace.

    ``inference_info`` is private (``~/inference_info``): it resolves under the node's name,
    as :func:`absolute_topic` does. The pipeline emits each output under its name here.
    """

    left_image: str = "left/image_rect"
    right_image: str = "right/image_rect"
    left_info: str = "left/camera_info"
    right_info: str = "right/camera_info"
    disparity: str = "disparity"
    depth: str = "depth"
    depth_info: str = "depth/camera_info"
    points: str = "points2"
    disparity_color: str = "disparity/color"
    confidence: str = "confidence"
    inference_info: str = "inference_info"

    @property
    def inputs(self) -> Tuple[str, str, str, str]:
        """Return the four synchronized inputs in the synchronizer's order."""
        return (self.left_image, self.right_image, self.left_info, self.right_info)

    @property
    def outputs(self) -> Tuple[str, ...]:
        """Return every output as the node declares them (the private inference_info last)."""
        return (self.disparity, self.depth, self.depth_info, self.points,
                self.disparity_color, self.confidence, self.inference_info)


TOPICS = Topics()


def absolute_topic(name: str, namespace: str = NAMESPACE) -> str:
    """Return where the node in ``namespace`` has topic ``name`` (one of :data:`TOPICS`').

    ``absolute_topic("disparity")`` is ``/stereo/disparity``; the private inference_info is
    ``/stereo/stereo_node/inference_info``. Other names are joined to the namespace as given.
    """
    private = f"{NODE_NAME}/" if name == TOPICS.inference_info else ""
    return f"{namespace.rstrip('/')}/{private}{name}"


def argument_type(setting: Setting):
    """Make an argparse type that converts like the default and enforces the limits."""
    convert = type(setting.default)

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {convert.__name__}, got {text!r}") from None
        problem = setting.problem(value)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    parse.__name__ = convert.__name__
    return parse


def add_arguments(group, settings: Sequence[Setting], skip: Sequence[str] = ()) -> None:
    """Add one flag per setting (but those named in ``skip``) to an argparse parser or group.

    Switches (a bool default) are not for here: each tool words its own, e.g. ``--no-depth``.
    """
    for setting in settings:
        if setting.name in skip:
            continue
        if isinstance(setting.default, bool):
            raise TypeError(f"{setting.name} is a switch: give it a store_true/false flag")
        group.add_argument(setting.flag, type=argument_type(setting), default=setting.default,
                           choices=setting.choices or None, help=setting.help)


def chosen(args: argparse.Namespace, settings: Sequence[Setting],
           skip: Sequence[str] = ()) -> Dict[str, Any]:
    """Return the parsed values of :func:`add_arguments`'s flags, keyed by setting name."""
    return {s.name: getattr(args, s.dest) for s in settings if s.name not in skip}
