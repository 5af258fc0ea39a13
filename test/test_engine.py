"""The engine: input checks, color handling, settings, devices, padding and disparity scaling."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from wave_stereo_ros.inference import StereoEngine, WeightsError
from wave_stereo_ros.inference import engine as engine_module
from wave_stereo_ros.inference.capabilities import this_machine
from wave_stereo_ros.inference.preprocess import IMAGENET_MEAN, IMAGENET_STD
from wave_stereo_ros.inference.runtime_choice import choose_runtime
from wave_stereo_ros.inference.scale_upsampling import guided_upsample
from wave_stereo_ros.model import (
    WaveStereo,
    WaveStereoConfig,
    fill_deterministic,
    read_checkpoint,
    save_checkpoint,
    variant_config,
)
from wave_stereo_ros.model.wave_stereo import StereoPrediction
from wave_stereo_ros.settings import DEFAULTS


@pytest.fixture(scope="module")
def engine():
    return StereoEngine.from_model(fill_deterministic(WaveStereo()), device="cpu",
                                   backend="torch", precision="fp32", iterations=2)


def _pair(h=64, w=96, seed=0):
    rng = np.random.default_rng(seed)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return left, np.roll(left, -3, axis=1)


@pytest.mark.parametrize("left, right, message", [
    (np.zeros((64, 96, 3), np.uint8), np.zeros((64, 80, 3), np.uint8), "differ in size"),
    (np.zeros((0, 96, 3), np.uint8), np.zeros((0, 96, 3), np.uint8), "empty"),
    (np.zeros((64, 96, 3), np.float32), np.zeros((64, 96, 3), np.float32), "dtype float32"),
    (np.zeros((64, 96, 4), np.uint8), np.zeros((64, 96, 4), np.uint8), r"shape \(64, 96, 4\)"),
    (np.zeros((31, 96, 3), np.uint8), np.zeros((31, 96, 3), np.uint8), "at least 32 px"),
    ([[0]], [[0]], "numpy array"),
])
def test_bad_input_is_a_clear_value_error(engine, left, right, message):
    with pytest.raises(ValueError, match=message):
        engine.infer(left, right)


def test_bad_color_order(engine):
    with pytest.raises(ValueError, match="color_order"):
        engine.infer(*_pair(), color_order="yuv")


def test_bgr_and_mono_inputs(engine):
    left, right = _pair()
    rgb = engine.infer(left, right)
    bgr = engine.infer(left[:, :, ::-1], right[:, :, ::-1], color_order="bgr")
    np.testing.assert_array_equal(rgb.disparity, bgr.disparity)
    mono = engine.infer(left[:, :, 0], right[:, :, 0])
    replicated = engine.infer(np.repeat(left[:, :, :1], 3, 2), np.repeat(right[:, :, :1], 3, 2))
    np.testing.assert_array_equal(mono.disparity, replicated.disparity)
    assert rgb.disparity.dtype == np.float32 and rgb.disparity.shape == (64, 96)
    assert rgb.confidence.dtype == np.float32
    assert np.all((rgb.confidence >= 0) & (rgb.confidence <= 1))
    assert set(rgb.timings_ms) == {"preprocess", "network", "postprocess", "total"}
    assert rgb.device == "cpu" and rgb.precision == "fp32"


def test_configure_between_frames_without_rebuilding(engine):
    model = engine._model
    engine.configure(iterations=4, pgcp_every=0, upsample_mode="standard")
    try:
        result = engine.infer(*_pair())
        assert engine._model is model
        assert result.iterations == 4 and result.pgcp_injections == 0
        assert engine.upsample_mode == "standard"
        # Settings are passed per call: the shared network's config is left alone.
        assert (model.config.context_upsample_mode, model.config.tf_refine_every) == (
            "consistency_guided", 3)
        with pytest.raises(ValueError, match="iterations"):
            engine.configure(iterations=0, pgcp_every=2)
        assert engine.pgcp_every == 0  # a rejected call changes nothing
        for bad in (dict(max_disparity=-1), dict(pgcp_every=-2), dict(upsample_mode="x"),
                    dict(max_disparity=float("nan")), dict(network_scale=0),
                    dict(network_scale=1.5), dict(scale_upsampling="nearest")):
            with pytest.raises(ValueError):
                engine.configure(iterations=7, **bad)
            assert engine.iterations == 4
        for name in ("iterations", "max_disparity", "pgcp_every", "upsample_mode",
                     "network_scale", "scale_upsampling", "backend", "backend_device"):
            with pytest.raises(AttributeError):
                setattr(engine, name, getattr(engine, name))
    finally:
        engine.configure(iterations=2, pgcp_every=3, upsample_mode="consistency_guided")


def test_device_and_precision_errors():
    model = WaveStereo()
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            StereoEngine.from_model(model, device="cuda")
        with pytest.raises(ValueError, match="CUDA is not available"):
            StereoEngine.from_model(model, device="cuda:1")
    with pytest.raises(ValueError, match="not supported"):
        StereoEngine.from_model(model, device="meta")
    with pytest.raises(ValueError, match="not 'auto'"):
        StereoEngine.from_model(model, device="gpu0")
    with pytest.raises(ValueError, match="fp16' needs CUDA"):
        StereoEngine.from_model(model, device="cpu", backend="torch", precision="fp16")
    with pytest.raises(ValueError, match="precision must be one of"):
        StereoEngine.from_model(model, device="cpu", backend="torch", precision="int8")
    auto = StereoEngine.from_model(model, device="auto", backend="torch")
    assert auto.device == ("cuda:0" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="either weights .* or model"):
        StereoEngine(weights="zeroshot.pth", model=model, device="cpu", backend="torch",
                     precision="fp32")


def test_engine_defaults_are_the_same_from_a_file_and_from_a_model():
    from_file = StereoEngine()
    from_model = StereoEngine.from_model(WaveStereo())
    settings = ("iterations", "max_disparity", "pgcp_every", "upsample_mode", "network_scale",
                "scale_upsampling", "backend_device")
    assert [getattr(from_file, k) for k in settings] == [getattr(from_model, k) for k in settings]
    assert [getattr(from_model, k) for k in settings] == [DEFAULTS[k] for k in settings]
    assert from_model.iterations == 8 and from_model.pgcp_every == 3
    # backend and precision default to auto, resolved for this machine alike.
    assert DEFAULTS["backend"] == DEFAULTS["precision"] == "auto"
    chosen = choose_runtime(this_machine())
    for engine in (from_file, from_model):
        assert (engine.backend, engine.precision) == (chosen.backend, chosen.precision)


def test_bf16_on_cpu_runs_close_to_fp32():
    net = fill_deterministic(WaveStereo())
    left, right = _pair(64, 64, seed=5)
    fp32 = StereoEngine.from_model(net, device="cpu", backend="torch", precision="fp32",
                                   iterations=1).infer(left, right)
    bf16 = StereoEngine.from_model(net, device="cpu", backend="torch", precision="bf16",
                                   iterations=1).infer(left, right)
    assert bf16.precision == "bf16"
    both = ~np.isnan(fp32.disparity) & ~np.isnan(bf16.disparity)
    assert both.mean() > 0.99
    gap = np.abs(fp32.disparity - bf16.disparity)[both]
    assert np.abs(fp32.disparity[both]).mean() > 10  # a flat map would not pass below
    assert np.median(gap) < 0.05  # measured: 0.010 px
    assert (gap < 1.0).mean() > 0.99  # measured: 99.8 %


def test_refuses_random_weights_unless_allowed(tmp_path, monkeypatch):
    # As on a checkout without the bundled file: the default path points nowhere.
    monkeypatch.setattr(engine_module, "DEFAULT_WEIGHTS", tmp_path / "absent" / "default.pth")
    with pytest.raises(WeightsError, match="no weights file.*zeroshot.pth"):
        StereoEngine(device="cpu", backend="torch", precision="fp32")
    engine = StereoEngine(device="cpu", backend="torch", precision="fp32",
                          allow_random_weights=True, iterations=1)
    assert np.isfinite(engine.infer(*_pair()).disparity).any()


def test_bundled_default_weights_ship_as_fp16_and_load_when_weights_is_empty():
    bundled = engine_module.DEFAULT_WEIGHTS
    assert bundled.is_file(), f"{bundled} is package data and must ship"
    assert bundled.stat().st_size <= 16 * 2**20
    state, _ = read_checkpoint(bundled)
    floats = [t for t in state.values() if t.is_floating_point()]
    assert floats and all(t.dtype == torch.float16 for t in floats)
    for empty in (None, ""):
        result = StereoEngine(weights=empty, device="cpu", backend="torch", precision="fp32",
                              iterations=1).infer(*_pair())
        assert result.disparity.shape == (64, 96)
        assert np.isfinite(result.disparity).mean() > 0.5


class KnownDisparity(torch.nn.Module):
    """Stand-in network returning a fixed disparity map at whatever size it is given."""

    def __init__(self, values):
        super().__init__()
        self.values = values
        self.seen = []
        self.config = WaveStereoConfig()

    def forward(self, left, right, iterations, pgcp_every, upsample_mode):
        self.seen.append(left.clone())
        h, w = left.shape[-2:]
        disp = torch.from_numpy(self.values[:h, :w]).view(1, 1, h, w)
        prob = torch.full((1, 48, h // 4, w // 4), 1 / 48)
        return StereoPrediction(disp, [disp], disp, disp[..., ::4, ::4], prob)


def _known_map(h, w):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return (20 + 0.3 * xs + 0.1 * ys + 5 * np.sin(xs / 7)).astype(np.float32)


def _expected_input(rgb):
    return (rgb.astype(np.float32) / 255 - IMAGENET_MEAN) / IMAGENET_STD


def test_padding_is_top_right_replicate_and_cropped_back():
    stub = KnownDisparity(_known_map(96, 320))
    engine = StereoEngine.from_model(stub, device="cpu", backend="torch", precision="fp32")
    left, right = _pair(70, 300)
    result = engine.infer(left, right)
    seen = stub.seen[-1][0].permute(1, 2, 0).numpy()
    assert seen.shape == (96, 320, 3)  # 26 rows on top, 20 columns on the right
    np.testing.assert_allclose(seen[26:, :300], _expected_input(left), atol=1e-6)
    np.testing.assert_allclose(seen[:26, :300], np.broadcast_to(seen[26:27, :300], (26, 300, 3)))
    np.testing.assert_allclose(seen[:, 300:], np.broadcast_to(seen[:, 299:300], (96, 20, 3)))
    np.testing.assert_array_equal(result.disparity, stub.values[26:, :300])
    assert result.network_size == (70, 300) and result.scale == 1.0


@pytest.mark.parametrize("settings, size, padded, scale", [
    (dict(max_disparity=384), (60, 200), (64, 224), 0.5),
    (dict(network_scale=0.5), (60, 200), (64, 224), 0.5),
    (dict(network_scale=0.5, max_disparity=384), (30, 100), (32, 128), 0.25),  # they compose
])
def test_max_disparity_above_192_and_network_scale_downscale_and_rescale(settings, size, padded,
                                                                         scale):
    stub = KnownDisparity(_known_map(256, 256))
    engine = StereoEngine.from_model(stub, device="cpu", backend="torch", **settings)
    left, right = _pair(120, 400)
    result = engine.infer(left, right)
    assert result.network_size == size and result.scale == pytest.approx(scale)
    seen = stub.seen[-1][0].permute(1, 2, 0).numpy()
    assert seen.shape == (*padded, 3)
    top = padded[0] - size[0]
    area = cv2.resize(left, size[::-1], interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(seen[top:, :size[1]], _expected_input(area), atol=1e-6)
    net_disp = stub.values[top:padded[0], :size[1]]
    expected = cv2.resize(net_disp, (400, 120), interpolation=cv2.INTER_LINEAR) / scale
    valid = expected <= engine.max_disparity
    assert valid.mean() > 0.9
    np.testing.assert_allclose(result.disparity[valid], expected[valid], rtol=1e-5, atol=1e-3)
    assert np.isnan(result.disparity[~valid]).all()


def test_max_disparity_below_192_marks_larger_disparities_nan():
    stub = KnownDisparity(_known_map(64, 96))
    engine = StereoEngine.from_model(stub, device="cpu", backend="torch", precision="fp32",
                                     max_disparity=40)
    result = engine.infer(*_pair(64, 96))
    beyond = stub.values > 40
    assert 0 < beyond.mean() < 1
    assert np.isnan(result.disparity[beyond]).all()
    np.testing.assert_array_equal(result.disparity[~beyond], stub.values[~beyond])
    assert (result.confidence[beyond] == 0).all()
    assert result.network_size == (64, 96) and result.scale == 1.0


def test_guided_upsampling_keeps_a_depth_edge_on_the_image_edge():
    # Full resolution: a bright object (disparity 30) right of column 47 on a dark
    # background (10); the network sees the 2× smaller pair, where the edge is blurred.
    h, w = 64, 96
    truth = np.where(np.arange(w) >= 47, 30.0, 10.0).astype(np.float32)[None].repeat(h, 0)
    rng = np.random.default_rng(0)
    left = np.where(truth[..., None] > 20, 200, 40) + rng.integers(0, 8, (h, w, 3))
    left = left.astype(np.uint8)
    small = cv2.resize(left, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    low = cv2.resize(truth, (w // 2, h // 2), interpolation=cv2.INTER_AREA) / 2
    low_t = torch.from_numpy(low)[None, None]
    guided = guided_upsample(low_t, small, left)[0, 0].numpy() * 2
    bilinear = cv2.resize(low, (w, h), interpolation=cv2.INTER_LINEAR) * 2
    band = slice(42, 52)
    guided_error = np.abs(guided - truth)[:, band].mean()
    bilinear_error = np.abs(bilinear - truth)[:, band].mean()
    assert bilinear_error > 1.5 and guided_error < 0.5 * bilinear_error
    flat = guided_upsample(torch.full((1, 1, 32, 48), 7.0), small, left)
    np.testing.assert_allclose(flat.numpy(), 7.0, atol=1e-3)
    stub = KnownDisparity(np.full((64, 64), 12.0, np.float32))
    engine = StereoEngine.from_model(stub, device="cpu", backend="torch", precision="fp32",
                                     network_scale=0.5,
                                     scale_upsampling="guided")
    result = engine.infer(left, left)
    assert result.disparity.shape == (h, w) and result.network_size == (32, 48)
    np.testing.assert_allclose(result.disparity, 24.0, atol=1e-3)


def test_confidence_ranks_pixels_by_error_on_the_bundled_sample():
    """Confidence means something: its top quarter is clearly more accurate than its bottom."""
    from wave_stereo_ros.offline.sgbm_comparison import load_motorcycle

    sample = load_motorcycle()
    result = StereoEngine(device="cpu", backend="torch", precision="fp32").infer(sample.left_rgb,
                          sample.right_rgb)
    known = np.isfinite(sample.disparity) & np.isfinite(result.disparity)
    error = np.abs(result.disparity - sample.disparity)[known]
    confidence = result.confidence[known]
    low, high = np.quantile(confidence, [0.25, 0.75])
    quarters = (confidence >= high, confidence < low)
    bad3 = [100 * np.mean(error[quarter] > 3) for quarter in quarters]
    epe = [error[quarter].mean() for quarter in quarters]
    # Measured with the bundled weights: bad-3 13.6 % against 19.9 %, EPE 2.07 against 3.49 px.
    assert bad3[0] < bad3[1] - 5, bad3
    assert epe[0] < epe[1] - 0.8, epe


def test_weights_names_the_bundled_files_and_a_path_is_a_file(tmp_path, monkeypatch):
    folder = engine_module.WEIGHTS_DIR
    assert engine_module.weights_path("") == engine_module.weights_path(None) == (
        engine_module.DEFAULT_WEIGHTS) == engine_module.weights_path("default") == (
        folder / "default.pth")
    assert engine_module.weights_path("compact") == folder / "compact.pth"
    assert engine_module.weights_path("runs/x/last.pth") == Path("runs/x/last.pth")
    assert engine_module.weights_path("./compact") == Path("compact")
    # A name whose file is missing is the same clear error as a missing path.
    monkeypatch.setattr(engine_module, "WEIGHTS_DIR", tmp_path)
    with pytest.raises(WeightsError, match=f"no weights file at {tmp_path / 'compact.pth'}"):
        StereoEngine(weights="compact", device="cpu", backend="torch", precision="fp32")
    compact = fill_deterministic(WaveStereo(variant_config("compact")))
    save_checkpoint(tmp_path / "compact.pth", compact)
    by_name = StereoEngine(weights="compact", device="cpu", backend="torch", precision="fp32",
                           iterations=1).infer(*_pair())
    built = StereoEngine.from_model(compact, device="cpu", backend="torch", precision="fp32",
                                    iterations=1).infer(*_pair())
    assert np.isfinite(by_name.disparity).mean() > 0.5
    np.testing.assert_allclose(by_name.disparity, built.disparity, atol=1e-2, equal_nan=True)
