"""A rosbags type store that knows ROS 2 Jazzy and this package's own interfaces.

It is built on first use, not at import: building reads msg/StereoInferenceInfo.msg, and a
missing install must not make every module of pipeline/ fail to import.
"""

import functools
import sys
from pathlib import Path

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


def serialize(message) -> bytes:
    """CDR-encode a rosbags message, as DDS and rosbag2 carry it."""
    return bytes(typestore().serialize_cdr(message, message.__msgtype__))


def deserialize(raw, typename: str):
    """Decode CDR bytes into the rosbags dataclass of `typename`."""
    return typestore().deserialize_cdr(bytes(raw), typename)
