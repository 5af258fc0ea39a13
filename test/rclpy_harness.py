"""Helpers shared by the tests that talk to nodes over loopback DDS."""

import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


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
    cross DDS.
    """

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def add(self, node):
        self.executor.add_node(node)
        return node

    def close(self):
        nodes = self.executor.get_nodes()
        self.executor.shutdown()
        self.thread.join(5.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
