"""Average the weights of one run's checkpoints (stochastic weight averaging) into one file.

``python -m wave_stereo_ros.tools.average_checkpoints runs/next/step_002600.pth
runs/next/step_002800.pth runs/next/last.pth --out runs/next/averaged.pth``

Checkpoints from the low-learning-rate end of one schedule lie around one minimum, and their
mean often generalises better than any one of them (Izmailov et al., UAI 2018). The result
keeps the last input's run record (arguments, lineage, step, wall time) and adds
``averaged_steps``, so ``select_checkpoint`` compares it with its inputs by the same rule and
``export_default`` ships it like any checkpoint. BatchNorm statistics are averaged too.
"""

import argparse
import sys
from pathlib import Path
from typing import List, Optional, Sequence

from torch.optim.swa_utils import AveragedModel

from ..model import CheckpointError, model_from_checkpoint, save_checkpoint

RUN_RECORD = ("args", "lineage", "step", "wall_seconds", "world_size")
"""What export_default reads from a run checkpoint; the optimiser state is not averaged."""


def average_checkpoints(paths: Sequence[Path], out: Path) -> List[int]:
    """Write the mean of the checkpoints' weights to ``out``; return the steps averaged."""
    averaged, first, steps, meta = None, None, [], {}
    for path in paths:
        model, meta = model_from_checkpoint(path)
        if averaged is None:
            averaged, first = AveragedModel(model, use_buffers=True), (path, model.config)
        elif model.config.to_dict() != first[1].to_dict():
            raise ValueError(f"{path} holds another architecture than {first[0]} (variant "
                             f"{model.config.variant} against {first[1].variant}); average "
                             f"checkpoints of one run")
        averaged.update_parameters(model)
        steps.append(int(meta.get("step", 0)))
    if averaged is None:
        raise ValueError("no checkpoints to average")
    save_checkpoint(out, averaged.module, averaged_steps=steps,
                    **{key: meta[key] for key in RUN_RECORD if key in meta})
    return steps


def main(argv: Optional[List[str]] = None) -> int:
    """Average the given checkpoints and say which steps went in."""
    parser = argparse.ArgumentParser(prog="python -m wave_stereo_ros.tools.average_checkpoints",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", type=Path, nargs="+",
                        help="checkpoints of one run, oldest first; the last one's run record "
                             "is kept")
    parser.add_argument("--out", type=Path, required=True, help="the averaged checkpoint")
    args = parser.parse_args(argv)
    try:
        steps = average_checkpoints(args.checkpoints, args.out)
    except (ValueError, CheckpointError) as exc:
        print(f"average_checkpoints: error: {exc}", file=sys.stderr)
        return 1
    print(f"average_checkpoints: wrote {args.out}, the mean of {len(steps)} checkpoints (steps "
          f"{', '.join(map(str, steps))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
