"""The ROS 2 layer: the only library package that imports rclpy (tools/ is the other user).

`stereo_node` is the node; the modules beside it hold its parts that are worth testing on
their own (parameter table, newest-set handoff, frame statistics, input synchronization).
"""
