"""Publish CDR bytes through rcl itself, without rclpy's copy and with the GIL released.

rclpy's ``publish(bytes)`` copies the bytes into a std::string and holds the interpreter lock
while the middleware copies and delivers them. For the node's 29 MB of outputs per 720p
frame, no other Python thread of the node (the inference thread's hand-over, the
subscription callbacks) can run meanwhile (how long: docs/performance.md).
``rcl_publish_serialized_message`` is rcl's public C API for the same call. Reached through
ctypes, which releases the lock for the call, it reads the bytes where they are.

The fast path needs rcl's shared library loaded in this process (rclpy's extension loads it)
and rclpy's publisher handle to expose its rcl pointer; without either, publishing falls
back to rclpy's own ``publish``.
"""

import ctypes
from functools import cache
from typing import Callable, Optional, Union

import numpy as np

Buffer = Union[bytes, memoryview]

RCL_RET_OK = 0


class _Allocator(ctypes.Structure):
    """rcutils_allocator_t: unused by a publish, which only reads the buffer."""

    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):
    """rcl_serialized_message_t (rcutils_uint8_array_t)."""

    _fields_ = [('buffer', ctypes.c_void_p), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _ErrorString(ctypes.Structure):
    """rcutils_error_string_t: RCUTILS_ERROR_MESSAGE_MAX_LENGTH characters."""

    _fields_ = [('str', ctypes.c_char * 1024)]


@cache
def _rcl() -> Optional[ctypes.CDLL]:
    """Return the librcl that rclpy loaded, with the three functions typed; None if absent."""
    import rclpy.impl.implementation_singleton  # noqa: F401  (loads librcl and librcutils)

    paths = {}
    with open('/proc/self/maps') as maps:
        for line in maps:
            path = line.split()[-1]  # a mapped file, or the inode 0 of anonymous memory
            for name in ('librcl.so', 'librcutils.so'):
                if path.endswith('/' + name):
                    paths[name] = path
    if len(paths) < 2:
        return None
    rcl = ctypes.CDLL(paths['librcl.so'])
    rcutils = ctypes.CDLL(paths['librcutils.so'])
    rcl.rcl_publish_serialized_message.argtypes = [
        ctypes.c_void_p, ctypes.POINTER(_SerializedMessage), ctypes.c_void_p]
    rcl.rcl_publish_serialized_message.restype = ctypes.c_int32
    rcl.error_string = rcutils.rcutils_get_error_string
    rcl.error_string.restype = _ErrorString
    rcl.reset_error = rcutils.rcutils_reset_error
    return rcl


def serialized_publisher(publisher) -> Callable[[Buffer], None]:
    """Return ``publish(cdr)`` for an rclpy publisher, through rcl when possible.

    ``cdr`` is bytes, or the memoryview that typestore.serialized_view gives.
    """
    try:
        rcl = _rcl()
        with publisher.handle:
            publisher.handle.pointer
    except (OSError, AttributeError):
        rcl = None
    if rcl is None:
        return lambda data: publisher.publish(bytes(data))

    def publish(data: Buffer) -> None:
        view = np.frombuffer(data, np.uint8)  # its address; it keeps the data alive
        message = _SerializedMessage(view.ctypes.data, view.size, view.size, _Allocator())
        with publisher.handle:  # keeps the rcl publisher alive through the call
            status = rcl.rcl_publish_serialized_message(publisher.handle.pointer,
                                                        ctypes.byref(message), None)
        if status != RCL_RET_OK:
            reason = rcl.error_string().str.decode(errors='replace')
            rcl.reset_error()
            raise RuntimeError(f'publishing on {publisher.topic_name} failed ({status}): '
                               f'{reason}')

    return publish
