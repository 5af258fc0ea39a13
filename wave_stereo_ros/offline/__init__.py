"""Offline tools beside the node: bag replay, evaluation, dataset conversion and readers.

- ``replay_bag``: rosbag2 recordings through the node's synchronizer, engine and message
  construction (``wave_stereo_ros.pipeline``), every pair processed, into a new bag;
- ``evaluate``: EPE, bad-1/2/3, D1 and density against ground truth (a topic or dataset files);
- ``dataset_to_bag``: KITTI 2012/2015, Middlebury, ETH3D, SceneFlow and Booster folders to bags;
- ``datasets``: the readers (also used by training), ``pfm``, ``metrics``;
- ``sample``: the bundled Middlebury Motorcycle bag, written at setup time.

No rclpy here: bags are read and written with rosbags, messages built as rosbags dataclasses.
"""
