"""The training loop: it learns, resumes bit-exactly and runs under torchrun with gloo."""

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from wave_stereo_ros.model import WaveStereo, WaveStereoConfig, read_checkpoint, save_checkpoint
from wave_stereo_ros.training.data import synthetic_batch
from wave_stereo_ros.training.train import build_parser, train

REPO = Path(__file__).resolve().parents[1]
TINY = ["--crop", "64", "128", "--batch-size", "2", "--train-iters", "1", "--workers", "0",
        "--threads", "1", "--device", "cpu", "--log-every", "1", "--save-every", "1000"]


def run(out, *extra):
    return train(build_parser().parse_args(["--out", str(out), *TINY, *extra]))


def read_rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def record_forward(monkeypatch):
    """Log (training, input shape, iterations, autocast dtype) of every network call."""
    seen = []
    forward = WaveStereo.forward

    def recording(self, left, right, iterations=None, **kwargs):
        dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else None
        seen.append((self.training, tuple(left.shape), iterations, dtype))
        return forward(self, left, right, iterations, **kwargs)

    monkeypatch.setattr(WaveStereo, "forward", recording)
    return seen


def test_loss_falls_when_overfitting_one_fixed_batch(tmp_path):
    # Two items per epoch with batch 2: every step sees the same (deterministically
    # augmented) pair of synthetic scenes.
    run(tmp_path, "--steps", "10", "--epoch-samples", "2", "--lr", "1e-3", "--pct-start", "0.1")
    losses = [float(row["loss"]) for row in read_rows(tmp_path / "train.csv")]
    assert len(losses) == 10
    assert losses[-1] < 0.75 * losses[0]


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path, capsys):
    # Across the crop switch, which the resumed run takes from its checkpoint.
    straight, split = tmp_path / "straight", tmp_path / "split"
    schedule = ("--steps", "3", "--final-crop", "64", "160", "--final-crop-from", "2")
    run(straight, *schedule)
    run(split, *schedule, "--stop-at", "2")
    paused_state, paused_meta = read_checkpoint(split / "last.pth")
    assert paused_meta["step"] == 2
    capsys.readouterr()
    run(split, "--resume", "auto")
    assert "warning" not in capsys.readouterr().err  # defaults give way silently
    final_straight, meta_straight = read_checkpoint(straight / "last.pth")
    final_split, meta_split = read_checkpoint(split / "last.pth")
    assert meta_straight["step"] == meta_split["step"] == 3
    for name, tensor in final_straight.items():
        assert torch.equal(tensor, final_split[name]), name
    assert any(not torch.equal(paused_state[k], final_split[k]) for k in final_split)
    rows_straight, rows_split = read_rows(straight / "train.csv"), read_rows(split / "train.csv")
    assert [r["step"] for r in rows_split] == ["1", "2", "3"]
    assert rows_straight[-1]["loss"] == rows_split[-1]["loss"]


def test_resume_takes_the_runs_settings_over_the_command_line(tmp_path, capsys, monkeypatch):
    run(tmp_path, "--steps", "2", "--stop-at", "1", "--lr", "1e-3")
    capsys.readouterr()
    seen = record_forward(monkeypatch)
    summary = run(tmp_path, "--resume", "auto", "--steps", "5", "--lr", "5e-4", "--crop", "96",
                  "160", "--batch-size", "1", "--train-iters", "2", "--precision", "bf16",
                  "--seed", "4")
    err = capsys.readouterr().err
    for flag, given, stored in [("--steps", "5", "2"), ("--lr", "0.0005", "0.001"),
                                ("--crop", "96 160", "64 128"), ("--batch-size", "1", "2"),
                                ("--train-iters", "2", "1"), ("--precision", "bf16", "fp32"),
                                ("--seed", "4", "0")]:
        assert f"{flag} {given} differs from the {stored} " in err
    # The stored schedule ran: step 2 of 2, batch 2 at 64x128, one iteration, fp32.
    assert summary["step"] == 2
    assert seen == [(True, (2, 3, 64, 128), 1, None)]
    _, meta = read_checkpoint(tmp_path / "last.pth")
    assert meta["step"] == 2
    assert {k: meta["args"][k] for k in ("steps", "lr", "crop", "batch_size", "precision")} == {
        "steps": 2, "lr": 1e-3, "crop": [64, 128], "batch_size": 2, "precision": "fp32"}


def test_crop_switches_at_the_given_step_and_validation_follows_at_8_iterations(
        tmp_path, monkeypatch):
    seen = record_forward(monkeypatch)
    run(tmp_path, "--steps", "3", "--final-crop", "96", "160", "--final-crop-from", "2",
        "--val-every", "1", "--val-samples", "1")
    trained = [(shape, iterations) for training, shape, iterations, _ in seen if training]
    validated = [(shape, iterations) for training, shape, iterations, _ in seen if not training]
    assert trained == [((2, 3, 64, 128), 1)] * 2 + [((2, 3, 96, 160), 1)]
    assert validated == [((1, 3, 64, 128), 8)] * 2 + [((1, 3, 96, 160), 8)]
    assert [r["step"] for r in read_rows(tmp_path / "val.csv")] == ["1", "2", "3"]


def test_bf16_autocast_on_the_cpu_trains_with_a_finite_loss(tmp_path, monkeypatch):
    seen = record_forward(monkeypatch)
    summary = run(tmp_path, "--steps", "1", "--precision", "bf16")
    assert seen[0][3] == torch.bfloat16
    assert math.isfinite(summary["loss"]) and summary["loss"] > 0
    _, meta = read_checkpoint(tmp_path / "last.pth")
    assert meta["args"]["precision"] == "bf16"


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


def mean_abs_difference(first, second):
    """Mean |Δ| over every floating-point entry of two state dicts."""
    keys = [k for k in first if first[k].is_floating_point()]
    total = sum((first[k].double() - second[k].double()).abs().sum().item() for k in keys)
    return total / sum(first[k].numel() for k in keys)


def test_two_process_gloo_ddp_run_averages_gradients_like_one_process_on_both_batches(
        tmp_path):
    # BatchNorm frozen: with batch statistics one batch of 2 normalises differently from two
    # of 1, and only then is one process on the combined batch an exact reference. Rank r
    # trains on item r of the shuffled epoch, the single process on items 0 and 1.
    torchrun = Path(sys.executable).with_name("torchrun")
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    ddp = tmp_path / "ddp"
    cmd = [str(torchrun), "--standalone", "--nproc_per_node", "2",
           "-m", "wave_stereo_ros.training.train", "--out", str(ddp), "--steps", "2",
           "--freeze-bn", *TINY]
    cmd[cmd.index("--batch-size") + 1] = "1"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_rows(ddp / "train.csv")  # rank 0 alone writes: one row per step
    assert [r["step"] for r in rows] == ["1", "2"]
    assert rows[-1]["samples"] == "4"  # 2 steps × 2 processes × batch 1
    ddp_state, meta = read_checkpoint(ddp / "last.pth")
    assert meta["step"] == 2 and meta["world_size"] == 2

    run(tmp_path / "combined", "--steps", "2", "--freeze-bn")  # batch 2: items 0 and 1
    run(tmp_path / "alone", "--steps", "2", "--freeze-bn", "--batch-size", "1")  # item 0
    combined = read_rows(tmp_path / "combined" / "train.csv")
    alone = read_rows(tmp_path / "alone" / "train.csv")
    # rank 0 logs the norm of the gradient it stepped with: the average of both ranks' (the
    # combined batch's), not that of its own item. Measured: equal to 8 digits; 1.7 % apart.
    for mine, reference in zip(rows, combined):
        assert float(mine["grad_norm"]) == pytest.approx(float(reference["grad_norm"]),
                                                         rel=1e-5)
        assert float(mine["loss"]) == pytest.approx(float(reference["loss"]), rel=1e-5)
    assert abs(float(alone[0]["grad_norm"]) / float(rows[0]["grad_norm"]) - 1) > 1e-3
    # So are the weights after two steps (mean |Δ| measured 1.7e-11 against 1.3e-5).
    combined_state, _ = read_checkpoint(tmp_path / "combined" / "last.pth")
    alone_state, _ = read_checkpoint(tmp_path / "alone" / "last.pth")
    assert mean_abs_difference(ddp_state, combined_state) < 1e-3 * mean_abs_difference(
        ddp_state, alone_state)


def test_command_line_rejects_bad_values(tmp_path, capsys):
    from wave_stereo_ros.training.train import main
    assert main(["--out", str(tmp_path), "--crop", "16", "128"]) == 1
    assert "at least 32x32" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--dataset", "nosuch:/x"]) == 1
    assert "unknown format" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--final-crop", "64", "128"]) == 2
    assert "go together" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--precision", "fp16", "--device", "cpu"]) == 1
    assert "needs CUDA" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--keep-every", "-1"]) == 2
    assert "--keep-every must be >= 0" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--distill-iters", "0"]) == 2
    assert "--distill-iters must be >= 1" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--distill-weight", "-1"]) == 2
    assert "--distill-weight must be >= 0" in capsys.readouterr().err


def test_keep_every_leaves_a_copy_of_the_checkpoint_at_each_multiple(tmp_path):
    run(tmp_path, "--steps", "5", "--keep-every", "2")
    kept = sorted(path.name for path in tmp_path.glob("step_*.pth"))
    assert kept == ["step_000002.pth", "step_000004.pth"]
    _, meta = read_checkpoint(tmp_path / "step_000004.pth")
    assert meta["step"] == 4
    assert read_checkpoint(tmp_path / "last.pth")[1]["step"] == 5


def test_step_benchmark_times_both_precisions(capsys):
    from wave_stereo_ros.tools.step_benchmark import main
    assert main(["--crop", "32", "64", "--batch-size", "1", "--train-iters", "1",
                 "--steps", "1", "--warmup", "0", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "crop 32x64, batch 1, 1 GRU iterations" in out and "CPU: " in out
    for precision in ("fp32", "bf16"):
        line = next(text for text in out.splitlines() if text.strip().startswith(precision))
        assert math.isfinite(float(line.split("last loss")[1]))
    assert "fp32 / bf16 median step time" in out


def test_select_checkpoint_prefers_the_trained_weights(tmp_path, capsys):
    from wave_stereo_ros.inference import DEFAULT_WEIGHTS
    from wave_stereo_ros.tools import select_checkpoint
    torch.manual_seed(0)
    untrained = tmp_path / "untrained.pth"
    save_checkpoint(untrained, WaveStereo(WaveStereoConfig()))
    for iterations in (8, 2):  # the engine's default, and a profile's
        assert select_checkpoint.main([str(untrained), str(DEFAULT_WEIGHTS), "--scenes", "2",
                                       "--crop", "64", "128", "--iterations",
                                       str(iterations)]) == 0
        lines = capsys.readouterr().out.splitlines()
        bad3 = [float(line.split("bad-3 ")[1].split(" %")[0]) for line in lines[:2]]
        assert bad3[1] < bad3[0] - 20, lines  # trained weights clearly beat random ones
        assert lines[2] == (f"best on 2 held-out 64x128 scenes at {iterations} iterations: "
                            f"{DEFAULT_WEIGHTS}")


def test_data_workers_start_after_opencv_has_run_threads_in_the_trainer(tmp_path):
    """A worker forked from a process with OpenCV's pool running used to hang for good."""
    script = (
        "import sys, cv2, numpy as np\n"
        "cv2.setNumThreads(2)\n"
        "cv2.GaussianBlur(np.zeros((1500, 1500), np.float32), (31, 31), 5)  # starts the pool\n"
        "from wave_stereo_ros.training.train import main\n"
        "sys.exit(main(sys.argv[1:]))\n")
    tiny = list(TINY)
    tiny[tiny.index("--workers") + 1] = "1"
    completed = subprocess.run(
        [sys.executable, "-c", script, "--out", str(tmp_path), *tiny, "--steps", "3",
         "--final-crop", "64", "160", "--final-crop-from", "2"],
        cwd=REPO, capture_output=True, text=True, timeout=180)
    assert completed.returncode == 0, completed.stderr[-2000:]
    assert [r["step"] for r in read_rows(tmp_path / "train.csv")] == ["1", "2", "3"]


def test_averaged_checkpoints_hold_the_mean_weights_and_the_last_run_record(tmp_path, capsys):
    from wave_stereo_ros.tools import average_checkpoints
    from wave_stereo_ros.tools.export_default import export_weights
    run(tmp_path, "--steps", "2", "--keep-every", "1")
    kept = [tmp_path / "step_000001.pth", tmp_path / "step_000002.pth"]
    out = tmp_path / "averaged.pth"
    assert average_checkpoints.main([*map(str, kept), "--out", str(out)]) == 0
    assert "the mean of 2 checkpoints (steps 1, 2)" in capsys.readouterr().out
    (first, _), (second, last_meta) = map(read_checkpoint, kept)
    averaged, meta = read_checkpoint(out)
    name = next(k for k in first if k.endswith("weight") and not torch.equal(first[k], second[k]))
    torch.testing.assert_close(averaged[name], (first[name] + second[name]) / 2)
    assert meta["averaged_steps"] == [1, 2] and meta["step"] == 2
    assert meta["args"] == last_meta["args"] and "optimiser" not in meta
    record = export_weights(out, tmp_path / "compact.pth", "test CPU")
    assert record["averaged_steps"] == [1, 2] and record["step"] == 2
    save_checkpoint(tmp_path / "other.pth", WaveStereo(WaveStereoConfig(hidden_dim=32)))
    assert average_checkpoints.main([str(kept[0]), str(tmp_path / "other.pth"),
                                     "--out", str(out)]) == 1
    assert "holds another architecture" in capsys.readouterr().err


def test_distillation_fits_the_teachers_prediction_on_every_pixel(tmp_path):
    from wave_stereo_ros.training.loss import sequence_loss
    from wave_stereo_ros.training.train import (
        build_optimiser,
        build_teacher,
        network_input,
        train_step,
    )
    args = build_parser().parse_args(["--out", str(tmp_path), *TINY, "--precision", "fp32",
                                      "--distill-from", "default", "--distill-weight", "2",
                                      "--distill-iters", "2"])
    teacher = build_teacher(args, torch.device("cpu"))
    assert not teacher.training and not any(p.requires_grad for p in teacher.parameters())
    batch = synthetic_batch((64, 128), 2)
    batch["valid"] = torch.zeros_like(batch["valid"])  # no ground truth: only the teacher
    torch.manual_seed(0)
    student = WaveStereo(WaveStereoConfig(hidden_dim=32)).train()
    optimiser, scheduler = build_optimiser(student, args)
    scaler = torch.amp.GradScaler("cpu", enabled=False)
    with torch.no_grad():
        left, right = network_input(batch["left"]), network_input(batch["right"])
        before = student(left, right, iterations=1)
        target = teacher(left, right, iterations=2).disparity
    losses = train_step(student, student, batch, optimiser, scheduler, scaler, args,
                        torch.device("cpu"), teacher)[0]
    expected = sequence_loss(before.init_disparity, before.iteration_disparities, target,
                             torch.ones_like(batch["valid"]))["loss"]
    torch.testing.assert_close(losses["distill"], expected, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(losses["loss"], 2 * expected, rtol=1e-4, atol=1e-4)


def test_a_distilled_run_logs_and_records_its_teacher(tmp_path):
    run(tmp_path, "--steps", "2", "--variant", "compact", "--init-weights",
        "wave_stereo_ros/weights/default.pth", "--distill-from", "default")
    rows = read_rows(tmp_path / "train.csv")
    assert all(math.isfinite(float(row["distill"])) and float(row["distill"]) > 0
               for row in rows)
    assert read_checkpoint(tmp_path / "last.pth")[1]["args"]["distill_from"] == "default"
