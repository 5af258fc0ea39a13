"""Time training steps in fp32 and in bf16 autocast side by side on this CPU.

``python -m wave_stereo_ros.tools.step_benchmark --crop 128 256 --batch-size 2 --steps 6``

Both precisions run the training loop's own :func:`~.train.train_step` (forward, fp32
sequence loss, backward, clipping, AdamW, OneCycle) on the same synthetic batch, each with
its own copy of one randomly initialised network. After the warm-up steps they alternate,
so load from other processes hits both alike. The numbers are printed, never asserted:
whether bf16 pays depends on the CPU (AVX512-BF16 or AMX run it natively, older CPUs emulate
it).
"""

import argparse
import statistics
import sys
import time

import torch

from ..inference.capabilities import torch_bf16_note
from ..machine import cpu_name
from ..model import WaveStereo, WaveStereoConfig
from ..training.data import synthetic_batch
from ..training.train import build_optimiser, build_parser, train_step

PRECISIONS = ("fp32", "bf16")


def parse_args(argv=None):
    """Read the command-line options."""
    p = argparse.ArgumentParser(prog="python -m wave_stereo_ros.tools.step_benchmark",
                                description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--crop", type=int, nargs=2, default=(128, 256), metavar=("H", "W"))
    p.add_argument("--batch-size", type=int, default=2)
    p.add_argument("--train-iters", type=int, default=4,
                   help="GRU iterations per step (the bundled weights' phases used 4)")
    p.add_argument("--steps", type=int, default=6, help="timed steps per precision")
    p.add_argument("--warmup", type=int, default=2, help="untimed steps per precision first")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if min(args.batch_size, args.train_iters, args.steps) < 1 or args.warmup < 0:
        p.error("--batch-size, --train-iters and --steps must be >= 1, --warmup >= 0")
    return args


def main(argv=None) -> int:
    """Run the comparison and print the medians, their ratio and the CPU."""
    args = parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    device = torch.device("cpu")
    crop = tuple(args.crop)
    # The step's other settings (clip, edge weight, schedule) are the training defaults.
    step_args = build_parser().parse_args([
        "--out", "unused", "--device", "cpu", "--crop", *map(str, crop),
        "--batch-size", str(args.batch_size), "--train-iters", str(args.train_iters)])
    batch = synthetic_batch(crop, args.batch_size, args.seed)
    runs = {}
    for precision in PRECISIONS:
        torch.manual_seed(args.seed)
        model = WaveStereo(WaveStereoConfig()).train()
        optimiser, scheduler = build_optimiser(model, step_args)
        scaler = torch.amp.GradScaler("cpu", enabled=False)
        runs[precision] = (model, optimiser, scheduler, scaler,
                           argparse.Namespace(**{**vars(step_args), "precision": precision}))
    seconds = {precision: [] for precision in PRECISIONS}
    losses = {}
    for index in range(args.warmup + args.steps):
        for precision, (model, optimiser, scheduler, scaler, run_args) in runs.items():
            start = time.perf_counter()
            parts = train_step(model, model, batch, optimiser, scheduler, scaler, run_args,
                               device)[0]
            losses[precision] = parts["loss"].item()
            if index >= args.warmup:
                seconds[precision].append(time.perf_counter() - start)
    medians = {precision: statistics.median(seconds[precision]) for precision in PRECISIONS}
    print(f"training step, crop {crop[0]}x{crop[1]}, batch {args.batch_size}, "
          f"{args.train_iters} GRU iterations, {args.steps} timed steps after {args.warmup} "
          f"warm-up steps per precision")
    print(f"CPU: {cpu_name()}, {torch.get_num_threads()} torch threads")
    for precision in PRECISIONS:
        print(f"  {precision}  median {medians[precision]:7.2f} s   min "
              f"{min(seconds[precision]):7.2f} s   last loss {losses[precision]:.3f}")
    print(f"  fp32 / bf16 median step time: {medians['fp32'] / medians['bf16']:.2f}x")
    note = torch_bf16_note()
    if note:
        print(f"  ({note})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
