"""Export one ONNX model and check it (``ros2 run wave_stereo_ros export``).

The command half of :mod:`wave_stereo_ros.inference.export`: it loads the weights, writes
``MODEL.onnx`` and ``MODEL.json`` there, and records the agreement with torch on the bundled
Motorcycle pair, which lives in the offline layer and so is read here, above the library.
"""

import argparse
import json
import sys
from typing import Tuple

from ..inference.engine import load_network
from ..inference.errors import WeightsError
from ..inference.export import (
    OPSET,
    NetworkSettings,
    compare_with_torch,
    export_onnx,
    file_sha256,
    metadata_path,
)
from ..settings import SETTINGS, add_arguments


def fixed_pair(height: int, width: int):
    """Return the bundled Motorcycle pair resized (area) to the export size: the check input."""
    import cv2

    from ..offline.sample import load_motorcycle

    sample = load_motorcycle()
    return tuple(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
                 for image in (sample.left_rgb, sample.right_rgb))


def parse_size(text: str) -> Tuple[int, int]:
    """``HxW`` → (H, W)."""
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be HxW, e.g. 384x640, got {text!r}")
    return height, width


def parse_args(argv=None):
    """Read the command-line options."""
    parser = argparse.ArgumentParser(prog="export", description=__doc__.splitlines()[0])
    parser.add_argument("output", help="ONNX file to write (MODEL.json is written beside it)")
    parser.add_argument("--size", type=parse_size, default=(384, 640),
                        help="network input HxW, multiples of 32 (default 384x640)")
    add_arguments(parser, [SETTINGS[name] for name in (
        "weights", "iterations", "pgcp_every", "upsample_mode")])
    parser.add_argument("--opset", type=int, default=OPSET)
    parser.add_argument("--float-inputs", action="store_true",
                        help="take normalised float 1x3xHxW inputs instead of uint8 RGB")
    parser.add_argument("--no-check", action="store_true",
                        help="skip the agreement check with torch on Motorcycle")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    """Export one model, check it, report its agreement with torch."""
    args = parse_args(argv)
    try:
        settings = NetworkSettings(*args.size, args.iterations, args.pgcp_every,
                                  args.upsample_mode, not args.float_inputs, args.opset)
        model, weights_path = load_network(args.weights, allow_random_weights=False)
    except (ValueError, WeightsError) as error:
        print(f"export: {error}", file=sys.stderr)
        return 2
    info = export_onnx(model, args.output, settings, file_sha256(weights_path),
                       weights=str(weights_path), weights_sha256_of="file")
    print(f"wrote {args.output} and {metadata_path(args.output)} (opset {settings.opset}, "
          f"{settings.height}x{settings.width}, {settings.iterations} iterations); "
          f"onnx.checker passed")
    if not args.no_check:
        agreement = compare_with_torch(model, args.output, settings,
                                       *fixed_pair(settings.height, settings.width))
        info["agreement_with_torch"] = agreement
        metadata_path(args.output).write_text(json.dumps(info, indent=2) + "\n")
        for name, stats in agreement.items():
            print(f"  {name}: max |Δ| {stats['max_abs']:.2e}, mean |Δ| {stats['mean_abs']:.2e}, "
                  f"{100 * stats['within_0.01']:.3f}% within 0.01 (ONNX Runtime CPU vs torch, "
                  f"Motorcycle)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
