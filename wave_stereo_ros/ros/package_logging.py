"""The package's Python log records (the engine's choices, exports, weights) in the ROS log.

The library layers log with :mod:`logging`, which rclpy does not read, so without this a
node would keep quiet about what ``backend: auto`` chose or why the first frame is slow.
"""

import logging

PACKAGE_LOGGER = 'wave_stereo_ros'


class RosLogHandler(logging.Handler):
    """Pass each record to an rclpy logger at the matching severity."""

    def __init__(self, ros_logger):
        """Forward to ``ros_logger`` (a node's ``get_logger()``)."""
        super().__init__(logging.INFO)
        self.ros_logger = ros_logger

    def emit(self, record):
        """Log one record through rclpy, one call site per severity (rclpy requires it)."""
        message = self.format(record)
        if record.levelno >= logging.ERROR:
            self.ros_logger.error(message)
        elif record.levelno >= logging.WARNING:
            self.ros_logger.warning(message)
        else:
            self.ros_logger.info(message)


def forward_package_logs(ros_logger) -> RosLogHandler:
    """Send the package's INFO and higher records to ``ros_logger``; returns the handler."""
    handler = RosLogHandler(ros_logger)
    package = logging.getLogger(PACKAGE_LOGGER)
    package.addHandler(handler)
    if package.getEffectiveLevel() > logging.INFO:
        package.setLevel(logging.INFO)
    return handler


def stop_forwarding(handler: RosLogHandler) -> None:
    """Undo :func:`forward_package_logs`."""
    logging.getLogger(PACKAGE_LOGGER).removeHandler(handler)
