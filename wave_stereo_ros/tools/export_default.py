"""Turn a training run into bundled weights and their model card.

``python -m wave_stereo_ros.tools.export_default --run runs/default``, or for the compact
variant ``... --run runs/compact --out wave_stereo_ros/weights/compact.pth --params-file
config/realtime.yaml``:

1. reads the run's latest resumable checkpoint (``RUN/last.pth``, or ``--checkpoint``);
2. writes the weights (default ``wave_stereo_ros/weights/default.pth``): fp16 state_dict +
   config via the model's ``save_checkpoint``, plus a ``training`` record (steps, seed, data,
   wall time);
3. scores it against OpenCV StereoSGBM on the held-out Motorcycle pair, as
   ``evaluate --bundled-sample`` does, with the engine settings of ``--params-file`` (the
   profile the weights ship for) where given;
4. writes the model card and metrics beside it from the run's logs and those scores
   (:func:`card_paths`).

A later session continues training from the committed file with
``train --init-weights wave_stereo_ros/weights/default.pth`` (a warm restart: new optimiser
and schedule); an exact continuation needs the run's full ``last.pth`` and ``--resume``.
"""

import argparse
import csv
import json
import platform
import sys
from pathlib import Path
from typing import Dict, List, Optional

import torch

from ..inference import DEFAULT_WEIGHTS
from ..model import CheckpointError, model_from_checkpoint, save_checkpoint
from ..offline.parameters_file import engine_settings
from ..offline.sgbm_comparison import compare, format_table
from ..settings import DEFAULTS
from ..training.train import LAST_CHECKPOINT

MAX_BYTES = 16 * 1024 * 1024
RECORDED_ARGS = ("seed", "dataset", "steps", "batch_size", "crop", "final_crop",
                 "final_crop_from", "train_iters", "lr", "pct_start", "weight_decay", "clip",
                 "edge_weight", "init_weights", "precision")
"""The run's arguments a weights file's training record keeps, for its card."""
DISTILLATION_ARGS = ("distill_from", "distill_weight", "distill_iters")
"""Kept beside them only for a run with a teacher: without one they mean nothing."""


def export_weights(checkpoint: Path, out: Path, hardware: str) -> Dict:
    """Write the fp16 weights file and return the training record stored in it."""
    model, meta = model_from_checkpoint(checkpoint)
    if "config" not in meta:
        raise ValueError(f"{checkpoint} has no config; export a checkpoint written by train")
    args = meta.get("args", {})
    record = {
        "step": int(meta.get("step", 0)),
        "wall_seconds": float(meta.get("wall_seconds", 0.0)),
        "world_size": int(meta.get("world_size", 1)),
        "hardware": hardware,
        "source_checkpoint": str(checkpoint),
        **{k: args[k] for k in RECORDED_ARGS if k in args},
        **({k: args[k] for k in DISTILLATION_ARGS if k in args} if args.get("distill_from")
           else {}),
    }
    record["dataset"] = record.get("dataset") or ["synthetic"]
    if "averaged_steps" in meta:
        record["averaged_steps"] = list(meta["averaged_steps"])
    record["lineage"] = list(meta.get("lineage", []))
    record["variant"] = model.config.variant
    save_checkpoint(out, model, dtype=torch.float16, training=record)
    size = out.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{out} is {size / 2**20:.1f} MiB, over the 16 MiB package limit")
    record["file_mib"] = size / 2**20
    return record


def card_paths(weights: Path):
    """Return the model card and metrics paths of a weights file.

    ``default.pth`` has ``MODEL_CARD.md`` and ``metrics.json``; ``compact.pth`` has
    ``COMPACT_MODEL_CARD.md`` and ``compact_metrics.json``.
    """
    if weights.stem == "default":
        return weights.with_name("MODEL_CARD.md"), weights.with_name("metrics.json")
    return (weights.with_name(f"{weights.stem.upper()}_MODEL_CARD.md"),
            weights.with_name(f"{weights.stem}_metrics.json"))


def read_csv(path: Path) -> List[Dict[str, float]]:
    """Read a run log as floats (missing file: no rows)."""
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def model_card(record: Dict, scores: Dict, train_rows, val_rows, name: str = "default",
               profile: Optional[Path] = None, settings: Optional[Dict] = None) -> str:
    """Compose the model card: what the weights are, how they were made, how good they are."""
    recent = train_rows[-5:]
    def mean(key):
        return sum(r[key] for r in recent) / len(recent) if recent else float("nan")
    beats = scores["wave_stereo"][0]["bad3"] < scores["sgbm"]["bad3"]
    crop = record.get("crop", ["?", "?"])
    final_crop = record.get("final_crop")
    crops = f"crop {crop[0]}×{crop[1]}" + (
        f" ({final_crop[0]}×{final_crop[1]} from step {record['final_crop_from']})"
        if final_crop else "")
    # The latest earlier phase of another variant is where these weights were carried over,
    # however many phases of their own variant followed.
    source = next((phase for phase in reversed(record["lineage"])
                   if phase.get("variant") not in (None, record.get("variant"))), None)
    start = ("from random initialisation" if source is None else
             f"as the {record['variant']} variant (`model/variants.py`), starting from the "
             f"{source['variant']} variant's weights: {source.get('tensors_copied', 0)} tensors "
             f"the two share copied, {source.get('tensors_sliced', 0)} narrower ones taken as "
             "the leading slices of the wider ones (weight selection)")
    lines = [
        f"# WAVE-Stereo {name} weights (`{name}.pth`)",
        "",
        f"Trained by this package's own pipeline (`wave_stereo_ros.training.train`) {start}, "
        "on the procedural synthetic dataset only (`training/synthetic.py`: "
        "layers textured with scikit-image sample photographs, and from phase 7 on also "
        "slanted floors, thin bars, curved surfaces, periodic and untextured regions, near "
        "objects and camera effects; no download). The Middlebury Motorcycle pair was never "
        "used for training or tuning.",
        "",
        "## Training",
        "",
        f"- data: {', '.join(record['dataset'])}",
        f"- steps: {record['step']} of a {record.get('steps', '?')}-step OneCycle schedule, "
        f"batch {record.get('batch_size', '?')} × {record['world_size']} process(es), "
        f"{crops}, {record.get('train_iters', '?')} GRU iterations in training, precision "
        f"{record.get('precision', 'not recorded')}",
        *([f"- weights: the mean of the checkpoints at steps "
           f"{', '.join(map(str, record['averaged_steps']))} (stochastic weight averaging, "
           "`tools/average_checkpoints.py`)"] if record.get("averaged_steps") else []),
        f"- optimiser: AdamW, peak lr {record.get('lr', '?')}, weight decay "
        f"{record.get('weight_decay', '?')}, gradient clip {record.get('clip', '?')}, "
        f"edge-loss weight {record.get('edge_weight', 0.0)}",
        f"- initial weights: {record.get('init_weights') or 'random'}",
        *([f"- distilled from {record['distill_from']}: its {record.get('distill_iters')}-"
           f"iteration prediction a second target on every pixel, weight "
           f"{record.get('distill_weight')}"] if record.get("distill_from") else []),
        *[f"  - earlier phase {i + 1}: " + ", ".join(f"{k} {v}" for k, v in phase.items())
          for i, phase in enumerate(record["lineage"])],
        f"- total optimiser steps over all phases: "
        f"{record['step'] + sum(p.get('step', 0) for p in record['lineage'])}",
        f"- seed: {record.get('seed', '?')}",
        f"- wall time: {record['wall_seconds'] / 60:.1f} min on {record['hardware']}",
        f"- file: fp16 state_dict + config, {record['file_mib']:.1f} MiB",
        f"- last logged training loss (mean of the last {len(recent)} log rows): "
        f"{mean('loss'):.2f}; training EPE {mean('epe'):.2f} px",
    ]
    if val_rows:
        last = val_rows[-1]
        lines.append(f"- held-out synthetic scenes at step {int(last['step'])}: EPE "
                     f"{last['epe']:.2f} px, bad-3 {last['bad3']:.1f} %")
    lines += [
        "",
        "## Quality on the held-out Motorcycle pair",
        "",
        "Middlebury 2014 Motorcycle as bundled with scikit-image (500×741), every pixel with "
        "ground truth, holes scored as disparity 0 (the convention of the SGBM reference, "
        "bad-3 24.6 %, EPE 6.10 px). Reproduce with "
        f"`ros2 run wave_stereo_ros evaluate --bundled-sample"
        f"{f' --params-file {profile}' if profile else ''}`.",
        "",
        format_table(scores),
        "",
        (f"The engine's default is {scores['wave_stereo'][0]['iterations']} iterations "
         "(first row), which decides the bar." if not profile else
         f"The first row runs as {profile} sets it ("
         + ", ".join(f"{k} {v}" for k, v in (settings or {}).items())
         + "), which decides the bar."),
        "",
        ("These weights beat the SGBM bad-3 bar." if beats else
         "**These weights do not reach the SGBM bad-3 bar.** They come from a short CPU run; "
         "train longer (GPU, larger crops, real datasets through `--dataset`) or load the "
         "authors' released `zeroshot.pth` through the engine's `weights` parameter for "
         "real use."),
        "",
        "## Continuing training",
        "",
        "`python -m wave_stereo_ros.training.train --init-weights "
        f"wave_stereo_ros/weights/{name}.pth --out runs/next ...` continues from these weights "
        "(new optimiser and schedule).",
        "",
    ]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    """Export, evaluate and document the latest checkpoint of a run."""
    parser = argparse.ArgumentParser(prog="python -m wave_stereo_ros.tools.export_default",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, default=Path("runs/default"),
                        help="training run folder (its last.pth and CSV logs are used)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help=f"checkpoint to export (default: RUN/{LAST_CHECKPOINT})")
    parser.add_argument("--out", type=Path, default=DEFAULT_WEIGHTS)
    parser.add_argument("--hardware", default=f"{platform.processor() or platform.machine()} "
                                               "CPU, 1 thread")
    parser.add_argument("--device", default="cpu", help="device for the evaluation")
    parser.add_argument("--params-file", type=Path, default=None,
                        help="score with this stereo_node parameter file's engine settings "
                             "(the profile the weights ship for, e.g. config/realtime.yaml)")
    args = parser.parse_args(argv)
    checkpoint = args.checkpoint or args.run / LAST_CHECKPOINT
    try:
        # The weights are the ones being exported, not the profile's.
        settings = (engine_settings(args.params_file, skip=("weights",))
                    if args.params_file else {})
        record = export_weights(checkpoint, args.out, args.hardware)
        # The engine default (8), or the profile's count, decides the bar; the training
        # count is shown beside it.
        first = settings.pop("iterations", DEFAULTS["iterations"])
        iterations = [first] + [n for n in [record.get("train_iters")] if n and n != first]
        scores = compare(args.out, iterations, device=args.device, **settings)
    except (ValueError, CheckpointError, RuntimeError) as exc:  # ParametersFileError too
        print(f"export_default: error: {exc}", file=sys.stderr)
        return 1
    card_path, metrics_path = card_paths(args.out)
    # A checkpoint from before the run's end is described by the log up to its own step.
    logged = [[row for row in read_csv(args.run / name) if row["step"] <= record["step"]]
              for name in ("train.csv", "val.csv")]
    card = model_card(record, scores, *logged, args.out.stem, args.params_file,
                      {**settings, "iterations": first} if args.params_file else None)
    card_path.write_text(card)
    metrics_path.write_text(json.dumps({"training": record, "motorcycle": scores}, indent=2))
    print(f"export_default: wrote {args.out} ({record['file_mib']:.1f} MiB, step "
          f"{record['step']}), {card_path} and {metrics_path}")
    print(format_table(scores))
    return 0


if __name__ == "__main__":
    sys.exit(main())
