"""A rosbags type store that knows ROS 2 Jazzy and this package's own interfaces.

It is built on first use, not at import: building reads msg/StereoInferenceInfo.msg, and a
missing install must not make every module of pipeline/ fail to import.
"""

import dataclasses
import functools
import sys
from typing import Optional, Union

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..share import PACKAGE, share_file

INFERENCE_INFO = f'{PACKAGE}/msg/StereoInferenceInfo'
IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
POINT_CLOUD2 = 'sensor_msgs/msg/PointCloud2'
DISPARITY_IMAGE = 'stereo_msgs/msg/DisparityImage'


def _message_definition(name: str) -> str:
    """Return the text of msg/<name>.msg from the install or the source tree."""
    return share_file(f'msg/{name}.msg').read_text()


@functools.cache
def typestore():
    """Return Jazzy's standard messages plus wave_stereo_ros/msg/StereoInferenceInfo."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(_message_definition('StereoInferenceInfo'), INFERENCE_INFO))
    return store


def prepare_codecs(typenames) -> None:
    """Generate the CDR (de)serialisers of these message types now instead of on first use.

    rosbags generates a type's code when it is first (de)serialised, which a node's first
    frame would wait for (milliseconds per type: docs/performance.md).
    """
    store = typestore()
    for typename in typenames:
        store.get_msgdef(typename)


def message_class(typename: str):
    """Return the rosbags dataclass for a ROS type name such as 'sensor_msgs/msg/Image'."""
    return typestore().types[typename]


PAYLOAD_HOLDERS = {IMAGE: None, POINT_CLOUD2: None, DISPARITY_IMAGE: 'image'}
"""Types whose uint8 ``data`` is the bulk of the message: None holds it itself, else the field."""


def _encode(message) -> memoryview:
    return typestore().serialize_cdr(message, message.__msgtype__)


def _with_data(message, holder_field, data):
    if holder_field is None:
        return dataclasses.replace(message, data=data)
    holder = dataclasses.replace(getattr(message, holder_field), data=data)
    return dataclasses.replace(message, **{holder_field: holder})


HEAD_ROOM = 4096
"""Bytes free before a :func:`payload_array` for the CDR head: the header and its frame_id,
an image's encoding, a cloud's fields (a few hundred bytes at most in practice)."""
TAIL_ROOM = 64
"""Bytes free after it: the padding and the fields after ``data`` (at most 40 bytes)."""


def payload_array(shape, dtype) -> np.ndarray:
    """Return an uninitialised array to build a message's pixels in, for serialized_view().

    It lies in a larger buffer with room before and after it, so serialising the message
    writes the rest of the CDR around the pixels instead of copying them.
    """
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    storage = np.empty(HEAD_ROOM + nbytes + TAIL_ROOM, np.uint8)
    return storage[HEAD_ROOM:HEAD_ROOM + nbytes].view(dtype).reshape(shape)


def _frame_in_place(payload: np.ndarray, head: bytes, tail) -> Optional[memoryview]:
    """Write head and tail around a payload from payload_array(); None if it is not one."""
    storage = payload.base
    if not (isinstance(storage, np.ndarray) and storage.dtype == np.uint8
            and storage.ndim == 1 and storage.size == HEAD_ROOM + payload.size + TAIL_ROOM
            and payload.ctypes.data == storage.ctypes.data + HEAD_ROOM
            and len(head) <= HEAD_ROOM and len(tail) <= TAIL_ROOM):
        return None
    start, end = HEAD_ROOM - len(head), HEAD_ROOM + payload.size
    storage[start:HEAD_ROOM] = np.frombuffer(head, np.uint8)
    storage[end:end + len(tail)] = np.frombuffer(tail, np.uint8)
    return memoryview(storage[start:end + len(tail)])


def serialize(message) -> bytes:
    """CDR-encode a rosbags message, as DDS and rosbag2 carry it."""
    return bytes(serialized_view(message))


def serialized_view(message) -> Union[bytes, memoryview]:
    """CDR-encode a rosbags message without copying pixels built in a payload_array().

    Images and clouds carry megabytes of pixels, which rosbags would copy into a zeroed
    buffer and bytes() would copy again. For them rosbags encodes the message around an
    empty ``data`` (and around a short one, which shows where the length field is and what
    alignment follows). Pixels in a :func:`payload_array` get the rest written around them,
    and the result is a memoryview of that buffer, valid until the pixels change: for a
    publish or a bag write at once. Other pixels are joined in with a single copy.
    """
    msgtype = message.__msgtype__
    if msgtype not in PAYLOAD_HOLDERS:
        return bytes(_encode(message))
    holder_field = PAYLOAD_HOLDERS[msgtype]
    holder = message if holder_field is None else getattr(message, holder_field)
    payload = np.ascontiguousarray(holder.data, dtype=np.uint8).reshape(-1)
    # A probe as long as the payload modulo 8 leaves the same padding after the data.
    probe_length = 8 + payload.size % 8
    empty = _encode(_with_data(message, holder_field, np.empty(0, np.uint8)))
    probed = _encode(_with_data(message, holder_field, np.zeros(probe_length, np.uint8)))
    length_at = int(np.flatnonzero(np.frombuffer(empty, np.uint8)
                                   != np.frombuffer(probed[:len(empty)], np.uint8))[0])
    head = bytes(empty[:length_at]) + payload.size.to_bytes(4, sys.byteorder)
    tail = probed[length_at + 4 + probe_length:]
    framed = _frame_in_place(payload, head, tail)
    return framed if framed is not None else b''.join((head, payload, tail))


def deserialize(raw, typename: str):
    """Decode CDR bytes into the rosbags dataclass of `typename`.

    Its arrays are read-only views of `raw`: rosbags slices what it is given, which copies
    bytes but not a memoryview.
    """
    return typestore().deserialize_cdr(memoryview(raw), typename)
