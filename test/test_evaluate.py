"""Round trips: synthetic dataset → dataset_to_bag → replay_bag (stub engine) → evaluate.

The stub engine answers the synthetic ground truth plus a known error per row class:
+0.5, −1.5, +2.5, −3.25 px and a hole (NaN), cycling over rows. Ground truth is 60–62.4 px,
so 3.25 px exceeds both D1 thresholds (3 px and 5 %) in raw d — but not if the 6 px cx
offset of the Middlebury-like layouts were left in (5 % of 66 is 3.3), which the D1 check
therefore also guards. One round trip runs the real network (bundled weights) through the
``replay_bag`` command line instead, on textured pairs with a constant known shift.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers.bags import write_shifted_pair_bag
from helpers.datasets import BUILDERS, HAS_NONOCC, expected_gt, ground_truth, nonocc_mask
from helpers.engines import ErrorPatternEngine
from helpers.images import SHIFT_PX, shifted_pair

from wave_stereo_ros.offline import dataset_to_bag, evaluate, replay_bag, visualize
from wave_stereo_ros.offline.datasets import FORMATS
from wave_stereo_ros.offline.replay_bag import ReplayOptions, replay
from wave_stereo_ros.pipeline.bagio import BagError


def expected_metrics(gt, mask=None):
    """Work out the metrics from how many scored pixels fall in each error class."""
    scored = np.isfinite(gt) if mask is None else np.isfinite(gt) & mask
    rows = np.arange(gt.shape[0]) % 5
    n = [int(scored[rows == k].sum()) for k in range(5)]  # pixels per class
    pixels = sum(n)
    return {
        "epe": (0.5 * n[0] + 1.5 * n[1] + 2.5 * n[2] + 3.25 * n[3]) / (pixels - n[4]),
        "bad1": 100 * (n[1] + n[2] + n[3] + n[4]) / pixels,
        "bad2": 100 * (n[2] + n[3] + n[4]) / pixels,
        "bad3": 100 * (n[3] + n[4]) / pixels,
        "d1": 100 * (n[3] + n[4]) / pixels,
        "density": 100 * (pixels - n[4]) / pixels,
    }


def test_expected_metrics_for_the_plain_pattern_are_the_round_numbers():
    # 25 rows × 38 known columns: 190 pixels per class.
    assert expected_metrics(ground_truth()) == pytest.approx(
        {"epe": 1.9375, "bad1": 80.0, "bad2": 60.0, "bad3": 40.0, "d1": 40.0, "density": 80.0})
    assert expected_metrics(ground_truth(), nonocc_mask()) == pytest.approx(
        {"epe": 1.9375, "bad1": 75.0, "bad2": 50.0, "bad3": 25.0, "d1": 25.0, "density": 100.0})


def run_round_trip(format, tmp_path, storage="mcap"):
    dataset, names = BUILDERS[format](tmp_path / "dataset")
    input_bag, output_bag = tmp_path / "input_bag", tmp_path / "output_bag"
    assert dataset_to_bag.main([format, str(dataset), str(input_bag), "--storage", storage]) == 0
    engine = ErrorPatternEngine()
    summary = replay(input_bag, output_bag, engine, ReplayOptions(storage=storage))
    assert (summary.paired, summary.processed, engine.calls) == (len(names),) * 3
    return dataset, names, output_bag


def check_summary(summary, format, frames):
    expected = expected_metrics(expected_gt(format))
    assert summary["frames"] == frames and summary["missing_predictions"] == 0
    for key, value in expected.items():
        assert summary[key] == pytest.approx(value, abs=1e-9), key
    if format in HAS_NONOCC:
        for key, value in expected_metrics(expected_gt(format), nonocc_mask()).items():
            assert summary["noc"][key] == pytest.approx(value, abs=1e-9), key
    else:
        assert "noc" not in summary


@pytest.mark.parametrize("format", FORMATS)
def test_round_trip_metrics_equal_the_constructed_errors(format, tmp_path, capsys):
    dataset, names, output_bag = run_round_trip(format, tmp_path)
    out_dir = tmp_path / "from_topic"
    assert evaluate.main([str(output_bag), "--gt-topic", "/stereo/gt/disparity",
                          "--output", str(out_dir)]) == 0
    printed = capsys.readouterr().out
    assert f"frames: {len(names)}" in printed and "bad3" in printed
    check_summary(json.loads((out_dir / "summary.json").read_text()), format, len(names))

    files_dir = tmp_path / "from_files"
    assert evaluate.main([str(output_bag), "--gt-dir", str(dataset), "--format", format,
                          "--output", str(files_dir)]) == 0
    summary = json.loads((files_dir / "summary.json").read_text())
    check_summary(summary, format, len(names))

    rows = (files_dir / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("frame,stamp,scene,missing_prediction,epe,bad1,bad2,bad3,d1")
    assert [row.split(",")[2] for row in rows[1:]] == names
    pngs = sorted(path.name for path in files_dir.glob("*.png"))
    assert len(pngs) == 2 * len(names) + 1 and "per_frame_error.png" in pngs
    assert all((files_dir / name).stat().st_size > 100 for name in pngs)
    import cv2

    error_map = cv2.imread(str(files_dir / [n for n in pngs if n.endswith("_error.png")][0]))
    frame_width = ground_truth().shape[1]
    assert error_map.shape[1] > frame_width + 40  # the frame plus its color bar and labels


def test_pictures_carry_the_frames_metrics_and_a_color_bar_in_px(tmp_path, monkeypatch):
    _, names, output_bag = run_round_trip("middlebury", tmp_path)
    figures = []
    write_figure = evaluate.write_figure

    def recording(path, rgb, color_map, low, high, unit, title):
        figures.append((Path(path), rgb.shape[:2], color_map, (low, high), unit, title))
        write_figure(path, rgb, color_map, low, high, unit, title)

    monkeypatch.setattr(evaluate, "write_figure", recording)
    evaluate.evaluate(output_bag, tmp_path / "eval", evaluate.EvaluationOptions(
        gt_topic="/stereo/gt/disparity"))
    # Every frame has the pattern's metrics (see the round numbers above); GT 60.125–62.4375.
    scores = "EPE 1.94 px, bad-1 80.0 %, bad-3 40.0 %, D1 40.0 %, density 80.0 %"
    assert len(figures) == 2 * len(names)
    for index, name in enumerate(names):
        stem = f"{index:05d}_{name.replace('/', '_')}"
        (disparity, *d_rest), (error, *e_rest) = figures[2 * index:2 * index + 2]
        # Drawn under a temporary name, renamed once on disk (a full disk leaves no half file).
        assert (disparity.name, error.name) == (f".{stem}_disparity.partial.png",
                                                f".{stem}_error.partial.png")
        assert (tmp_path / "eval" / f"{stem}_disparity.png").is_file()
        assert not disparity.exists()
        size, color_map, value_range, unit, title = d_rest
        assert (color_map, unit) == ("turbo", "disparity (px)")
        assert value_range == pytest.approx((60.125, 62.4375))
        assert title.split("\n") == [f"{name}: predicted disparity (black = invalid)", scores]
        _, color_map, value_range, unit, title = e_rest
        assert (color_map, unit) == ("inferno", "|error| (px)")
        assert value_range == (0.0, visualize.ERROR_SCALE_PX)
        assert title.split("\n") == [
            f"{name}: |prediction - ground truth| (white = hole, black = not scored)", scores]
        for kind in ("disparity", "error"):
            picture = cv2.imread(str(tmp_path / "eval" / f"{stem}_{kind}.png"))
            assert picture.shape[1] > size[1] + 40  # the frame plus its bar


def test_write_figure_draws_the_title_and_a_color_bar_labelled_in_the_unit(tmp_path,
                                                                         monkeypatch):
    from matplotlib.figure import Figure

    drawn = []
    savefig = Figure.savefig

    def recording(figure, *args, **kwargs):
        drawn.append([(axis.get_label(), axis.get_title(), axis.get_ylabel(), axis.get_ylim())
                      for axis in figure.axes])
        return savefig(figure, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", recording)
    rgb = visualize.colorize_disparity(ground_truth(), 60.0, 62.5)
    path = tmp_path / "frame.png"
    visualize.write_figure(path, rgb, "turbo", 60.0, 62.5, "disparity (px)",
                           "frame0: predicted disparity\nEPE 1.94 px, bad-3 40.0 %")
    (image_axis, bar_axis), = drawn
    assert image_axis[1] == "frame0: predicted disparity\nEPE 1.94 px, bad-3 40.0 %"
    assert bar_axis[0] == "<colorbar>" and bar_axis[2] == "disparity (px)"
    assert bar_axis[3] == pytest.approx((60.0, 62.5))
    png = cv2.imread(str(path))
    assert png.shape[1] > rgb.shape[1] + 40 and png.shape[0] > rgb.shape[0]


def test_real_network_replayed_from_the_command_line_scores_a_known_shift(tmp_path, capsys,
                                                                          auto_choice_on_cpu):
    # replay_bag.main builds its own engine here: the real StereoEngine, bundled weights.
    frames = 3
    input_bag = write_shifted_pair_bag(tmp_path / "in", frames)
    assert replay_bag.main([str(input_bag), str(tmp_path / "out"), "--device", "cpu",
                            "--iterations", "2"]) == 0
    printed = capsys.readouterr()
    chosen = auto_choice_on_cpu
    assert (f"replay_bag: engine on {chosen.device} ({chosen.precision}) "
            f"[{chosen.reason}]") in printed.err
    assert (f"pairs: read {frames}, paired {frames}, processed {frames}, skipped 0; "
            "messages rejected 0") in printed.out
    assert evaluate.main([str(tmp_path / "out"), "--gt-topic", "/stereo/gt/disparity",
                          "--output", str(tmp_path / "eval"), "--max-images", "1"]) == 0
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["frames"] == frames and summary["missing_predictions"] == 0
    # Measured with the bundled weights at 2 iterations: EPE 0.56–0.78 px and bad-3 2.3–2.8 %
    # per pair, every pixel predicted; seeded random weights give an EPE near 74 px.
    assert summary["epe"] < 2.0 and summary["bad3"] < 10.0 and summary["density"] > 99.0
    rows = (tmp_path / "eval" / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    per_frame = [dict(zip(header, row.split(","))) for row in rows[1:]]
    assert [row["scene"] for row in per_frame] == [f"shifted{i}" for i in range(frames)]
    assert all(0 < float(row["epe"]) < 2.0 for row in per_frame)
    # The scores are those of the engine's own answers: the bag kept d, and the 2 px cx
    # offset taken out for the DisparityImage was put back. The same auto choice as the
    # replay's (bf16 where OpenVINO reports it), so that the answers are the same.
    from wave_stereo_ros.inference import StereoEngine

    engine = StereoEngine(device="cpu", iterations=2)
    assert (engine.device, engine.precision) == (chosen.device, chosen.precision)
    errors = []
    for index in range(frames):
        left, right, gt = shifted_pair(index)
        errors.append(np.abs(engine.infer(left, right).disparity - gt)[np.isfinite(gt)])
    errors = np.concatenate(errors)
    assert summary["pixels"] == errors.size == frames * 64 * (96 - SHIFT_PX)
    assert summary["epe"] == pytest.approx(np.nanmean(errors), rel=1e-4)
    assert summary["bad3"] == pytest.approx(100 * np.mean(~(errors <= 3)), abs=0.05)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_both_storages_round_trip(storage, tmp_path):
    _, names, output_bag = run_round_trip("middlebury", tmp_path, storage)
    summary = evaluate.evaluate(output_bag, tmp_path / "eval", evaluate.EvaluationOptions(
        gt_topic="/stereo/gt/disparity"))
    check_summary(summary, "middlebury", len(names))


def test_ground_truth_in_another_bag_and_without_camera_infos(tmp_path):
    dataset, names = BUILDERS["middlebury"](tmp_path / "dataset")
    input_bag, output_bag = tmp_path / "input_bag", tmp_path / "output_bag"
    dataset_to_bag.main(["middlebury", str(dataset), str(input_bag)])
    replay(input_bag, output_bag, ErrorPatternEngine(), ReplayOptions(copy_inputs=False))
    options = evaluate.EvaluationOptions(gt_topic="/stereo/gt/disparity")
    with pytest.raises(BagError, match="topic /stereo/gt/disparity is not in the bag"):
        evaluate.evaluate(output_bag, tmp_path / "a", options)
    options.gt_bag = str(input_bag)
    summary = evaluate.evaluate(output_bag, tmp_path / "b", options)
    check_summary(summary, "middlebury", len(names))


def test_missing_cx_offset_is_explained_and_can_be_given(tmp_path):
    dataset, _ = BUILDERS["middlebury"](tmp_path / "dataset")
    input_bag, output_bag = tmp_path / "input_bag", tmp_path / "output_bag"
    dataset_to_bag.main(["middlebury", str(dataset), str(input_bag)])
    replay(input_bag, output_bag, ErrorPatternEngine(), ReplayOptions())
    # Evaluate against the GT topic while pointing the camera_info topics elsewhere.
    options = evaluate.EvaluationOptions(gt_topic="/stereo/gt/disparity",
                                         left_info_topic="/none", right_info_topic="/none")
    with pytest.raises(evaluate.EvaluationError, match="--cx-offset"):
        evaluate.evaluate(output_bag, tmp_path / "a", options)
    options.cx_offset = -6.0
    check_summary(evaluate.evaluate(output_bag, tmp_path / "b", options), "middlebury", 2)
    options.cx_offset = 0.0  # the wrong offset changes D1 (5 % of 66 px is above 3.25 px)
    assert evaluate.evaluate(output_bag, tmp_path / "c", options)["d1"] == pytest.approx(20.0)


def test_region_of_interest_restricts_scoring(tmp_path):
    _, _, output_bag = run_round_trip("sceneflow", tmp_path)
    summary = evaluate.evaluate(output_bag, tmp_path / "roi", evaluate.EvaluationOptions(
        gt_topic="/stereo/gt/disparity", roi=(10, 0, 20, 4)))  # rows 0-3: no holes
    assert summary["pixels"] == 2 * 20 * 4
    assert (summary["density"], summary["bad3"]) == pytest.approx((100.0, 25.0))


def test_a_skipped_pair_counts_as_holes(tmp_path):
    dataset, _ = BUILDERS["kitti2015"](tmp_path / "dataset")
    input_bag, output_bag = tmp_path / "input_bag", tmp_path / "output_bag"
    dataset_to_bag.main(["kitti2015", str(dataset), str(input_bag)])

    class FailSecond(ErrorPatternEngine):
        def infer(self, left, right, color_order="rgb"):
            if self.calls == 1:
                self.calls += 1
                raise RuntimeError("CUDA out of memory")
            return super().infer(left, right, color_order)

    summary = replay(input_bag, output_bag, FailSecond(), ReplayOptions())
    assert summary.processed == 1 and sum(summary.skipped.values()) == 1
    assert summary.skipped == {"inference": 1}
    assert "CUDA out of memory" in summary.examples["inference"]
    result = evaluate.evaluate(output_bag, tmp_path / "eval", evaluate.EvaluationOptions(
        gt_topic="/stereo/gt/disparity"))
    assert result["frames"] == 2 and result["missing_predictions"] == 1
    plain = expected_metrics(ground_truth())
    assert result["density"] == pytest.approx(plain["density"] / 2)
    assert result["bad1"] == pytest.approx((plain["bad1"] + 100) / 2)


def with_gt_image(output_bag, path, encoding, gt):
    """Copy a replayed bag to `path`, adding `gt` as an `encoding` image on /gt/raw per frame."""
    from wave_stereo_ros.pipeline.bagio import BagWriter, open_reader, read_messages
    from wave_stereo_ros.pipeline.image_codec import image_message
    from wave_stereo_ros.pipeline.typestore import deserialize

    reader = open_reader(output_bag)
    with BagWriter(path) as bag:
        for connection in reader.connections:
            bag.copy_topic(connection)
        for connection, log_time, raw in read_messages(reader, reader.connections):
            bag.write_raw(connection.topic, log_time, raw)
            if connection.topic == "/stereo/gt/disparity":
                header = deserialize(raw, connection.msgtype).header
                bag.write("/gt/raw", log_time, image_message(header, gt, encoding))
    reader.close()
    return path


def test_32fc1_ground_truth_image_is_raw_disparity(tmp_path):
    _, names, output_bag = run_round_trip("middlebury", tmp_path)
    gt = np.nan_to_num(ground_truth(), nan=0.0)  # 0 = unknown in 32FC1
    with_image = with_gt_image(output_bag, tmp_path / "with_image", "32FC1", gt)
    summary = evaluate.evaluate(with_image, tmp_path / "eval",
                                evaluate.EvaluationOptions(gt_topic="/gt/raw"))
    check_summary(summary, "middlebury", len(names))


@pytest.mark.parametrize("encoding, columns, text", [
    ("32FC1", 32, "the prediction is 40x25 but its ground truth is 32x25"),
    ("mono16", None, "/gt/raw holds 'mono16' images, but disparity is read from 32FC1 images"),
])
def test_ground_truth_of_another_size_or_encoding_is_a_clear_error(tmp_path, capsys, encoding,
                                                                   columns, text):
    _, _, output_bag = run_round_trip("middlebury", tmp_path)
    gt = np.nan_to_num(ground_truth(), nan=0.0)[:, :columns]
    changed = with_gt_image(output_bag, tmp_path / "changed", encoding,
                            gt.astype(np.uint16) if encoding == "mono16" else gt)
    assert evaluate.main([str(changed), "--gt-topic", "/gt/raw",
                          "--output", str(tmp_path / "eval")]) == 1
    assert text in capsys.readouterr().err


def test_evaluate_refuses_ambiguous_or_missing_sources(tmp_path, capsys):
    _, _, output_bag = run_round_trip("booster", tmp_path)
    assert evaluate.main([str(output_bag)]) == 1
    assert "exactly one ground-truth source" in capsys.readouterr().err
    assert evaluate.main([str(output_bag), "--gt-topic", "/nope"]) == 1
    assert "topic /nope is not in the bag" in capsys.readouterr().err
    # The dataset's parent folder: scene names gain a "dataset/" prefix and do not match.
    assert evaluate.main([str(output_bag), "--gt-dir", str(tmp_path), "--format",
                          "booster"]) == 1
    assert "pass the same PATH that dataset_to_bag was given" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert evaluate.main([str(output_bag), "--gt-dir", str(tmp_path / "empty"), "--format",
                          "booster"]) == 1
    assert "No booster scenes" in capsys.readouterr().err


def test_bundled_sample_reproduces_the_model_cards_side_by_side_scores(tmp_path, capsys):
    shipped = json.loads((Path(evaluate.__file__).parents[1] / "weights" / "metrics.json")
                         .read_text())["motorcycle"]
    scores_path = tmp_path / "scores.json"
    # fp32 pinned: the card's scores are fp32 ones, and a CPU with bf16 would pick bf16 (its
    # bad-1 is about 0.1 point away, on a 2-core AMD EPYC with avx512_bf16).
    assert evaluate.main(["--bundled-sample", "--device", "cpu", "--precision", "fp32",
                          "--json", str(scores_path)]) == 0
    table = capsys.readouterr().out
    assert "| OpenCV StereoSGBM (reference settings) | 26.8 | 25.3 | 24.6 | 6.10 |" in table
    scores = json.loads(scores_path.read_text())
    network, = scores["wave_stereo"]
    assert network["iterations"] == 8
    assert network["pixels"] == scores["sgbm"]["pixels"]
    for key in ("bad1", "bad2", "bad3", "epe"):
        assert network[key] == pytest.approx(shipped["wave_stereo"][0][key], abs=0.1), key
        assert scores["sgbm"][key] == pytest.approx(shipped["sgbm"][key], abs=1e-6), key
    assert network["bad3"] < scores["sgbm"]["bad3"], "the bundled weights must beat SGBM's bad-3"
    # The v2 bar (issue 15); the shipped weights score 33.8 %, 13.3 % and 2.41 px.
    assert network["bad1"] <= 40.0 and network["bad3"] <= 15.0 and network["epe"] <= 2.5, network


def test_the_realtime_profile_reproduces_the_compact_model_cards_scores(tmp_path, capsys):
    # config/realtime.yaml's settings (compact weights, scale, iterations, backend auto), fp32
    # pinned so that an AMX machine (auto: bf16) reproduces the card's AVX2 numbers too.
    package = Path(evaluate.__file__).parents[1]
    shipped = json.loads((package / "weights" / "compact_metrics.json").read_text())["motorcycle"]
    realtime = package.parent / "config" / "realtime.yaml"
    scores_path = tmp_path / "scores.json"
    assert evaluate.main(["--bundled-sample", "--params-file", str(realtime), "--precision",
                          "fp32", "--json", str(scores_path)]) == 0
    printed = capsys.readouterr()
    assert "weights=compact" in printed.out and "network_scale=0.75" in printed.out
    assert "evaluate: engine on openvino:CPU (fp32) [backend auto: openvino" in printed.err
    scores = json.loads(scores_path.read_text())
    network, = scores["wave_stereo"]
    assert network["iterations"] == shipped["wave_stereo"][0]["iterations"] == 3
    for key in ("bad1", "bad2", "bad3", "epe"):
        assert network[key] == pytest.approx(shipped["wave_stereo"][0][key], abs=0.1), key
    assert network["bad3"] < scores["sgbm"]["bad3"], "the compact weights must beat SGBM's bad-3"


def test_bundled_sample_and_a_results_bag_exclude_each_other(tmp_path, capsys):
    for argv in (["--bundled-sample", str(tmp_path)], []):
        with pytest.raises(SystemExit) as stop:
            evaluate.main(argv)
        assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "not both" in err and "RESULTS_BAG is required" in err


def test_evaluate_help_and_bag_scoring_do_not_load_torch():
    import subprocess
    import sys

    code = ("import sys\n"
            "from wave_stereo_ros.offline import evaluate\n"
            "evaluate.build_parser().format_help()\n"
            "print(sorted(m for m in ('torch', 'timm') if m in sys.modules))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.stdout.strip() == "[]", result.stdout + result.stderr


def test_a_result_file_whose_writer_raises_leaves_nothing_behind(tmp_path):
    # _written has no public form: the drawing code that could raise runs inside it.
    target = tmp_path / "per_frame_error.png"
    with pytest.raises(ValueError, match="drawing failed"):
        with evaluate._written(target) as partial:
            partial.write_bytes(b"half a png")
            raise ValueError("drawing failed")
    assert list(tmp_path.iterdir()) == []
