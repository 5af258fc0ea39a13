"""Score checkpoints side by side on the same held-out synthetic scenes, to pick one to ship.

``python -m wave_stereo_ros.tools.select_checkpoint A.pth B.pth --scenes 32 --crop 192 384``

The selection rule for the bundled weights: candidates are compared here, on scenes no
training run draws (the validation seed), at the iterations they will run at (the engine's
default, or a profile's with ``--iterations``), before any real pair is scored; the real
Motorcycle pair is scored once, for the one chosen.
"""

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import torch

from ..model import CheckpointError, model_from_checkpoint
from ..settings import DEFAULTS, SETTINGS, argument_type
from ..training.train import validate

SELECTION_SEED = 1000
"""The scenes of every comparison; validation adds the offset that keeps them out of training."""


def score(checkpoint: Path, scenes: int, crop, device: torch.device,
          iterations: int = DEFAULTS["iterations"]):
    """Return EPE, bad-1 and bad-3 of `checkpoint` on the selection scenes."""
    model, _ = model_from_checkpoint(checkpoint)
    model.float().to(device)
    return validate(model, SimpleNamespace(val_samples=scenes, seed=SELECTION_SEED), device,
                    tuple(crop), iterations)


def main(argv=None) -> int:
    """Print one row per checkpoint and name the best by bad-3."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--scenes", type=int, default=32)
    parser.add_argument("--crop", type=int, nargs=2, default=(192, 384), metavar=("H", "W"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--iterations", type=argument_type(SETTINGS["iterations"]),
                        default=DEFAULTS["iterations"],
                        help="GRU iterations the candidates run at")
    args = parser.parse_args(argv)
    rows = {}
    try:
        for checkpoint in args.checkpoints:
            rows[checkpoint] = score(checkpoint, args.scenes, args.crop,
                                     torch.device(args.device), args.iterations)
            metrics = rows[checkpoint]
            print(f"{checkpoint}: EPE {metrics['epe']:.2f} px, bad-1 {metrics['bad1']:.1f} %, "
                  f"bad-3 {metrics['bad3']:.1f} %", flush=True)
    except (CheckpointError, OSError) as exc:
        print(f"select_checkpoint: error: {exc}", file=sys.stderr)
        return 1
    best = min(rows, key=lambda path: rows[path]["bad3"])
    print(f"best on {args.scenes} held-out {args.crop[0]}x{args.crop[1]} scenes at "
          f"{args.iterations} iterations: {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
