"""Backends side by side: ``ros2 run wave_stereo_ros backend_benchmark``.

Prints one table: rows are backend × precision × iterations, columns the network sizes,
each with the median and minimum frame time (``StereoResult.timings_ms['total']``) and the
disparity's agreement with torch fp32 at the same size and iterations (max and mean |Δ|,
% of pixels within 0.1 px and 1 px). Every configuration runs in its own process, once per
round, and the rounds visit the configurations in turn, so load on the machine hits all of
them alike. The first frame of each process (export, compilation, warm-up) is not timed.
The input is the bundled Motorcycle pair resized to each size; without ``--weights`` the
bundled default weights are used. A precision this CPU's runtime does not report (OpenVINO
bf16 without AMX or avx512_bf16) is listed as not available here, and the rest still run.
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
from ..settings import DEFAULTS, SETTINGS, add_arguments, argument_type

CPU_CONFIGS = ("torch:fp32", "torch:bf16", "onnxruntime:fp32", "openvino:fp32",
               "openvino:bf16")
GPU_CONFIGS = ("torch:fp32", "torch:fp16", "torch:bf16", "onnxruntime/cuda:fp32",
               "onnxruntime/cuda:fp16", "onnxruntime/tensorrt:fp32", "onnxruntime/tensorrt:fp16")
REFERENCE = "torch:fp32"


def parse_config(text: str):
    """``backend[/backend_device]:precision`` → engine keyword arguments."""
    backend, _, precision = text.partition(":")
    backend, _, device = backend.partition("/")
    return {"backend": backend, "backend_device": device, "precision": precision or "fp32"}


def parse_args(argv=None):
    """Read the command-line options."""
    parser = argparse.ArgumentParser(prog="backend_benchmark",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=None,
                        help="backend[/backend_device]:precision entries (default: the CPU "
                             f"set {' '.join(CPU_CONFIGS)}, or the GPU set when CUDA is up)")
    parser.add_argument("--sizes", nargs="+", default=["384x640", "736x1280"],
                        help="network sizes HxW (multiples of 32)")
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
    import torch

    torch.set_num_threads(args.threads)
    from ..inference.engine import StereoEngine
    from .export import fixed_pair

    config = parse_config(spec["config"])
    device = args.device if config["backend"] == "torch" else "cpu"
    engine = StereoEngine(weights=args.weights, device=device, iterations=spec["iterations"],
                          cache_dir=args.cache_dir, **config)
    left, right = fixed_pair(*spec["size"])
    engine.infer(left, right)
    times = []
    for _ in range(args.repeats):
        result = engine.infer(left, right)
        times.append(result.timings_ms["total"])
    np.save(spec["disparity"], result.disparity)
    print(json.dumps({"times": times, "device": engine.device}))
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
    cells = [(c, s, n) for n in args.iterations for c in configs for s in sizes]
    times = {cell: [] for cell in cells}
    failures = {cell: f"not available here: {missing}" for cell in cells
                if (missing := unavailable(**parse_config(cell[0])))}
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
            times[cell] += json.loads(done.stdout.strip().splitlines()[-1])["times"]
        print(f"round {round_index + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    rows = build_rows(args, configs, sizes, times, failures, scratch)
    print_table(args, configs, sizes, rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


def build_rows(args, configs, sizes, times, failures, scratch):
    """Median/min ms and agreement with torch fp32 for every cell."""
    rows = []
    for iterations in args.iterations:
        for config in configs:
            row = {"config": config, "iterations": iterations, "sizes": {}}
            for size in sizes:
                cell = (config, size, iterations)
                name = f"{size[0]}x{size[1]}"
                if cell in failures or not times[cell]:
                    row["sizes"][name] = {"error": failures.get(cell, "not run")}
                    continue
                stats = {"median_ms": statistics.median(times[cell]),
                         "min_ms": min(times[cell]), "frames": len(times[cell])}
                mine = _disparity(scratch, config, size, iterations)
                reference = _disparity(scratch, REFERENCE, size, iterations)
                if mine is not None and reference is not None and REFERENCE in configs:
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
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        cells = [row["config"], str(row["iterations"])]
        for h, w in sizes:
            stats = row["sizes"][f"{h}x{w}"]
            if "error" in stats:
                cells += [stats["error"][:100]] + [""] * 5
                continue
            acc = stats.get("vs_torch_fp32")
            cells += [f"{stats['median_ms']:.0f}", f"{stats['min_ms']:.0f}"]
            cells += ([f"{acc['max']:.3g}", f"{acc['mean']:.3g}", f"{acc['within_0.1']:.2f}",
                       f"{acc['within_1']:.2f}"] if acc else ["", "", "", ""])
        print("| " + " | ".join(cells) + " |")
    note = torch_bf16_note()
    if note and any(c.startswith("torch") and c.endswith(":bf16") for c in configs):
        print(f"Note: {note}.")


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
