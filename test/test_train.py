"""The training loop: it learns, resumes bit-exactly and runs under torchrun with gloo."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from wave_stereo_ros.model import WaveStereo, WaveStereoConfig, read_checkpoint, save_checkpoint
from wave_stereo_ros.training.train import build_parser, train

REPO = Path(__file__).resolve().parents[1]
TINY = ["--crop", "64", "128", "--batch-size", "2", "--train-iters", "1", "--workers", "0",
        "--threads", "1", "--device", "cpu", "--log-every", "1", "--save-every", "1000"]


def run(out, *extra):
    return train(build_parser().parse_args(["--out", str(out), *TINY, *extra]))


def read_rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_loss_falls_when_overfitting_one_fixed_batch(tmp_path):
    # Two items per epoch with batch 2: every step sees the same (deterministically
    # augmented) pair of synthetic scenes.
    run(tmp_path, "--steps", "10", "--epoch-samples", "2", "--lr", "1e-3", "--pct-start", "0.1")
    losses = [float(row["loss"]) for row in read_rows(tmp_path / "train.csv")]
    assert len(losses) == 10
    assert losses[-1] < 0.75 * losses[0]


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path):
    straight, split = tmp_path / "straight", tmp_path / "split"
    run(straight, "--steps", "3")
    run(split, "--steps", "3", "--stop-at", "2")
    paused_state, paused_meta = read_checkpoint(split / "last.pth")
    assert paused_meta["step"] == 2
    run(split, "--steps", "3", "--resume", "auto")
    final_straight, meta_straight = read_checkpoint(straight / "last.pth")
    final_split, meta_split = read_checkpoint(split / "last.pth")
    assert meta_straight["step"] == meta_split["step"] == 3
    for name, tensor in final_straight.items():
        assert torch.equal(tensor, final_split[name]), name
    assert any(not torch.equal(paused_state[k], final_split[k]) for k in final_split)
    rows_straight, rows_split = read_rows(straight / "train.csv"), read_rows(split / "train.csv")
    assert [r["step"] for r in rows_split] == ["1", "2", "3"]
    assert rows_straight[-1]["loss"] == rows_split[-1]["loss"]


def test_resume_with_a_different_schedule_is_refused(tmp_path):
    run(tmp_path, "--steps", "2", "--stop-at", "1")
    with pytest.raises(ValueError, match="same --steps"):
        run(tmp_path, "--steps", "5", "--resume", "auto")


def test_resume_rebuilds_the_architecture_its_checkpoint_stores(tmp_path):
    # Start from a smaller, non-default network; resuming without repeating --init-weights
    # must rebuild that network from the run checkpoint, not the default one.
    start = tmp_path / "two_layer.pth"
    save_checkpoint(start, WaveStereo(WaveStereoConfig(tf_layers=2)))
    run(tmp_path / "run", "--steps", "2", "--stop-at", "1", "--init-weights", str(start))
    summary = run(tmp_path / "run", "--steps", "2", "--resume", "auto")
    assert summary["step"] == 2
    _, meta = read_checkpoint(tmp_path / "run" / "last.pth")
    assert meta["step"] == 2 and meta["config"]["tf_layers"] == 2
    assert meta["lineage"] == [{"source": str(start)}]


def test_fine_tuning_starts_from_given_weights(tmp_path):
    run(tmp_path / "base", "--steps", "1")
    summary = run(tmp_path / "tuned", "--steps", "1", "--init-weights",
                  str(tmp_path / "base" / "last.pth"), "--freeze-bn")
    assert summary["step"] == 1
    base, _ = read_checkpoint(tmp_path / "base" / "last.pth")
    tuned, meta = read_checkpoint(tmp_path / "tuned" / "last.pth")
    # The starting point's own training is recorded for the model card.
    assert len(meta["lineage"]) == 1 and meta["lineage"][0]["step"] == 1
    assert meta["lineage"][0]["crop"] == [64, 128]
    # Frozen BatchNorm keeps the starting statistics; learned weights moved on.
    key = next(k for k in base if k.endswith("running_mean"))
    assert torch.equal(base[key], tuned[key])
    assert not torch.equal(base["spx_gru.weight"], tuned["spx_gru.weight"])


def test_two_process_gloo_ddp_run(tmp_path):
    torchrun = Path(sys.executable).with_name("torchrun")
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    cmd = [str(torchrun), "--standalone", "--nproc_per_node", "2",
           "-m", "wave_stereo_ros.training.train", "--out", str(tmp_path), "--steps", "2",
           *TINY]
    cmd[cmd.index("--batch-size") + 1] = "1"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_rows(tmp_path / "train.csv")  # rank 0 alone writes: one row per step
    assert [r["step"] for r in rows] == ["1", "2"]
    assert rows[-1]["samples"] == "4"  # 2 steps × 2 processes × batch 1
    _, meta = read_checkpoint(tmp_path / "last.pth")
    assert meta["step"] == 2 and meta["world_size"] == 2


def test_command_line_rejects_bad_values(tmp_path, capsys):
    from wave_stereo_ros.training.train import main
    assert main(["--out", str(tmp_path), "--crop", "16", "128"]) == 1
    assert "at least 32x32" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--dataset", "nosuch:/x"]) == 1
    assert "unknown format" in capsys.readouterr().err
