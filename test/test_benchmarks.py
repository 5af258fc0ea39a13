"""Smoke tests of the benchmark tools on tiny inputs with the real engine (bundled weights, CPU).

Timings are never held to a speed target: the tests check that every number a tool promises
is printed, finite and consistent with the others (a minimum no larger than its median, a
part no larger than its whole, a ratio equal to its terms), and that files are written.
"""

import json
import math
import re

import pytest
from helpers.bags import write_shifted_pair_bag

from wave_stereo_ros.inference import capabilities
from wave_stereo_ros.inference.runtime_choice import choose_runtime
from wave_stereo_ros.machine import cpu_name
from wave_stereo_ros.offline.parameters_file import read_parameters_file
from wave_stereo_ros.pipeline.bagio import open_reader
from wave_stereo_ros.settings import DEFAULTS
from wave_stereo_ros.share import share_file
from wave_stereo_ros.tools import backend_benchmark, engine_benchmark, replay_benchmark

NUMBER = r"(-?\d+(?:\.\d+)?)"


def numbers(text):
    """Return every decimal number in ``text``, in order."""
    return [float(value) for value in re.findall(NUMBER, text)]


def line_starting(out, prefix):
    """Return the one printed line that starts (after indentation) with ``prefix``."""
    lines = [line for line in out.splitlines() if line.strip().startswith(prefix)]
    assert len(lines) == 1, f"{prefix!r} in:\n{out}"
    return lines[0]


def percent_bounds(numerator, denominator, half_step):
    """Return the range of 100 * numerator / denominator that its rounded terms allow.

    The terms were printed rounded to ``2 * half_step``; the range is widened by the rounding
    of a percent printed to 0.1.
    """
    lowest = 100 * (numerator - half_step) / (denominator + half_step)
    highest = 100 * (numerator + half_step) / max(denominator - half_step, 1e-9)
    return lowest - 0.05, highest + 0.05


def test_benchmark_pair_has_the_positive_disparity_it_is_made_with():
    left, right = engine_benchmark.stereo_pair(8, 40, shift=12)
    assert left.shape == right.shape == (8, 40, 3)
    # d = x_left - x_right: the left pixel at x is the right one at x - 12.
    assert (left[:, 12:] == right[:, :-12]).all()
    assert not (left == right).all()


def test_engine_benchmark_reports_latency_memory_stages_and_throughput(capsys):
    assert engine_benchmark.main(["--height", "64", "--width", "96", "--iterations", "2",
                                  "--device", "cpu", "--repeats", "2", "--warmup", "1"]) is None
    out = capsys.readouterr().out
    # precision auto: bf16 where OpenVINO reports it for this CPU, else fp32.
    chosen = choose_runtime(capabilities.this_machine(), backend="torch", device="cpu")
    assert out.startswith(f"WAVE-Stereo 64x96, 2 iterations, cpu {chosen.precision}, ")
    assert ", 2 runs, load average " in out
    total_median, total_min = numbers(line_starting(out, "total"))
    network_median, network_min = numbers(line_starting(out, "network  median"))
    cpu_median, = numbers(line_starting(out, "CPU time"))
    for value in (total_median, total_min, network_median, network_min, cpu_median):
        assert math.isfinite(value) and value > 0
    # Every run's network time is part of its total, so the order statistics follow.
    assert network_min <= network_median <= total_median and total_min <= total_median
    rss, = numbers(line_starting(out, "peak process RSS"))
    assert rss > 0
    labels = engine_benchmark.STAGE_LABELS
    stage_lines = out.split("stage breakdown")[1].splitlines()[1:1 + len(labels)]
    for line, label in zip(stage_lines, labels.values()):
        assert line.strip().startswith(label), (line, label)
        ms = numbers(line[len("    ") + len(label):])[0]
        assert math.isfinite(ms) and ms > 0, line  # every stage ran under its profiler label
    gru = next(line for line in stage_lines if "GWCE + GRU" in line)
    pgcp = next(line for line in stage_lines if line.strip().startswith("PGCP"))
    assert gru.endswith(" per iteration, x2)") and pgcp.endswith(" per injection, x1)")
    gru_ms, gru_each = numbers(gru.split("GRU")[1])[:2]
    assert gru_each == pytest.approx(gru_ms / 2, abs=0.11)
    throughput = next(line for line in out.splitlines() if " GMAC -> " in line)
    gmac, achieved, pace, share = numbers(throughput)
    assert all(math.isfinite(v) and v > 0 for v in (gmac, achieved, pace, share))
    # GMAC/s is the MAC count over the median network time; the share is it over the matmul's.
    # Both are printed to 0.1, which at this tiny size is up to a quarter of their value.
    seconds = network_median / 1e3
    lowest, highest = (gmac - 0.05) / seconds / 1.02 - 0.05, (gmac + 0.05) / seconds * 1.02 + 0.05
    assert lowest <= achieved <= highest
    assert share == pytest.approx(100 * achieved / pace, abs=1.0, rel=0.05)


def test_backend_benchmark_table_has_a_row_per_configuration(tmp_path, capsys, monkeypatch):
    # The `backend_benchmark` console script; the torch backend runs (onnxruntime's export costs
    # several more seconds, and test_export covers that backend), and OpenVINO bf16 is made
    # to look as on an AVX2-only CPU: listed as not available, while the rest still runs.
    monkeypatch.setattr(capabilities, "openvino_capabilities",
                        lambda device="CPU": ("FP32", "INT8"))
    table_json = tmp_path / "table.json"
    assert backend_benchmark.main([
        "--configs", "torch:fp32", "openvino:bf16", "--sizes", "64x96", "--iterations", "1",
        "--rounds", "1", "--repeats", "2", "--threads", "1", "--device", "cpu", "--cache-dir",
        str(tmp_path / "cache"), "--json", str(table_json), "--worker-timeout", "120"]) == 0
    printed = capsys.readouterr()
    assert "round 1/1 done" in printed.err
    rows = [line for line in printed.out.splitlines() if line.startswith("| ")]
    assert len(rows) == 3, printed.out  # the header and the two configurations
    assert rows[2].startswith("| openvino:bf16 | 1 | not available here: OpenVINO CPU lacks "
                              "BF16 (it reports FP32, INT8) |"), rows[2]
    assert rows[0].startswith("| config | it | 64x96 median ms | min ms |")
    cells = rows[1].strip("| ").split(" | ")
    assert cells[:2] == ["torch:fp32", "1"], rows[1]
    assert "1 threads; 1 rounds x 2 frames per configuration" in printed.out
    stats = json.loads(table_json.read_text())
    assert [(row["config"], row["iterations"]) for row in stats] == [("torch:fp32", 1),
                                                                     ("openvino:bf16", 1)]
    assert stats[1]["sizes"]["64x96"]["error"].startswith("not available here")
    cell = stats[0]["sizes"]["64x96"]
    assert cell["frames"] == 2  # rounds × repeats
    assert math.isfinite(cell["median_ms"]) and 0 < cell["min_ms"] <= cell["median_ms"]
    assert cells[2:4] == [f"{cell['median_ms']:.0f}", f"{cell['min_ms']:.0f}"]
    # The reference row compared with itself: identical disparity.
    assert cell["vs_torch_fp32"] == {"max": 0.0, "mean": 0.0, "within_0.1": 100.0,
                                     "within_1": 100.0}
    assert cells[4:] == ["0", "0", "100.00", "100.00", "torch fp32 on cpu, network 64x96"]


def test_the_deprecated_benchmark_name_says_so_and_runs_the_backend_benchmark(capsys,
                                                                             monkeypatch):
    monkeypatch.setattr(backend_benchmark, "main", lambda argv=None: ("ran", argv))
    assert backend_benchmark.deprecated_main(["--rounds", "1"]) == ("ran", ["--rounds", "1"])
    assert "deprecated name, use backend_benchmark" in capsys.readouterr().err


def disparity_count(bag):
    reader = open_reader(bag)
    try:
        return sum(c.msgcount for c in reader.connections if c.topic == "/stereo/disparity")
    finally:
        reader.close()


def test_offline_benchmark_compares_replay_with_the_engine_alone(tmp_path, capsys,
                                                                 auto_choice_on_cpu):
    input_bag = write_shifted_pair_bag(tmp_path / "in", 2)
    scratch = tmp_path / "scratch"
    assert replay_benchmark.main([str(input_bag), str(scratch), "--device", "cpu",
                                  "--iterations", "1"]) == 0
    out = capsys.readouterr().out
    chosen = auto_choice_on_cpu  # the tools' defaults: auto
    assert line_starting(out, "device").strip() == (
        f"device {chosen.device} ({chosen.precision}), 2 pairs of 96x64")
    engine_hz, = numbers(line_starting(out, "engine alone:"))
    replay_hz, share = numbers(line_starting(out, "replay_bag:"))
    assert engine_hz > 0 and replay_hz > 0
    assert share == pytest.approx(100 * replay_hz / engine_hz, rel=0.01, abs=0.1)
    engine_s, wall_s, overhead_ms, engine_share = numbers(line_starting(out, "within the"))
    assert 0 <= engine_s <= wall_s and wall_s > 0 and overhead_ms >= 0
    # The seconds are printed to 0.01 s, the share from the unrounded ones.
    lowest, highest = percent_bounds(engine_s, wall_s, half_step=0.005)
    assert lowest <= engine_share <= highest
    assert "pairs: read 2, paired 2, processed 2, skipped 0" in out
    # The warm-up and the timed replay each wrote every pair.
    assert disparity_count(scratch) == disparity_count(f"{scratch}_timed") == 2


TABLE_HEADER = "frame  decode  inference  cloud  total  overhead  end-to-end  e2e-inference"


def node_table(out):
    """Read node_benchmark's per-frame table as {label: [7 values in ms]}."""
    lines = out.splitlines()
    start = lines.index(TABLE_HEADER) + 1
    table = {}
    for line in lines[start:]:
        label = line[:7].strip()
        if label not in ("warm-up", "median") and not label.isdigit():
            break
        table[label] = numbers(line[7:])
    return table


def check_node_row(row, stand_in_ms=None):
    decode, inference, cloud, total, overhead, end_to_end, e2e_minus = row
    assert len(row) == 7 and all(math.isfinite(value) for value in row)
    assert decode >= 0 and cloud >= 0 and inference > 0 and end_to_end > 0
    assert inference <= total
    # Each of the three values is printed to 0.1 ms from unrounded ones: 3 x 0.05 apart at most.
    assert overhead == pytest.approx(total - inference, abs=0.15 + 1e-9)
    assert e2e_minus == pytest.approx(end_to_end - inference, abs=0.15 + 1e-9)
    if stand_in_ms is not None:
        assert inference >= stand_in_ms  # the stand-in sleeps that long


def test_benchmark_node_with_the_real_engine_prints_one_row_per_frame(capsys,
                                                                      auto_choice_on_cpu):
    from wave_stereo_ros.tools import node_benchmark

    assert node_benchmark.main(["--width", "96", "--height", "64", "--frames", "1",
                                "--device", "cpu", "--iterations", "1"]) == 0
    out = capsys.readouterr().out
    chosen = auto_choice_on_cpu  # the node's defaults: auto
    assert out.startswith(f"96x64, auto backend, engine on {chosen.device} "
                          f"({chosen.precision}), 1 iterations, network scale 1,")
    assert f"; CPU {cpu_name()}\n" in out
    table = node_table(out)
    assert list(table) == ["warm-up", "1", "median"]
    for row in table.values():
        check_node_row(row)
    assert table["median"] == table["1"]  # one timed frame
    overhead, percent = numbers(line_starting(out, "node overhead"))
    # The node's process ran the network for the timed frame, tens of ms of CPU.
    node_cpu_ms, _ = numbers(line_starting(out, "CPU per timed frame:"))
    assert node_cpu_ms > 0
    assert overhead == table["median"][4]
    # The percent comes from the unrounded times, the table prints them to 0.1 ms.
    lowest, highest = percent_bounds(overhead, table["median"][1], half_step=0.05)
    assert lowest <= percent <= highest
    assert "stream:" not in out


def test_benchmark_node_stand_in_streams_and_reports_throughput(capsys):
    from wave_stereo_ros.tools import node_benchmark

    assert node_benchmark.main(["--width", "96", "--height", "64", "--frames", "1",
                                "--stand-in-ms", "5", "--all-outputs",
                                "--stream-seconds", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("96x64, auto backend, engine on stand-in (fp32), 8 iterations,")
    table = node_table(out)
    assert list(table) == ["warm-up", "1", "median"]
    for row in table.values():
        check_node_row(row, stand_in_ms=5.0)
    stream = line_starting(out, "stream:")
    sent, input_hz, seconds, node_hz, engine_hz, percent, dropped = numbers(stream)
    assert seconds == 1 and sent >= 1 and dropped >= 0 and dropped == int(dropped)
    # The engine rate comes from the median inference time, the input runs 1.25 times faster.
    assert engine_hz == pytest.approx(1e3 / table["median"][1], rel=0.02)
    assert input_hz == pytest.approx(1.25 * engine_hz, rel=0.02)
    assert 0 < node_hz * seconds <= sent  # every answer is to a set sent in the stream
    assert percent == pytest.approx(100 * node_hz / engine_hz, abs=1.0)


def test_cpu_name_gives_the_model_and_the_usable_cores():
    import os
    model, cores = cpu_name().rsplit(", ", 1)
    assert cores == f"{len(os.sched_getaffinity(0))} cores"
    with open("/proc/cpuinfo") as cpuinfo:  # Linux, as CI and the robots run
        assert f"model name\t: {model}\n" in cpuinfo.read()


def test_backend_benchmark_runs_the_profiles_and_sgbm_in_the_same_rounds(tmp_path, capsys):
    # The real-time profile (config/realtime.yaml: compact weights, its scale and iterations),
    # OpenCV SGBM (its 128 disparities need a wide image) and torch fp32 at the default
    # iterations, interleaved; then the ratios.
    table_json = tmp_path / "table.json"
    assert backend_benchmark.main([
        "--configs", "torch:fp32", "realtime", "sgbm", "--sizes", "64x256", "--iterations",
        str(DEFAULTS["iterations"]), "--rounds", "1", "--repeats", "1", "--threads", "1",
        "--device", "cpu", "--cache-dir", str(tmp_path / "cache"), "--worker-timeout",
        "300", "--json", str(table_json)]) == 0
    printed = capsys.readouterr().out
    rows = {line.strip("| ").split(" | ")[0]: line.strip("| ").split(" | ")
            for line in printed.splitlines() if line.startswith("| ")}
    realtime = read_parameters_file(share_file("config/realtime.yaml"))
    assert rows["realtime"][1] == str(realtime["iterations"]) and rows["sgbm"][1] == "–"
    scaled = "x".join(str(round(n * realtime["network_scale"])) for n in (64, 256))
    assert re.fullmatch(rf"openvino (fp32|bf16) on openvino:CPU, network {scaled}",
                        rows["realtime"][-1]), rows["realtime"]
    assert rows["sgbm"][-1] == "OpenCV StereoSGBM (sgbm_comparison)"
    assert rows["torch:fp32"][-1] == "torch fp32 on cpu, network 64x256"
    medians = {row["config"]: row["sizes"]["64x256"]["median_ms"]
               for row in json.loads(table_json.read_text())}
    assert all(ms > 0 for ms in medians.values()), medians
    full, mine, sgbm = medians["torch:fp32"], medians["realtime"], medians["sgbm"]
    assert (f"64x256: realtime takes 1/{full / mine:.1f} of torch:fp32 at "
            f"{DEFAULTS['iterations']} iterations") in printed
    assert f"64x256: realtime takes {mine / sgbm:.1f}x the time of SGBM" in printed
