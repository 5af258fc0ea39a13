"""Replay throughput against the engine's own throughput on the same pairs (target ≥ 95 %).

``python -m wave_stereo_ros.tools.replay_benchmark INPUT_BAG SCRATCH_BAG [replay_bag options]``

1. a warm-up replay into ``SCRATCH_BAG`` that also records the decoded pairs;
2. the engine alone on exactly those pairs, back to back (pairs/s);
3. a timed replay into ``SCRATCH_BAG_timed`` (pairs/s, reading and writing included).
It prints both numbers and their ratio, and, less sensitive to a loaded machine, the share of
the timed replay's wall time spent inside the engine; it asserts nothing.
"""

import sys
import time

from ..offline.replay_bag import build_engine, build_parser, options_from_args, replay


class _RecordingEngine:
    """Forward to the real engine and keep the pairs it was given."""

    def __init__(self, engine):
        self.engine, self.pairs = engine, []
        self.device, self.precision = engine.device, engine.precision

    def infer(self, left, right, color_order="rgb"):
        self.pairs.append((left, right))
        return self.engine.infer(left, right, color_order=color_order)


def main(argv=None) -> int:
    """Run the three steps and print the comparison."""
    parser = build_parser()
    parser.prog = "python -m wave_stereo_ros.tools.replay_benchmark"
    args = parser.parse_args(argv)
    options = options_from_args(args)
    options.progress = False
    engine = build_engine(args)
    recorder = _RecordingEngine(engine)
    warm = replay(args.input_bag, args.output_bag, recorder, options)
    if not recorder.pairs:
        print(f"benchmark: no pair was processed:\n{warm.report(args.output_bag)}",
              file=sys.stderr)
        return 1
    started = time.perf_counter()
    for left, right in recorder.pairs:
        engine.infer(left, right, color_order="rgb")
    engine_hz = len(recorder.pairs) / (time.perf_counter() - started)
    timed = replay(args.input_bag, f"{str(args.output_bag).rstrip('/')}_timed", engine, options)
    height, width = recorder.pairs[0][0].shape[:2]
    print(f"device {engine.device} ({engine.precision}), {len(recorder.pairs)} pairs of "
          f"{width}x{height}")
    print(f"engine alone: {engine_hz:.3f} pairs/s")
    print(f"replay_bag:   {timed.throughput_hz:.3f} pairs/s "
          f"({100 * timed.throughput_hz / engine_hz:.1f} % of the engine alone)")
    engine_s = sum(timed.engine_ms) / 1e3
    print(f"within the timed replay: engine {engine_s:.2f} s of {timed.wall_s:.2f} s wall, "
          f"overhead {1e3 * (timed.wall_s - engine_s) / len(timed.engine_ms):.1f} ms/pair "
          f"({100 * engine_s / timed.wall_s:.1f} % of the wall time is the engine)")
    print(timed.report(f"{args.output_bag}_timed"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
