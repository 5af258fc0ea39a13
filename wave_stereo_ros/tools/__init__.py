"""Tools around the library: benchmarks, checks, the export command, bag playback, fuzzing.

The top layer (docs/architecture.md): tools may import every other part of the package, and
nothing in the library imports them, so a tool's needs (a bundled sample pair, a timing
harness, a ROS client) never reach into the layers it measures.

- ``engine_benchmark``: the torch engine at one size, with the per-stage breakdown;
- ``backend_benchmark``: backends × precisions side by side (console script
  ``backend_benchmark``, also ``benchmark``);
- ``replay_benchmark``: ``replay_bag``'s throughput on a bag;
- ``node_benchmark``: the live node's overhead over ROS 2 (rclpy);
- ``step_benchmark``: training steps per second;
- ``parity_check``: every backend and precision against torch fp32 on the parity fixture;
- ``export``: the ``export`` console script (the library half is ``inference.export``);
- ``export_default``, ``select_checkpoint``, ``average_checkpoints``: promote a training run
  to the bundled weights;
- ``play_bag``: publish a bag's pairs to a running node (rclpy);
- ``fuzz_inputs``: seeded malformed inputs for the node's robustness tests.
"""
