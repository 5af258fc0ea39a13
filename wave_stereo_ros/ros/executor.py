"""The executor that spins this package's processes: rclpy's events executor where it has one.

rclpy's SingleThreadedExecutor gathers its wait set and picks each ready callback in Python,
for every callback. The node takes four input messages per stereo set, at camera rate, beside
two output threads that want the interpreter lock; the events executor (rclpy.experimental,
in Jazzy since rclpy 7.1.4) dispatches from C++ instead, which cut the CPU the node and its
consumers spend per stereo set (docs/performance.md).

Its ``spin()`` busy-waits (one core at 100 % while idle, rclpy 7.1.6), so processes spin with
:func:`spin_until_shutdown`, which waits in ``spin_once`` with a timeout. Where rclpy has no
events executor, or cannot make one, the SingleThreadedExecutor serves instead.
"""

import threading
from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

try:
    from rclpy.experimental import EventsExecutor
except ImportError:  # rclpy before 7.1.4 (Jazzy)
    EventsExecutor = None

SPIN_TIMEOUT_S = 0.5
"""How long one spin_once waits for work; the loop checks for shutdown in between."""


def create_executor(context=None):
    """Return an events executor for `context` (None: rclpy's default) where rclpy has one.

    rclpy's factory enables faulthandler on sys.stderr, which fails where stderr is no file
    (pytest's capture, for one); the single-threaded executor serves there too.
    """
    if EventsExecutor is not None:
        try:
            return EventsExecutor(context=context)
        except (OSError, ValueError):  # io.UnsupportedOperation: stderr has no fileno
            pass
    return SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor, context) -> None:
    """Run `executor`'s callbacks until `context` is shut down (by SIGINT, for instance).

    KeyboardInterrupt and other exceptions from callbacks propagate, as from ``spin()``.
    """
    try:
        while context.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except ExternalShutdownException:
        pass


class BackgroundSpinner:
    """Spin the nodes of an initialised `context` on a daemon thread, with :func:`create_executor`.

    :meth:`stop` ends it in the one order that is safe: shut the context down (which ends the
    loop), join the thread, shut the executor down (without that, the events executor's
    thread outlived the process and aborted it: "terminate called without an active
    exception"), and only then destroy the nodes it spun.
    """

    def __init__(self, context):
        self.context = context
        self.executor = create_executor(context)
        self.thread = threading.Thread(target=spin_until_shutdown,
                                       args=(self.executor, context), daemon=True)
        self.thread.start()

    def add(self, node):
        """Spin `node` too; return it."""
        self.executor.add_node(node)
        return node

    def stop(self, join_timeout_s: Optional[float] = None) -> None:
        """Shut the context down, then the thread, the executor and the nodes, in that order."""
        nodes = self.executor.get_nodes()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(join_timeout_s)
        self.executor.shutdown()
        for node in nodes:
            node.destroy_node()
