"""Every backend and precision against torch fp32 on the shared parity fixture.

``python -m wave_stereo_ros.tools.parity_check [CONFIG ...]`` runs the fixture's seeded
weights (docs/testing.md, "Parity with the authors' implementation") on its 160×320
Motorcycle pair, 8 iterations, and prints per configuration
(``backend[/backend_device]:precision``) the agreement with torch fp32 and with the
release's own output: % of pixels within 0.01 px (the fp32 bar is 99.9 %), within 1 px, and
max/mean |Δ|. A precision this CPU's runtime does not report is listed as not available
here; a configuration that fails otherwise is listed with its error.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from ..inference.capabilities import unavailable
from ..settings import DEFAULTS
from .backend_benchmark import agreement, parse_config

FIXTURE = Path(__file__).resolve().parents[2] / "test" / "data" / "parity_motorcycle_160x320.npz"


def parse_args(argv=None):
    """Read the command-line options."""
    parser = argparse.ArgumentParser(prog="python -m wave_stereo_ros.tools.parity_check",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="*", default=["torch:fp32", "torch:bf16",
                                                       "onnxruntime:fp32", "openvino:fp32",
                                                       "openvino:bf16"])
    parser.add_argument("--fixture", default=str(FIXTURE))
    parser.add_argument("--device", default=DEFAULTS["device"],
                        help="torch device of the torch rows")
    parser.add_argument("--cache-dir", default=None)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    """Print the agreement table; exit 1 if an fp32 configuration misses the 99.9 % bar."""
    from ..inference.engine import StereoEngine
    from ..model import WaveStereo, fill_deterministic

    args = parse_args(argv)
    fixture = dict(np.load(args.fixture))
    model = fill_deterministic(WaveStereo(), int(fixture["seed"])).eval()
    pair = fixture["left_rgb"], fixture["right_rgb"]
    reference = StereoEngine.from_model(model, device=args.device, backend="torch",
                                         precision="fp32").infer(*pair)
    release = fixture["disp_consistency_guided_it8"]
    print(f"parity fixture 160x320, 8 iterations; torch fp32 on {reference.device}")
    print("| config | device | vs torch fp32: ≤0.01 px % | ≤1 px % | max|Δ| | mean|Δ| "
          "| vs release: ≤0.01 px % |")
    print("|---|---|---|---|---|---|---|")
    missed = False
    for config in args.configs:
        settings = parse_config(config)
        device = args.device if settings["backend"] == "torch" else "cpu"
        missing = unavailable(**settings)
        if missing:
            print(f"| {config} | not available here: {missing} ||||||")
            continue
        try:
            engine = StereoEngine.from_model(model, device=device, cache_dir=args.cache_dir,
                                             **settings)
            result = engine.infer(*pair)
        except (ValueError, RuntimeError) as error:
            print(f"| {config} | not run: {str(error).splitlines()[0][:120]} ||||||")
            continue
        ours = agreement(result.disparity, reference.disparity)
        within = 100 * float((np.abs(result.disparity - reference.disparity) <= 0.01).mean())
        versus_release = 100 * float((np.abs(result.disparity - release) <= 0.01).mean())
        missed |= settings["precision"] == "fp32" and within < 99.9
        print(f"| {config} | {result.device} | {within:.3f} | {ours['within_1']:.2f} | "
              f"{ours['max']:.3g} | {ours['mean']:.3g} | {versus_release:.3f} |")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
