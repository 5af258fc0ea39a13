"""Helpers shared by the tests that talk to nodes over loopback DDS."""

import time

import rclpy

from wave_stereo_ros.ros.executor import BackgroundSpinner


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
        self._spinner = BackgroundSpinner(self.context)

    def add(self, node):
        return self._spinner.add(node)

    def close(self):
        self._spinner.stop(join_timeout_s=5.0)
