"""The executor that spins this package's processes: rclpy's events executor where it has one.

rclpy's SingleThreadedExecutor gathers its wait set and picks each ready callback in Python,
for every callback. The node takes four input messages per stereo set, at camera rate, beside
two output threads that want the interpreter lock; the events executor (rclpy.experimental,
in Jazzy since rclpy 7.1.4) dispatches from C++ instead. In two runs of benchmark_node (Xeon,
2 cores, 720p at 40 Hz) it cut the node's CPU per answered set from 36–42 to 32–34 ms, and the
benchmark's own consumers' from 25–28 to 21–22 ms.

Its ``spin()`` busy-waits (one core at 100 % while idle, rclpy 7.1.6), so processes spin with
:func:`spin_until_shutdown`, which waits in ``spin_once`` with a timeout. Where rclpy has no
events executor, or cannot make one, the SingleThreadedExecutor serves instead.
"""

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
