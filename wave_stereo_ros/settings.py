"""Every setting the node's parameters and the tools' flags share, written once (stdlib only).

A :class:`Setting` has a name (the stereo_node parameter's), a default, a one-line help, and
either ``choices`` or a numeric ``limits`` range, inclusive. ``ros/parameters.py`` turns the
records into ROS parameter descriptors; the command-line tools turn them into argparse groups
with :func:`add_arguments` and read them back with :func:`chosen`. The module imports nothing
of the package, so reading a default never loads torch or rclpy.
"""

import argparse
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

BACKENDS = ("torch", "onnxruntime", "openvino")
SCALE_UPSAMPLINGS = ("bilinear", "guided")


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

    def problem(self, value) -> Optional[str]:
        """Say why ``value`` is not allowed, or return None."""
        if self.choices:
            return choice_problem(self.name, self.choices, value)
        if self.limits is not None and not self.limits[0] <= value <= self.limits[1]:
            return (f"{self.name} must be in {self.limits[0]:g}..{self.limits[1]:g}, "
                    f"got {value!r}")
        return None


def choice_problem(name: str, choices: Sequence[str], value) -> Optional[str]:
    """Say why ``value`` is not one of ``choices``, or return None (node and tools alike)."""
    if value in choices:
        return None
    return f"{name} must be one of {', '.join(choices)}, got {value!r}"


ENGINE = (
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
            "Final upsampling: consistency_guided or standard.",
            choices=("consistency_guided", "standard")),
    Setting("network_scale", 1.0, "Run the network on the pair scaled by s (0 < s <= 1) "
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
            "stall synchronisation.", limits=(0.001, 86400.0)),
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
            "invalid, or 16UC1 in millimetres, 0 = invalid.", choices=("32FC1", "16UC1")),
    Setting("confidence_threshold", 0.0,
            "Pixels whose confidence is below this are published as invalid.",
            limits=(0.0, 1.0)),
)
"""What the published messages contain, live and in replay_bag."""

DEFAULTS: Dict[str, Any] = {s.name: s.default for s in ENGINE + SYNC + OUTPUT}
RUNTIME_ENGINE_SETTINGS = tuple(s.name for s in ENGINE if s.runtime)


def _parser_type(setting: Setting):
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
    """Add one flag per setting (but those named in ``skip``) to an argparse parser or group."""
    for setting in settings:
        if setting.name in skip:
            continue
        group.add_argument(setting.flag, type=_parser_type(setting), default=setting.default,
                           choices=setting.choices or None, help=setting.help)


def chosen(args: argparse.Namespace, settings: Sequence[Setting],
           skip: Sequence[str] = ()) -> Dict[str, Any]:
    """Return the parsed values of :func:`add_arguments`'s flags, keyed by setting name."""
    return {s.name: getattr(args, s.dest) for s in settings if s.name not in skip}
