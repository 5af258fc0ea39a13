"""Dataset mixing through the offline readers, export of default weights, the SGBM baseline."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from wave_stereo_ros.inference import StereoEngine
from wave_stereo_ros.model import WaveStereo, WaveStereoConfig, read_checkpoint, save_checkpoint
from wave_stereo_ros.offline.pfm import write_pfm
from wave_stereo_ros.offline.sample import load_motorcycle
from wave_stereo_ros.offline.sgbm_comparison import score_with_holes_as_zero, sgbm_disparity
from wave_stereo_ros.tools.export_default import card_paths, export_weights, model_card
from wave_stereo_ros.training.augment import AugmentConfig
from wave_stereo_ros.training.data import TrainingMixture, build_source, parse_source_spec


def write_middlebury_scene(folder, left, right, disparity):
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "im0.png"), cv2.cvtColor(left, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / "im1.png"), cv2.cvtColor(right, cv2.COLOR_RGB2BGR))
    write_pfm(folder / "disp0GT.pfm", disparity)
    (folder / "calib.txt").write_text(
        "cam0=[500 0 80; 0 500 48; 0 0 1]\ncam1=[500 0 80; 0 500 48; 0 0 1]\n"
        "doffs=0\nbaseline=100\nwidth=160\nheight=96\nndisp=64\n")


def test_source_specs_parse_weights_and_reject_unknown_formats():
    assert parse_source_spec("synthetic") == ("synthetic", "", 1.0)
    assert parse_source_spec("kitti2015:/data/k:2.5") == ("kitti2015", "/data/k", 2.5)
    with pytest.raises(ValueError, match="needs a folder"):
        parse_source_spec("sceneflow")
    with pytest.raises(ValueError, match="unknown format"):
        parse_source_spec("flyingchairs:/x")


def test_mixture_draws_real_scenes_through_the_readers_by_weight(tmp_path):
    # A constant-disparity scene that the synthetic generator would never produce.
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (96, 160, 3), dtype=np.uint8)
    right = np.roll(left, -7, axis=1)
    disparity = np.full((96, 160), 7.0, np.float32)
    disparity[:, :10] = np.inf  # unknown ground truth must stay invalid
    write_middlebury_scene(tmp_path / "Scene1", left, right, disparity)
    crop = (64, 96)
    sources = [build_source("synthetic:1", crop, seed=0),
               build_source(f"middlebury:{tmp_path}:3", crop, seed=0)]
    config = AugmentConfig(crop_size=crop, min_log2_scale=0.0, max_log2_scale=0.0,
                           stretch_probability=0.0)
    mixture = TrainingMixture(sources, config, length=200, seed=1)
    real = 0
    for index in range(40):
        item = mixture[index]
        assert item["left"].shape == (3, 64, 96) and item["left"].dtype == torch.uint8
        values = item["disparity"][item["valid"]]
        if values.numel() and torch.allclose(values, torch.tensor(7.0)):
            real += 1
    assert 20 <= real <= 38  # weight 3 of 4: about 30 of 40


def test_export_writes_small_fp16_weights_the_engine_loads(tmp_path):
    model = WaveStereo(WaveStereoConfig(train_iters=2))
    save_checkpoint(tmp_path / "last.pth", model, step=7, wall_seconds=90.0,
                    args={"seed": 3, "dataset": None, "crop": [64, 128], "steps": 10,
                          "final_crop": [96, 160], "final_crop_from": 6, "precision": "bf16",
                          "distill_from": None, "distill_weight": 0.5})
    record = export_weights(tmp_path / "last.pth", tmp_path / "default.pth", "test CPU")
    assert record["step"] == 7 and record["seed"] == 3 and record["dataset"] == ["synthetic"]
    assert "distill_weight" not in record  # no teacher
    state, meta = read_checkpoint(tmp_path / "default.pth")
    assert all(v.dtype == torch.float16 for v in state.values() if v.is_floating_point())
    assert (tmp_path / "default.pth").stat().st_size <= 16 * 2**20
    assert meta["training"]["step"] == 7
    engine = StereoEngine(weights=str(tmp_path / "default.pth"), device="cpu", backend="torch",
                          precision="fp32", iterations=1)
    pair = np.random.default_rng(0).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    assert engine.infer(pair, pair).disparity.shape == (64, 96)
    scores = {"wave_stereo": [dict(bad1=90.0, bad2=80.0, bad3=70.0, epe=9.0, density=100.0,
                                   iterations=8)],
              "sgbm": dict(bad1=26.8, bad2=25.3, bad3=24.6, epe=6.1, density=79.5)}
    card = model_card(record, scores, [], [])
    assert "do not reach the SGBM bad-3 bar" in card and "| 70.0 |" in card
    assert "crop 64×128 (96×160 from step 6)" in card and "precision bf16" in card
    scores["wave_stereo"][0]["bad3"] = 20.0
    card = model_card(record, scores, [], [])
    assert "These weights beat the SGBM bad-3 bar." in card and "do not reach" not in card
    assert "from random initialisation" in card
    compact = {**record, "variant": "compact",
               "lineage": [{"variant": "full", "tensors_copied": 500, "tensors_sliced": 111}]}
    card = model_card(compact, scores, [], [], "compact", Path("config/realtime.yaml"),
                      {"network_scale": 0.75, "iterations": 3})
    assert card.startswith("# WAVE-Stereo compact weights (`compact.pth`)")
    assert "starting from the full variant's weights: 500 tensors the two share copied, " \
           "111 narrower ones" in card
    assert "evaluate --bundled-sample --params-file config/realtime.yaml`" in card
    continued = {**compact, "lineage": compact["lineage"] + [{"variant": "compact", "step": 9}]}
    assert "111 narrower ones" in model_card(continued, scores, [], [], "compact")
    assert "- weights: the mean of the checkpoints at steps 5, 7 (stochastic weight " \
           "averaging" in model_card({**record, "averaged_steps": [5, 7]}, scores, [], [])
    assert "- distilled from default: its 4-iteration prediction a second target on every " \
           "pixel, weight 0.5" in model_card({**record, "distill_from": "default",
                                              "distill_iters": 4, "distill_weight": 0.5},
                                             scores, [], [])
    assert "runs as config/realtime.yaml sets it (network_scale 0.75, iterations 3)" in card
    assert card_paths(Path("w/compact.pth")) == (Path("w/COMPACT_MODEL_CARD.md"),
                                                 Path("w/compact_metrics.json"))
    assert card_paths(Path("w/default.pth")) == (Path("w/MODEL_CARD.md"), Path("w/metrics.json"))


def test_sgbm_baseline_reproduces_the_issue_reference():
    sample = load_motorcycle()
    scores = score_with_holes_as_zero(sgbm_disparity(sample.left_rgb, sample.right_rgb),
                                      sample.disparity)
    assert scores["bad3"] == pytest.approx(24.6, abs=0.05)
    assert scores["epe"] == pytest.approx(6.10, abs=0.01)
