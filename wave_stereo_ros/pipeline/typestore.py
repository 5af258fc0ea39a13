"""A rosbags type store that knows ROS 2 Jazzy and this package's own interfaces.

It is built on first use, not at import: building reads msg/StereoInferenceInfo.msg, and a
missing install must not make every module of pipeline/ fail to import.
"""

import dataclasses
import functools
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

PACKAGE = 'wave_stereo_ros'
INFERENCE_INFO = f'{PACKAGE}/msg/StereoInferenceInfo'


def _message_definition(name: str) -> str:
    """Return the text of msg/<name>.msg from the install or the source tree.

    A colcon or pip install puts msg files under <prefix>/share/wave_stereo_ros/msg; a source
    checkout keeps them in msg/ at the repository root.
    """
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'msg')
    except (ImportError, LookupError, OSError):
        pass
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'msg')
    candidates.append(Path(__file__).resolve().parents[2] / 'msg')
    for folder in candidates:
        path = folder / f'{name}.msg'
        if path.is_file():
            return path.read_text()
    searched = ', '.join(str(folder) for folder in candidates)
    raise FileNotFoundError(
        f'{name}.msg not found (searched {searched}); reinstall wave_stereo_ros '
        '(colcon build or pip install) so its msg/ folder is installed')


@functools.cache
def typestore():
    """Return Jazzy's standard messages plus wave_stereo_ros/msg/StereoInferenceInfo."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(_message_definition('StereoInferenceInfo'), INFERENCE_INFO))
    return store


def message_class(typename: str):
    """Return the rosbags dataclass for a ROS type name such as 'sensor_msgs/msg/Image'."""
    return typestore().types[typename]


PAYLOAD_HOLDERS = {'sensor_msgs/msg/Image': None, 'sensor_msgs/msg/PointCloud2': None,
                   'stereo_msgs/msg/DisparityImage': 'image'}
"""Types whose uint8 ``data`` is the bulk of the message: None holds it itself, else the field."""


def _encode(message) -> memoryview:
    return typestore().serialize_cdr(message, message.__msgtype__)


def _with_data(message, holder_field, data):
    if holder_field is None:
        return dataclasses.replace(message, data=data)
    holder = dataclasses.replace(getattr(message, holder_field), data=data)
    return dataclasses.replace(message, **{holder_field: holder})


def serialize(message) -> bytes:
    """CDR-encode a rosbags message, as DDS and rosbag2 carry it.

    Images and clouds carry megabytes of pixels, which rosbags would copy into a zeroed
    buffer and bytes() would copy again. For them rosbags encodes the message around an
    empty ``data`` (and around a short one, which shows where the length field is and what
    alignment follows), and the pixels are joined in with a single copy.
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
    return b''.join((empty[:length_at], payload.size.to_bytes(4, sys.byteorder), payload,
                     probed[length_at + 4 + probe_length:]))


def deserialize(raw, typename: str):
    """Decode CDR bytes into the rosbags dataclass of `typename`."""
    return typestore().deserialize_cdr(bytes(raw), typename)
