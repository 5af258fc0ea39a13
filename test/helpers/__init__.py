"""Helpers that several test modules share; test modules import these, never each other.

pytest puts ``test/`` on ``sys.path`` (it has a ``conftest.py`` and no ``__init__.py``), so
``from helpers.bags import write_input_bag`` works from every test module; a child process
started by a test finds them with ``test/`` on its ``PYTHONPATH``.

- ``helpers.rclpy_harness``: waiting for a condition, rclpy contexts spun in a thread;
- ``helpers.datasets``: synthetic dataset folders in each native layout, with known GT;
- ``helpers.engines``: deterministic engine stand-ins (the offline and the node ones);
- ``helpers.images``: textured pairs with a constant known disparity, and their GT;
- ``helpers.bags``: input bags as dataset_to_bag writes them (the synthetic dataset's
  pairs, or the shifted pairs), and reading a bag back;
- ``helpers.stereo_messages``: the node tests' synthetic scene as ROS messages, and decoders;
- ``helpers.node_harness``: stereo_node with a stub engine, and a publisher and subscriber
  node that talk to it over DDS.
"""
