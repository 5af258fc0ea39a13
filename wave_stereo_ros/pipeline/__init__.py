"""ROS-message plumbing shared by the live node and the offline tools.

Everything here is pure Python on top of rosbags' typed messages: the node publishes
the CDR bytes these builders serialise, and replay writes the very same bytes into bags,
so both paths produce identical messages without importing rclpy.
"""
