"""Fast DDS settings for the node's large messages, each kept if the user chose otherwise.

- The profile (config/fastdds_large_data.xml says why).
- Asynchronous publication. In rmw_fastrtps' default synchronous mode, ``publish`` itself
  copies each message twice more (into RTPS fragments, then into every subscriber's shared
  memory) on the thread that calls it. In asynchronous mode it copies the message once into
  the writer's history and Fast DDS's own thread does the rest, so the node's output threads
  go on to the next message: a 720p frame's outputs are all handed over sooner, and the
  disparity reaches its subscriber no later (docs/performance.md).

Fast DDS reads both when the process creates its first participant, so these must run before
rclpy.init.
"""

import os
from typing import Optional

from wave_stereo_ros.share import share_file

PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
LARGE_DATA_PROFILE = 'config/fastdds_large_data.xml'
FAST_DDS_RMW = 'rmw_fastrtps_cpp'
"""Jazzy's default middleware; other middlewares ignore the variables."""
PUBLICATION_MODE_VARIABLE = 'RMW_FASTRTPS_PUBLICATION_MODE'


def _fast_dds() -> bool:
    return os.environ.get('RMW_IMPLEMENTATION', FAST_DDS_RMW) == FAST_DDS_RMW


def use_large_data_profile() -> Optional[str]:
    """Point Fast DDS at the bundled profile unless the user chose one; return the one in force.

    None means Fast DDS is not the middleware, or the bundled file is not installed.
    """
    chosen = os.environ.get(PROFILE_VARIABLE)
    if chosen:
        return chosen
    if not _fast_dds():
        return None
    try:
        profile = str(share_file(LARGE_DATA_PROFILE))
    except FileNotFoundError:
        return None
    os.environ[PROFILE_VARIABLE] = profile
    return profile


def use_asynchronous_publication() -> Optional[str]:
    """Make Fast DDS send from its own thread unless the user chose a mode; return the mode.

    None means Fast DDS is not the middleware.
    """
    if not _fast_dds():
        return None
    return os.environ.setdefault(PUBLICATION_MODE_VARIABLE, 'ASYNCHRONOUS')
