"""Helpers shared by the tests that talk to nodes over loopback DDS."""

import threading
import time

import rclpy

from wave_stereo_ros.ros.executor import create_executor, spin_until_shutdown


def wait_until(predicate, timeout=30.0, what='condition'):
    """Poll `predicate` until it returns something truthy, which is returned; fail at timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f'timed out after {timeout} s waiting for {what}')


class SpinningContext:
    """An rclpy context whose nodes an executor spins in a background thread.

    Two of these in one test are two DDS participants, so messages between them really
    cross DDS. The executor is the one stereo_node spins with.
    """

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = create_executor(self.context)
        self.thread = threading.Thread(target=spin_until_shutdown,
                                       args=(self.executor, self.context), daemon=True)
        self.thread.start()

    def add(self, node):
        self.executor.add_node(node)
        return node

    def close(self):
        nodes = self.executor.get_nodes()
        rclpy.try_shutdown(context=self.context)  # ends the spinning loop
        self.thread.join(5.0)
        self.executor.shutdown()
        for node in nodes:
            node.destroy_node()
