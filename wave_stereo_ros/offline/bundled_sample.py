"""``evaluate --bundled-sample``: the network and OpenCV StereoSGBM side by side on Motorcycle.

Its own module, apart from bag scoring, and one that loads torch only when it runs, so that
``evaluate --help`` and bag scoring never pay for the engine.
"""

import json
import sys
from pathlib import Path

from ..settings import DEFAULTS, ENGINE, SETTINGS, add_arguments, argument_type, chosen
from .parameters_file import add_parameters_file_argument

_OWN = ("iterations",)
"""Engine settings this group words itself: several iteration counts, one row each."""


def add_sample_arguments(parser) -> None:
    """Add the ``bundled sample`` group of flags to ``parser``."""
    sample = parser.add_argument_group(
        "bundled sample", "--bundled-sample scores the network and OpenCV StereoSGBM side by "
        "side on the bundled Motorcycle pair (500x741, every pixel with ground truth, holes "
        "scored as disparity 0) instead of a results bag")
    sample.add_argument("--bundled-sample", action="store_true")
    sample.add_argument("--iterations", type=argument_type(SETTINGS["iterations"]), nargs="+",
                        default=[DEFAULTS["iterations"]],
                        help="GRU iterations at inference (several: one row each)")
    add_arguments(sample, ENGINE, skip=_OWN)  # --weights: the checkpoint to score
    add_parameters_file_argument(sample)
    sample.add_argument("--json", type=Path, default=None, help="also write the scores here")


def compare_on_bundled_sample(args) -> int:
    """Print (and optionally save) the network-vs-SGBM table on the bundled pair."""
    from .sgbm_comparison import compare, format_table

    try:
        scores = compare(args.weights, args.iterations,
                         **chosen(args, ENGINE, skip=_OWN + ("weights",)))
    except (ValueError, RuntimeError) as error:
        print(f"evaluate: {error}", file=sys.stderr)
        return 1
    first = scores["wave_stereo"][0]
    print(f"evaluate: engine on {first['device']} ({first['precision']})"
          + (f" [{first['runtime_choice']}]" if first["runtime_choice"] else ""), file=sys.stderr)
    print("Middlebury 2014 Motorcycle, 500x741, all pixels with ground truth, holes = 0")
    print(format_table(scores))
    if args.json is not None:
        args.json.write_text(json.dumps(scores, indent=2) + "\n")
    return 0
