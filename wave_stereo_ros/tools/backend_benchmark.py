"""Backends and profiles side by side: ``ros2 run wave_stereo_ros backend_benchmark``.

Prints one table: rows are configurations, columns the network sizes, each with the median
and minimum frame time (``StereoResult.timings_ms['total']``) and the disparity's agreement
with torch fp32 at the same size and iterations (max and mean |Δ|, % of pixels within 0.1 px
and 1 px). A configuration is one of

- ``backend[/backend_device]:precision[@weights]``, run at each of ``--iterations``
  (``openvino:fp32@compact``: the compact variant's bundled weights);
- ``defaults``: the node with no parameters (backend and precision ``auto``);
- ``realtime``: the engine settings of config/realtime.yaml;
- ``sgbm``: OpenCV StereoSGBM with the settings of ``sgbm_comparison``, the classical
  reference.

The last column says what each row ran as (backend, precision, network size). Every
configuration runs in its own process, once per round, and the rounds visit the
configurations in turn, so load on the machine hits all of them alike. The first frame of
each process (export, compilation, warm-up) is not timed. The input is the bundled Motorcycle
pair resized to each size; without ``--weights`` the bundled default weights are used. A
precision this CPU's runtime does not report (OpenVINO bf16 without AMX or avx512_bf16) is
listed as not available here, and the rest still run. Below the table, the realtime and
defaults rows are compared with torch fp32 at the default iterations and with SGBM.
``benchmark``, its old name, still runs it as a deprecated alias for one release.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..inference.capabilities import torch_bf16_note, unavailable
from ..machine import cpu_name
from ..offline.parameters_file import engine_settings
from ..settings import DEFAULTS, SETTINGS, add_arguments, argument_type
from ..share import share_file

DEFAULTS_PROFILE, REALTIME_PROFILE, SGBM = "defaults", "realtime", "sgbm"
PROFILES = (DEFAULTS_PROFILE, REALTIME_PROFILE, SGBM)
"""Rows that bring their own settings (and iterations) instead of a backend and precision."""
CPU_CONFIGS = ("torch:fp32", "torch:bf16", "onnxruntime:fp32", "openvino:fp32",
               "openvino:bf16", "openvino:fp32@compact") + PROFILES
GPU_CONFIGS = ("torch:fp32", "torch:fp16", "torch:bf16", "onnxruntime/cuda:fp32",
               "onnxruntime/cuda:fp16", "onnxruntime/tensorrt:fp32",
               "onnxruntime/tensorrt:fp16") + PROFILES
REFERENCE = "torch:fp32"


def parse_config(text: str):
    """``backend[/backend_device]:precision`` → engine keyword arguments (``@weights`` aside)."""
    backend, _, precision = text.partition("@")[0].partition(":")
    backend, _, device = backend.partition("/")
    return {"backend": backend, "backend_device": device, "precision": precision or "fp32"}


def profile_settings(config: str) -> dict:
    """Return the engine keyword arguments a profile row sets ({} for the node's defaults)."""
    if config == REALTIME_PROFILE:
        return engine_settings(share_file("config/realtime.yaml"))
    return {}


def row_iterations(config: str, requested):
    """Return a row's iteration counts: a profile's own (0 for SGBM), else ``requested``."""
    if config == SGBM:
        return [0]
    if config in PROFILES:
        return [profile_settings(config).get("iterations", DEFAULTS["iterations"])]
    return list(requested)


def parse_args(argv=None):
    """Read the command-line options."""
    parser = argparse.ArgumentParser(prog="backend_benchmark",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=None,
                        help="backend[/backend_device]:precision[@weights] entries and the "
                             f"profiles {', '.join(PROFILES)} (default: the CPU set "
                             f"{' '.join(CPU_CONFIGS)}, or the GPU set when CUDA is up)")
    parser.add_argument("--sizes", nargs="+", default=["384x640", "736x1280"],
                        help="image sizes HxW (multiples of 32: the network's at scale 1)")
    parser.add_argument("--iterations", type=argument_type(SETTINGS["iterations"]), nargs="+",
                        default=[4, 8])
    parser.add_argument("--rounds", type=int, default=3, help="processes per configuration")
    parser.add_argument("--repeats", type=int, default=3, help="timed frames per process")
    parser.add_argument("--threads", type=int, default=2, help="CPU threads of every backend")
    parser.add_argument("--device", default=DEFAULTS["device"],
                        help="torch device of the torch rows")
    add_arguments(parser, [SETTINGS["weights"]])
    parser.add_argument("--cache-dir", default=None, help="exported-model cache")
    parser.add_argument("--json", default=None, help="also write the table as JSON")
    parser.add_argument("--worker-timeout", type=float, default=None,
                        help="seconds one process may take (e.g. a TensorRT engine build); "
                             "a configuration that runs over is reported as failed")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def run_worker(args) -> int:
    """One process: one configuration, size and iteration count; print timings as JSON."""
    spec = json.loads(args.worker)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    from .export import fixed_pair

    left, right = fixed_pair(*spec["size"])
    if spec["config"] == SGBM:
        return _time_sgbm(args, left, right)
    import torch

    torch.set_num_threads(args.threads)
    from ..inference.engine import StereoEngine

    config = spec["config"]
    if config in PROFILES:
        arguments = profile_settings(config)
    else:
        arguments = {**parse_config(config), "iterations": spec["iterations"],
                     "weights": config.partition("@")[2] or args.weights}
        arguments["device"] = args.device if arguments["backend"] == "torch" else "cpu"
    engine = StereoEngine(cache_dir=args.cache_dir, **arguments)
    engine.infer(left, right)
    times = []
    for _ in range(args.repeats):
        result = engine.infer(left, right)
        times.append(result.timings_ms["total"])
    np.save(spec["disparity"], result.disparity)
    height, width = result.network_size
    print(json.dumps({"times": times, "runs_as": f"{engine.backend} {engine.precision} on "
                      f"{engine.device}, network {height}x{width}"}))
    return 0


def _time_sgbm(args, left, right) -> int:
    import time

    import cv2

    from ..offline.sgbm_comparison import sgbm_disparity

    cv2.setNumThreads(args.threads)
    sgbm_disparity(left, right)
    times = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        sgbm_disparity(left, right)
        times.append((time.perf_counter() - started) * 1e3)
    print(json.dumps({"times": times, "runs_as": "OpenCV StereoSGBM (sgbm_comparison)"}))
    return 0


def agreement(disparity: np.ndarray, reference: np.ndarray) -> dict:
    """|Δ| statistics against the reference disparity (pixels valid in both)."""
    both = np.isfinite(disparity) & np.isfinite(reference)
    diff = np.abs(disparity[both].astype(np.float64) - reference[both])
    return {"max": float(diff.max()), "mean": float(diff.mean()),
            "within_0.1": 100 * float((diff <= 0.1).mean()),
            "within_1": 100 * float((diff <= 1).mean())}


def main(argv=None) -> int:
    """Run every configuration in interleaved rounds and print the table."""
    args = parse_args(argv)
    if args.worker:
        return run_worker(args)
    from .export import parse_size

    configs = args.configs
    if configs is None:
        import torch

        configs = GPU_CONFIGS if torch.cuda.is_available() else CPU_CONFIGS
    sizes = [parse_size(s) for s in args.sizes]
    cells = [(c, s, n) for c in configs for n in row_iterations(c, args.iterations)
             for s in sizes]
    times = {cell: [] for cell in cells}
    runs_as = {}
    failures = {cell: f"not available here: {missing}" for cell in cells
                if cell[0] not in PROFILES and (missing := unavailable(**parse_config(cell[0])))}
    scratch = Path(tempfile.mkdtemp(prefix="wave_stereo_benchmark_"))
    for round_index in range(args.rounds):
        for cell in cells:
            if cell in failures:
                continue
            config, size, iterations = cell
            spec = json.dumps({"config": config, "size": size, "iterations": iterations,
                               "disparity": str(_output(scratch, *cell))})
            command = [sys.executable, "-m", __spec__.name, "--worker", spec,
                       "--repeats", str(args.repeats), "--threads", str(args.threads),
                       "--device", args.device, "--weights", args.weights]
            if args.cache_dir:
                command += ["--cache-dir", args.cache_dir]
            try:
                done = subprocess.run(command, capture_output=True, text=True,
                                      timeout=args.worker_timeout,
                                      env={**os.environ, "OMP_NUM_THREADS": str(args.threads)})
            except subprocess.TimeoutExpired:
                failures[cell] = f"failed: over {args.worker_timeout:.0f} s"
                continue
            if done.returncode:
                failures[cell] = "failed: " + (done.stderr.strip().splitlines() or ["?"])[-1]
                continue
            report = json.loads(done.stdout.strip().splitlines()[-1])
            times[cell] += report["times"]
            runs_as[cell] = report["runs_as"]
        print(f"round {round_index + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    rows = build_rows(args, configs, sizes, times, failures, runs_as, scratch)
    print_table(args, configs, sizes, rows)
    print_ratios(sizes, rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


def build_rows(args, configs, sizes, times, failures, runs_as, scratch):
    """Median/min ms and agreement with torch fp32 for every cell."""
    rows = []
    for config in configs:
        for iterations in row_iterations(config, args.iterations):
            row = {"config": config, "iterations": iterations, "sizes": {}, "runs_as": ""}
            for size in sizes:
                cell = (config, size, iterations)
                name = f"{size[0]}x{size[1]}"
                if cell in failures or not times[cell]:
                    row["sizes"][name] = {"error": failures.get(cell, "not run")}
                    continue
                row["runs_as"] = row["runs_as"] or runs_as.get(cell, "")
                stats = {"median_ms": statistics.median(times[cell]),
                         "min_ms": min(times[cell]), "frames": len(times[cell])}
                mine = _disparity(scratch, config, size, iterations)
                reference = _disparity(scratch, REFERENCE, size, iterations)
                comparable = config not in PROFILES and "@" not in config
                if comparable and mine is not None and reference is not None:
                    stats["vs_torch_fp32"] = agreement(mine, reference)
                row["sizes"][name] = stats
            rows.append(row)
    return rows


def _output(scratch, config, size, iterations) -> Path:
    """Where a worker leaves its last disparity."""
    name = config.replace("/", "_").replace(":", "_")
    return scratch / f"{name}_{size[0]}x{size[1]}_it{iterations}.npy"


def _disparity(scratch, config, size, iterations):
    path = _output(scratch, config, size, iterations)
    return np.load(path) if path.is_file() else None


def print_table(args, configs, sizes, rows):
    """Markdown table, one row per configuration and iteration count."""
    print(f"\n{_machine()}, {args.threads} threads; {args.rounds} rounds x {args.repeats} "
          f"frames per configuration, interleaved; Motorcycle pair; |Δ| vs {REFERENCE}")
    header = ["config", "it"]
    for h, w in sizes:
        header += [f"{h}x{w} median ms", "min ms", "max|Δ| px", "mean|Δ| px", "≤0.1 px %",
                   "≤1 px %"]
    header.append("runs as")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        cells = [row["config"], str(row["iterations"] or "–")]
        for h, w in sizes:
            stats = row["sizes"][f"{h}x{w}"]
            if "error" in stats:
                cells += [stats["error"][:100]] + [""] * 5
                continue
            acc = stats.get("vs_torch_fp32")
            cells += [f"{stats['median_ms']:.0f}", f"{stats['min_ms']:.0f}"]
            cells += ([f"{acc['max']:.3g}", f"{acc['mean']:.3g}", f"{acc['within_0.1']:.2f}",
                       f"{acc['within_1']:.2f}"] if acc else ["", "", "", ""])
        print("| " + " | ".join(cells + [row["runs_as"]]) + " |")
    note = torch_bf16_note()
    if note and any(c.startswith("torch") and c.endswith(":bf16") for c in configs):
        print(f"Note: {note}.")


def print_ratios(sizes, rows) -> None:
    """Compare the realtime and defaults rows with torch fp32 at the default iterations and SGBM.

    These are the comparisons that decide whether a profile is fast enough: the node's path
    before ``backend: auto`` was torch fp32 at the default iterations.
    """
    def median(config, iterations=None):
        for row in rows:
            if row["config"] == config and iterations in (None, row["iterations"]):
                return {size: stats.get("median_ms") for size, stats in row["sizes"].items()}
        return {}

    full = median(REFERENCE, DEFAULTS["iterations"])
    profiles, sgbm = {p: median(p) for p in (REALTIME_PROFILE, DEFAULTS_PROFILE)}, median(SGBM)
    for h, w in sizes:
        size = f"{h}x{w}"
        reference = full.get(size)
        for profile, times in profiles.items():
            mine = times.get(size)
            if not mine:
                continue
            if reference:
                print(f"{size}: {profile} takes 1/{reference / mine:.1f} of {REFERENCE} at "
                      f"{DEFAULTS['iterations']} iterations ({mine:.0f} against "
                      f"{reference:.0f} ms, {reference / mine:.2f}x faster)")
            if sgbm.get(size):
                print(f"{size}: {profile} takes {mine / sgbm[size]:.1f}x the time of SGBM "
                      f"({sgbm[size]:.0f} ms)")


def _machine() -> str:
    try:
        import torch

        if torch.cuda.is_available():
            return torch.cuda.get_device_name()
    except ImportError:
        pass
    return cpu_name()


def deprecated_main(argv=None) -> int:
    """Run :func:`main` under the old name ``benchmark``, saying the new one first."""
    print("benchmark: deprecated name, use backend_benchmark (same options); "
          "benchmark goes away in the next release", file=sys.stderr)
    return main(argv)


if __name__ == "__main__":
    sys.exit(main())
