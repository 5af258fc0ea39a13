"""Train WAVE-Stereo with the paper's recipe on one CPU, one GPU, or many through torchrun.

Single process::

    python -m wave_stereo_ros.training.train --out runs/demo --dataset synthetic

Many GPUs or nodes: the same script under ``torchrun`` (it reads RANK/WORLD_SIZE/LOCAL_RANK)::

    torchrun --nnodes 2 --nproc_per_node 8 --rdzv_backend c10d \
        --rdzv_endpoint HOST:29500 -m wave_stereo_ros.training.train --out runs/big ...

Each process owns one device (nccl on CUDA, gloo on CPU) and one DistributedSampler shard;
only rank 0 writes logs and checkpoints. ``--batch-size`` is per process. A run stopped by
SIGTERM/SIGINT or ``--max-minutes`` saves a resumable checkpoint first; ``--resume`` continues
it with the settings it stored, so only the run-control flags come from the command line.
"""

import argparse
import csv
import math
import os
import shutil
import signal
import sys
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import cv2
import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from ..inference.device import PRECISIONS, resolve_precision
from ..inference.engine import weights_path
from ..inference.preprocess import crop_padding, normalize_and_pad, padding_for
from ..model import (
    VARIANTS,
    CheckpointError,
    WaveStereo,
    load_matching,
    model_from_checkpoint,
    save_checkpoint,
    variant_config,
)
from ..offline.metrics import error_counts
from ..settings import DEFAULTS
from .augment import AugmentConfig
from .data import TrainingMixture, build_source, synthetic_config_for
from .loss import sequence_loss, valid_mask
from .synthetic import SyntheticStereoDataset

LAST_CHECKPOINT = "last.pth"
VALIDATION_SEED_OFFSET = 1_000_003  # keeps validation scenes disjoint from training scenes


def kept_checkpoint(step: int) -> str:
    """Name the copy --keep-every leaves at ``step`` (zero-padded, so it sorts by step)."""
    return f"step_{step:06d}.pth"


def build_parser() -> argparse.ArgumentParser:
    """Define the command line; defaults are the paper's recipe."""
    p = argparse.ArgumentParser(prog="train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="run folder (logs, checkpoints)")
    p.add_argument("--dataset", action="append", default=None, metavar="SPEC",
                   help="synthetic[:WEIGHT] or FORMAT:PATH[:WEIGHT], FORMAT one of the offline "
                        "readers (sceneflow, kitti2012, kitti2015, middlebury, eth3d, booster); "
                        "repeat to mix. Default: synthetic")
    p.add_argument("--steps", type=int, default=200_000, help="total optimiser steps")
    p.add_argument("--batch-size", type=int, default=8, help="pairs per process and step")
    p.add_argument("--crop", type=int, nargs=2, default=(320, 720), metavar=("H", "W"))
    p.add_argument("--final-crop", type=int, nargs=2, default=None, metavar=("H", "W"),
                   help="crop from --final-crop-from on, within the same OneCycle schedule")
    p.add_argument("--final-crop-from", type=int, default=None, metavar="STEP",
                   help="number of steps trained on --crop before --final-crop takes over")
    p.add_argument("--train-iters", type=int, default=12, help="GRU iterations in training")
    p.add_argument("--lr", type=float, default=1e-4, help="OneCycleLR peak learning rate")
    p.add_argument("--pct-start", type=float, default=0.01, help="OneCycleLR warm-up share")
    p.add_argument("--weight-decay", type=float, default=1e-5)
    p.add_argument("--clip", type=float, default=0.1, help="gradient-norm clipping")
    p.add_argument("--edge-weight", type=float, default=0.0,
                   help="weight of the release's optional edge (gradient) loss")
    p.add_argument("--epoch-samples", type=int, default=100_000,
                   help="items per epoch of the mixture (per epoch reshuffled)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="DataLoader workers per process")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    p.add_argument("--precision", choices=("auto",) + tuple(PRECISIONS), default="auto",
                   help="autocast dtype of the forward pass (the loss stays fp32); auto: bf16 "
                        "on CUDA where supported, else fp16 on CUDA, fp32 on CPUs")
    p.add_argument("--init-weights", type=Path, default=None,
                   help="start from these weights (fine-tuning a released checkpoint or ours); "
                        "fresh optimiser and schedule")
    p.add_argument("--distill-from", default=None, metavar="WEIGHTS",
                   help="also fit this frozen network's prediction (a bundled name such as "
                        "'default', or a checkpoint), so a smaller variant learns from a "
                        "larger one where the ground truth alone is not enough")
    p.add_argument("--distill-weight", type=float, default=0.5,
                   help="weight of the teacher's term beside the ground-truth loss")
    p.add_argument("--distill-iters", type=int, default=4,
                   help="the teacher's GRU iterations (4 score like 8 with default.pth)")
    p.add_argument("--variant", choices=tuple(VARIANTS), default=None,
                   help="architecture of a new run (default: that of --init-weights, else "
                        "full); with --init-weights of another variant, the tensors the two "
                        "share by name and shape are copied and the rest start at random")
    p.add_argument("--resume", default=None,
                   help="continue a run: a checkpoint path or 'auto' (OUT/last.pth if present)")
    p.add_argument("--freeze-bn", action="store_true",
                   help="keep BatchNorm statistics fixed (small batches when fine-tuning)")
    p.add_argument("--save-every", type=int, default=1000, help="checkpoint period (steps)")
    p.add_argument("--keep-every", type=int, default=0,
                   help="also keep a copy of the checkpoint every N steps, as "
                        "OUT/step_NNNNNN.pth, for select_checkpoint to compare (0: only "
                        "OUT/last.pth)")
    p.add_argument("--log-every", type=int, default=10, help="CSV/TensorBoard period (steps)")
    p.add_argument("--val-every", type=int, default=0,
                   help="evaluate on held-out synthetic scenes every N steps (0: never)")
    p.add_argument("--val-samples", type=int, default=8)
    p.add_argument("--max-minutes", type=float, default=0.0,
                   help="pause (with a checkpoint) after this wall time; 0: no limit")
    p.add_argument("--stop-at", type=int, default=0,
                   help="pause (with a checkpoint) at this global step, e.g. to split a run "
                        "over sessions; 0: run to --steps")
    return p


class Distributed:
    """Process-group membership from torchrun's environment (a group of one otherwise)."""

    def __init__(self, device_arg: str):
        """Join the process group if torchrun started us and pick this rank's device."""
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if device_arg == "auto":
            device_arg = "cuda" if torch.cuda.is_available() else "cpu"
        if device_arg == "cuda":
            device_arg = f"cuda:{local_rank}"
        self.device = torch.device(device_arg)
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")

    @property
    def main(self) -> bool:
        """Whether this process logs and saves (rank 0)."""
        return self.rank == 0

    def mean(self, value: torch.Tensor) -> torch.Tensor:
        """Average a scalar over all processes (for logging only)."""
        if self.world > 1:
            value = value.detach().clone()
            dist.all_reduce(value)
            value /= self.world
        return value

    def any(self, flag: bool) -> bool:
        """Whether any process raised ``flag``, so all of them pause at the same step."""
        if self.world == 1:
            return flag
        value = torch.tensor([float(flag)], device=self.device)
        dist.all_reduce(value, op=dist.ReduceOp.MAX)
        return bool(value.item())

    def close(self):
        """Leave the process group."""
        if dist.is_initialized():
            dist.destroy_process_group()


def network_input(images: torch.Tensor) -> torch.Tensor:
    """uint8 B×3×H×W RGB → the network's input, padded top/right to multiples of 32.

    The padding is the release's (edge replication); :func:`crop_padding` with
    ``padding_for`` of the crop undoes it on the predictions, so crops such as the paper's
    320×720 need not be multiples of 32.
    """
    return normalize_and_pad(images, padding_for(tuple(images.shape[-2:])))


PHASE_KEYS = ("variant", "steps", "batch_size", "crop", "final_crop", "final_crop_from",
              "train_iters", "lr", "dataset", "seed", "precision", "distill_from")
# The flags a resumed run takes from the command line; all others come from its checkpoint.
RUN_CONTROL = ("out", "resume", "device", "workers", "threads", "log_every", "save_every",
               "keep_every", "val_every", "max_minutes", "stop_at")


def earlier_phases(path, meta) -> List[Dict]:
    """Summaries of the training that produced ``path``, oldest first (for the model card).

    Our run checkpoints carry their own arguments and lineage; exported weights carry a
    ``training`` record; anything else (e.g. the authors' release) is named by its path.
    """
    if "training" in meta:
        record = dict(meta["training"])
        return list(record.pop("lineage", [])) + [record]
    if "step" in meta and "args" in meta:
        phase = {k: meta["args"][k] for k in PHASE_KEYS if k in meta["args"]}
        phase.update(step=int(meta["step"]), wall_seconds=float(meta.get("wall_seconds", 0)))
        return list(meta.get("lineage", [])) + [phase]
    return [{"source": str(path)}]


def resume_path(args) -> Optional[Path]:
    """Find the run checkpoint to continue: ``--resume PATH``, or for ``auto`` the run's own."""
    if args.resume == "auto":
        last = args.out / LAST_CHECKPOINT
        return last if last.exists() else None
    return Path(args.resume) if args.resume else None


def build_model(args, resume: Optional[Path]) -> Tuple[WaveStereo, List[Dict], Dict]:
    """Create the network: from the run being resumed, else --init-weights, else at random.

    A resumed run rebuilds the architecture its own checkpoint stores, so it does not depend
    on the command line repeating --init-weights. ``--variant`` other than the initial
    weights' copies what the two share (:func:`load_matching`). Also returns the lineage of
    the starting weights (empty for a random start) and the resumed checkpoint's other
    entries (or {}).
    """
    if resume is not None:
        model, run_state = model_from_checkpoint(resume)
        return model, list(run_state.get("lineage", [])), run_state
    if args.init_weights is None:
        return WaveStereo(variant_config(args.variant or "full")), [], {}
    model, meta = model_from_checkpoint(args.init_weights)
    lineage = earlier_phases(args.init_weights, meta)
    source_variant = model.config.variant
    if args.variant not in (None, source_variant):
        model = WaveStereo(variant_config(args.variant))
        copied, sliced, fresh = load_matching(model, args.init_weights)
        print(f"train: {args.variant} variant: from the {source_variant} weights "
              f"{args.init_weights}, {copied} tensors copied, {sliced} sliced to the narrower "
              f"width, {fresh} start at random", flush=True)
        lineage[-1] = {**lineage[-1], "variant": source_variant, "tensors_copied": copied,
                       "tensors_sliced": sliced}
    return model, lineage, {}


def _plain(value):
    """Compare flag values as the checkpoint stores them (lists, strings for paths)."""
    if isinstance(value, tuple):
        return list(value)
    return str(value) if isinstance(value, Path) else value


def _as_typed(value) -> str:
    """Write a flag value the way it is typed on the command line."""
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def adopt_run_settings(args, stored: Dict, path: Path, report: bool = True) -> None:
    """Take every setting but run control from the resumed run, so its schedule goes on.

    A command-line value that is not the flag's default and differs from the stored one is
    reported and ignored; a default is replaced silently. Settings an older checkpoint does
    not store keep the command line's value.
    """
    defaults = build_parser()
    for name, value in stored.items():
        if name in RUN_CONTROL or not hasattr(args, name):
            continue
        given = getattr(args, name)
        if report and _plain(given) not in (_plain(value), _plain(defaults.get_default(name))):
            print(f"train: warning: --{name.replace('_', '-')} {_as_typed(given)} differs from "
                  f"the {_as_typed(value)} that {path} was run with; resuming with "
                  f"{_as_typed(value)}", file=sys.stderr)
        setattr(args, name, value)


def training_precision(precision: str, device: torch.device) -> str:
    """Resolve --precision auto for this device (recorded, so the model card names it)."""
    if precision == "auto":
        if device.type != "cuda":
            return "fp32"
        return "bf16" if torch.cuda.is_bf16_supported() else "fp16"
    resolve_precision(precision, device)  # refuses fp16 off CUDA, bf16 where unsupported
    return precision


def crop_at(args, step: int) -> Tuple[Tuple[int, int], int]:
    """Return the crop of the steps after `step` done ones, and the step count it lasts to."""
    if args.final_crop is None:
        return tuple(args.crop), args.steps
    if step < args.final_crop_from:
        return tuple(args.crop), args.final_crop_from
    return tuple(args.final_crop), args.steps


def build_optimiser(model, args):
    """AdamW with a OneCycle schedule over the whole run, as in the paper."""
    optimiser = torch.optim.AdamW(model.parameters(), lr=args.lr,
                                  weight_decay=args.weight_decay, eps=1e-8)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, args.lr, total_steps=args.steps + 1, pct_start=args.pct_start,
        cycle_momentum=False, anneal_strategy="linear")
    return optimiser, scheduler


def rng_state(device: torch.device) -> Dict[str, torch.Tensor]:
    """Torch RNG states (the data itself is seeded per item and needs none)."""
    state = {"cpu": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def save_resumable(path: Path, model, optimiser, scheduler, scaler, step: int, args,
                   device: torch.device, wall_seconds: float, lineage: List[Dict]):
    """Write everything needed to continue exactly here, atomically (tmp file + rename)."""
    run_args = {k: _plain(v) for k, v in vars(args).items()}
    tmp = path.with_suffix(".tmp")
    save_checkpoint(tmp, model, optimiser=optimiser.state_dict(),
                    scheduler=scheduler.state_dict(), scaler=scaler.state_dict(), step=step,
                    rng=rng_state(device), args=run_args, wall_seconds=wall_seconds,
                    world_size=dist.get_world_size() if dist.is_initialized() else 1,
                    lineage=lineage)
    os.replace(tmp, path)


def restore_run(path: Path, run_state: Dict, optimiser, scheduler, scaler,
                device: torch.device):
    """Continue a run saved by :func:`save_resumable`; returns (step, wall seconds so far)."""
    missing = [k for k in ("optimiser", "scheduler", "step") if k not in run_state]
    if missing:
        raise ValueError(f"{path} is a weights file, not a resumable run checkpoint (no "
                         f"{', '.join(missing)}); use --init-weights to start from it instead")
    optimiser.load_state_dict(run_state["optimiser"])
    scheduler.load_state_dict(run_state["scheduler"])
    scaler.load_state_dict(run_state["scaler"])
    torch.set_rng_state(run_state["rng"]["cpu"])
    if device.type == "cuda" and "cuda" in run_state["rng"]:
        torch.cuda.set_rng_state(run_state["rng"]["cuda"], device)
    return int(run_state["step"]), float(run_state.get("wall_seconds", 0.0))


class RunLog:
    """CSV (always) and TensorBoard (when installed) scalars, written by rank 0 only."""

    def __init__(self, folder: Path):
        """Open (append to) the run's CSV files and a TensorBoard writer if available."""
        self.folder = folder
        try:
            from torch.utils.tensorboard import SummaryWriter
            self.tensorboard = SummaryWriter(str(folder / "tensorboard"))
        except ImportError:
            self.tensorboard = None

    def write(self, name: str, row: Dict[str, float]):
        """Append one row to ``<name>.csv`` and mirror it as ``name/key`` scalars."""
        path = self.folder / f"{name}.csv"
        new = not path.exists()
        with path.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self.tensorboard is not None:
            for key, value in row.items():
                if key != "step":
                    self.tensorboard.add_scalar(f"{name}/{key}", value, row["step"])

    def close(self):
        """Flush TensorBoard."""
        if self.tensorboard is not None:
            self.tensorboard.close()


def batch_metrics(prediction: torch.Tensor, ground_truth, valid, max_disp) -> Dict[str, float]:
    """EPE and bad-3 of the final prediction over supervised pixels (for the log)."""
    mask = valid_mask(ground_truth, valid, max_disp)
    if not mask.any():
        return {"epe": float("nan"), "bad3": float("nan")}
    error = (prediction.detach().float() - ground_truth).abs()[mask]
    return {"epe": error.mean().item(), "bad3": 100.0 * (error > 3).float().mean().item()}


@torch.no_grad()
def validate(model: WaveStereo, args, device, crop: Tuple[int, int],
             iterations: int = DEFAULTS["iterations"]) -> Dict[str, float]:
    """Score the model on held-out synthetic scenes (never on the Motorcycle check).

    The scenes are cut to the crop in force; the network runs ``iterations``, by default the
    engine's, whatever --train-iters is, so the numbers match deployment.
    """
    crop_h, crop_w = crop
    scenes = SyntheticStereoDataset(args.val_samples, synthetic_config_for(crop),
                                    args.seed + VALIDATION_SEED_OFFSET)
    was_training = model.training
    model.eval()
    total = None
    for index in range(len(scenes)):
        left, right, disparity, _ = scenes[index]
        window = (slice(0, crop_h), slice(0, crop_w))
        tensors = [torch.from_numpy(np.ascontiguousarray(v[window])).permute(2, 0, 1)[None]
                   for v in (left, right)]
        pred = model(network_input(tensors[0].to(device)), network_input(tensors[1].to(device)),
                     iterations=iterations)
        final = crop_padding(pred.disparity, padding_for(crop))
        counts = error_counts(final[0, 0].float().cpu().numpy(), disparity[window])
        total = counts if total is None else total + counts
    model.train(was_training)
    metrics = total.metrics()
    return {"epe": metrics["epe"], "bad1": metrics["bad1"], "bad3": metrics["bad3"]}


class StopFlag:
    """Turns SIGTERM/SIGINT into a request to checkpoint and exit after the current step."""

    def __init__(self):
        """Install the handlers (main thread only)."""
        self.requested = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._request)

    def _request(self, signum, frame):
        self.requested = True


def epoch_indices(dataset, dist_info: Distributed, seed: int, epoch: int) -> List[int]:
    """List this rank's shard of one epoch, in DistributedSampler's shuffled order."""
    sampler = DistributedSampler(dataset, num_replicas=dist_info.world, rank=dist_info.rank,
                                 shuffle=True, seed=seed, drop_last=True)
    sampler.set_epoch(epoch)
    return list(sampler)


def train(args) -> Dict[str, float]:
    """Run (or continue) training as configured; returns the last logged scalars."""
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    dist_info = Distributed(args.device)
    device = dist_info.device
    torch.manual_seed(args.seed)
    try:
        return _train(args, dist_info, device)
    finally:
        dist_info.close()


def build_teacher(args, device: torch.device) -> Optional[WaveStereo]:
    """Load the frozen network of --distill-from, or None without one."""
    if args.distill_from is None:
        return None
    teacher, _ = model_from_checkpoint(weights_path(args.distill_from))
    return teacher.float().to(device).eval().requires_grad_(False)


def _autocast(args, device: torch.device):
    return (nullcontext() if args.precision == "fp32" else
            torch.autocast(device.type, dtype=resolve_precision(args.precision, device)))


def train_step(network, model: WaveStereo, batch, optimiser, scheduler, scaler, args,
               device: torch.device, teacher: Optional[WaveStereo] = None):
    """Run one optimiser step on a batch at --precision; the loss is computed in fp32.

    With a ``teacher``, its final prediction is a second target for every pixel, weighted
    by --distill-weight (logged as "distill"). Returns the loss parts, the gradient norm,
    and the final prediction with its ground truth and mask (for the log). The step
    benchmark times exactly this.
    """
    if args.freeze_bn:
        for module in model.modules():
            if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
                module.eval()
    left = network_input(batch["left"].to(device, non_blocking=True))
    right = network_input(batch["right"].to(device, non_blocking=True))
    gt = batch["disparity"].to(device, non_blocking=True)
    valid = batch["valid"].to(device, non_blocking=True)
    with _autocast(args, device):
        pred = network(left, right, iterations=args.train_iters)
    pad = padding_for(tuple(batch["left"].shape[-2:]))
    initial = crop_padding(pred.init_disparity, pad).float()
    iterations = [crop_padding(d, pad).float() for d in pred.iteration_disparities]
    losses = sequence_loss(initial, iterations, gt, valid, max_disparity=model.config.max_disp,
                           edge_weight=args.edge_weight)
    if teacher is not None:
        with torch.no_grad(), _autocast(args, device):
            taught = teacher(left, right, iterations=args.distill_iters).disparity
        taught = crop_padding(taught, pad).float()
        distill = sequence_loss(initial, iterations, taught, torch.ones_like(valid),
                                max_disparity=model.config.max_disp)["loss"]
        losses["distill"] = distill.detach()
        losses["loss"] = losses["loss"] + args.distill_weight * distill
    optimiser.zero_grad(set_to_none=True)
    scaler.scale(losses["loss"]).backward()
    scaler.unscale_(optimiser)
    grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), args.clip)
    scaler.step(optimiser)
    scaler.update()
    scheduler.step()
    return losses, grad_norm, iterations[-1], gt, valid


def _train(args, dist_info: Distributed, device: torch.device) -> Dict[str, float]:
    # No OpenCV worker pool in this process: a DataLoader worker forked after validation had
    # started one inherits the pool without its threads, and its first cv2.setNumThreads
    # waits for them forever (seen at a crop switch).
    cv2.setNumThreads(1)
    resume = resume_path(args)
    model, lineage, run_state = build_model(args, resume)
    if resume is not None:
        adopt_run_settings(args, run_state.get("args", {}), resume, report=dist_info.main)
    args.precision = training_precision(args.precision, device)
    model.config.train_iters = args.train_iters
    batches_per_epoch = args.epoch_samples // (args.batch_size * dist_info.world)
    if batches_per_epoch < 1:
        raise ValueError("--epoch-samples is smaller than one global batch; raise it")
    mixtures: Dict[Tuple[int, int], TrainingMixture] = {}

    def mixture(crop: Tuple[int, int]) -> TrainingMixture:
        # Item i is the same scene and augmentation draw at every crop size.
        if crop not in mixtures:
            sources = [build_source(spec, crop, args.seed)
                       for spec in args.dataset or ["synthetic"]]
            mixtures[crop] = TrainingMixture(sources, AugmentConfig(crop_size=crop),
                                             args.epoch_samples, args.seed)
        return mixtures[crop]

    mixture(crop_at(args, 0)[0])  # open the datasets first: a bad path fails before the run
    model.to(device)
    model.train()
    teacher = build_teacher(args, device)
    optimiser, scheduler = build_optimiser(model, args)
    scaler = torch.amp.GradScaler(device.type, enabled=args.precision == "fp16")

    args.out.mkdir(parents=True, exist_ok=True)
    step, wall_before = 0, 0.0
    if resume is not None:
        step, wall_before = restore_run(resume, run_state, optimiser, scheduler, scaler, device)
    # The release's module tree carries one residual unit (PGCP's final_refine
    # res_conf_unit1) that its forward never uses, so DDP must look for unused parameters.
    network = (DistributedDataParallel(model, device_ids=[device] if device.type == "cuda"
                                       else None, find_unused_parameters=True)
               if dist_info.world > 1 else model)
    log = RunLog(args.out) if dist_info.main else None
    stop = StopFlag()
    started = time.monotonic()
    progress = None
    if dist_info.main:
        from tqdm import tqdm
        progress = tqdm(total=args.steps, initial=step, desc="train", dynamic_ncols=True,
                        mininterval=1.0 if sys.stderr.isatty() else 30.0)

    def checkpoint(keep: bool):
        if dist_info.main:
            save_resumable(args.out / LAST_CHECKPOINT, model, optimiser, scheduler, scaler,
                           step, args, device, wall_before + time.monotonic() - started,
                           lineage)
            if keep:
                shutil.copyfile(args.out / LAST_CHECKPOINT, args.out / kept_checkpoint(step))

    last_row: Dict[str, float] = {}
    window_start, window_samples = time.monotonic(), 0
    end = min(args.steps, args.stop_at) if args.stop_at > 0 else args.steps
    pause = False
    while step < end and not pause:
        # One loader per epoch, stopped where the crop changes so the next one serves it.
        crop, crop_end = crop_at(args, step)
        dataset = mixture(crop)
        epoch, offset = divmod(step, batches_per_epoch)
        first = offset * args.batch_size
        last = first + (min(end, crop_end) - step) * args.batch_size
        indices = epoch_indices(dataset, dist_info, args.seed, epoch)[first:last]
        loader = DataLoader(dataset, batch_size=args.batch_size, sampler=indices,
                            num_workers=args.workers, drop_last=True,
                            pin_memory=device.type == "cuda")
        for batch in loader:
            losses, grad_norm, final, gt, valid = train_step(
                network, model, batch, optimiser, scheduler, scaler, args, device, teacher)
            step += 1
            window_samples += args.batch_size * dist_info.world

            if step % args.log_every == 0 or step == args.steps:
                scalars = {k: dist_info.mean(v).item() for k, v in losses.items()}
                scalars.update(batch_metrics(final, gt, valid, model.config.max_disp))
                elapsed = time.monotonic() - window_start
                last_row = {"step": step, "loss": scalars["loss"],
                            "initial": scalars["initial"], "final_l1": scalars["final_l1"],
                            "epe": scalars["epe"], "bad3": scalars["bad3"],
                            "lr": scheduler.get_last_lr()[0],
                            "grad_norm": float(grad_norm),
                            "step_seconds": elapsed / max(window_samples, 1)
                            * args.batch_size * dist_info.world,
                            "samples": step * args.batch_size * dist_info.world,
                            **({"distill": scalars["distill"]} if teacher is not None else {})}
                window_start, window_samples = time.monotonic(), 0
                if log is not None:
                    log.write("train", last_row)
                    progress.set_postfix(loss=f"{last_row['loss']:.3f}",
                                         epe=f"{last_row['epe']:.2f}")
            if progress is not None:
                progress.update(1)
            if args.val_every and step % args.val_every == 0 and dist_info.main:
                log.write("val", {"step": step, **validate(model, args, device, crop)})
            pause = dist_info.any(stop.requested or step >= end or (
                args.max_minutes > 0 and time.monotonic() - started > 60 * args.max_minutes))
            keep = args.keep_every > 0 and step % args.keep_every == 0
            if step % args.save_every == 0 or pause or keep:
                checkpoint(keep)
            if pause:
                break
    if progress is not None:
        progress.close()
    if log is not None:
        log.close()
    return {**last_row, "step": step}


def main(argv=None) -> int:
    """Console entry point (``train`` / ``python -m wave_stereo_ros.training.train``)."""
    args = build_parser().parse_args(argv)
    for name in ("steps", "batch_size", "train_iters", "save_every", "log_every",
                 "distill_iters"):
        if getattr(args, name) < 1:
            print(f"train: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
            return 2
    if args.keep_every < 0:
        print("train: --keep-every must be >= 0 (0 keeps only last.pth)", file=sys.stderr)
        return 2
    if args.distill_weight < 0:
        print("train: --distill-weight must be >= 0", file=sys.stderr)
        return 2
    if (args.final_crop is None) != (args.final_crop_from is None):
        print("train: --final-crop and --final-crop-from go together", file=sys.stderr)
        return 2
    try:
        AugmentConfig(crop_size=tuple(args.crop))
        if args.final_crop is not None:
            AugmentConfig(crop_size=tuple(args.final_crop))
        summary = train(args)
    except (ValueError, CheckpointError) as exc:
        print(f"train: error: {exc}", file=sys.stderr)
        return 1
    if not math.isnan(summary.get("loss", float("nan"))):
        print(f"train: stopped at step {summary['step']}, loss {summary['loss']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
