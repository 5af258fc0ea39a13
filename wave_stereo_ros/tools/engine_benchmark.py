"""Time the torch engine at one resolution (``python -m wave_stereo_ros.tools.engine_benchmark``).

The torch backend always, since the breakdown profiles its module tree (``backend_benchmark``
compares the backends). Prints the median and minimum latency, CPU time, peak memory and a
per-stage breakdown of the network in the layout of the paper's runtime table. On the CPU it
also prints the network's multiply-accumulates per second next to a plain matrix product's on
the same cores, so numbers taken on a loaded or different machine can be compared. Without
``--weights`` it uses the bundled default weights, or seeded random ones when there are
none (speed does not depend on the weights' values).
"""

import argparse
import resource
import statistics
import time

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode

from ..inference.engine import StereoEngine
from ..model import pgcp_schedule
from ..model.stages import STAGES
from ..settings import ENGINE, add_arguments

STAGE_LABELS = {
    STAGES[0]: "feature extraction",
    STAGES[1]: "cost volume + aggregation",
    STAGES[2]: "initial regression",
    STAGES[6]: "hidden state + context",
    STAGES[3]: "GWCE + GRU",
    STAGES[4]: "PGCP",
    STAGES[5]: "upsampling (stems, mask, context)",
}


def parse_args(argv=None):
    """Read the command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=640)
    add_arguments(parser, [s for s in ENGINE
                           if s.name in ("weights", "iterations", "device", "precision")])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (after warm-up)")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    return parser.parse_args(argv)


def stereo_pair(height, width, shift=12):
    """Make a textured pair of constant disparity `shift` (left x = right x + shift).

    A real match, rather than noise, makes every stage do realistic work.
    """
    rng = np.random.default_rng(0)
    scene = rng.integers(0, 256, (height, width + shift, 3), dtype=np.uint8)
    return np.ascontiguousarray(scene[:, :width]), np.ascontiguousarray(scene[:, shift:])


def stage_breakdown(engine, left, right):
    """Per-stage milliseconds from one profiled run (device time on CUDA)."""
    activities = [ProfilerActivity.CPU]
    if engine.device.startswith("cuda"):
        activities.append(ProfilerActivity.CUDA)
    with profile(activities=activities) as prof:
        engine.infer(left, right)
    stages = {}
    for event in prof.key_averages():
        if event.key in STAGE_LABELS:
            device_us = getattr(event, "device_time_total", 0)
            stages[event.key] = (device_us if device_us > 0 else event.cpu_time_total) / 1e3
    return stages


def network_macs(engine, left, right):
    """Multiply-accumulates of one inference, counted by torch's FLOP counter."""
    with FlopCounterMode(display=False) as counter:
        engine.infer(left, right)
    return counter.get_total_flops() / 2


def matmul_macs_per_second(size=1024, repeats=5):
    """Measure a plain fp32 matrix product's throughput on the current threads."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return repeats * size ** 3 / (time.perf_counter() - start)


def main(argv=None):
    """Run the benchmark and print the report."""
    args = parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    engine = StereoEngine(weights=args.weights, device=args.device, precision=args.precision,
                          backend="torch", iterations=args.iterations,
                          allow_random_weights=True)
    left, right = stereo_pair(args.height, args.width)
    for _ in range(args.warmup):
        engine.infer(left, right)
    if engine.device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats(engine.device)
    totals, networks, cpu = [], [], []
    for _ in range(args.repeats):
        cpu_start = time.process_time()
        result = engine.infer(left, right)
        cpu.append(1e3 * (time.process_time() - cpu_start))
        totals.append(result.timings_ms["total"])
        networks.append(result.timings_ms["network"])
    print(f"WAVE-Stereo {args.height}x{args.width}, {args.iterations} iterations, "
          f"{engine.device} {engine.precision}, {torch.get_num_threads()} CPU threads, "
          f"{args.repeats} runs, load average {' '.join(f'{x:.2f}' for x in _loadavg())}")
    print(f"  total    median {statistics.median(totals):9.1f} ms   min {min(totals):9.1f} ms")
    print(f"  network  median {statistics.median(networks):9.1f} ms   "
          f"min {min(networks):9.1f} ms")
    print(f"  CPU time median {statistics.median(cpu):9.1f} ms (all threads)")
    if engine.device.startswith("cuda"):
        peak = torch.cuda.max_memory_allocated(engine.device) / 2 ** 20
        print(f"  peak GPU memory {peak:.0f} MiB (allocated)")
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak process RSS {peak_rss:.0f} MiB")
    stages = stage_breakdown(engine, left, right)
    per_call = {STAGES[3]: (args.iterations, "iteration"),
                STAGES[4]: (len(pgcp_schedule(args.iterations, engine.pgcp_every)), "injection")}
    print("  stage breakdown (one profiled run; profiling adds overhead):")
    for key, label in STAGE_LABELS.items():
        ms = stages.get(key, 0.0)
        calls, unit = per_call.get(key, (1, ""))
        each = f"   ({ms / calls:.1f} ms per {unit}, x{calls})" if unit and calls else ""
        print(f"    {label:36s} {ms:9.1f} ms{each}")
    if engine.device == "cpu":
        macs = network_macs(engine, left, right)
        pace = matmul_macs_per_second()
        achieved = macs / (statistics.median(networks) / 1e3)
        print(f"  network {macs / 1e9:.1f} GMAC -> {achieved / 1e9:.1f} GMAC/s; a plain "
              f"matmul now runs at {pace / 1e9:.1f} GMAC/s on these threads "
              f"({100 * achieved / pace:.0f}%)")


def _loadavg():
    try:
        with open("/proc/loadavg") as f:
            return [float(x) for x in f.read().split()[:3]]
    except OSError:
        return []


if __name__ == "__main__":
    main()
