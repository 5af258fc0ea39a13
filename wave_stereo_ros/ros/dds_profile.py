"""The Fast DDS profile for the node's large messages (config/fastdds_large_data.xml says why).

Fast DDS reads its profile file when the process creates its first participant, so this must
run before rclpy.init.
"""

import os
from typing import Optional

from wave_stereo_ros.share import share_file

PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
LARGE_DATA_PROFILE = 'config/fastdds_large_data.xml'
FAST_DDS_RMW = 'rmw_fastrtps_cpp'
"""Jazzy's default middleware; other middlewares ignore the variable."""


def use_large_data_profile() -> Optional[str]:
    """Point Fast DDS at the bundled profile unless the user chose one; return the one in force.

    None means Fast DDS is not the middleware, or the bundled file is not installed.
    """
    chosen = os.environ.get(PROFILE_VARIABLE)
    if chosen:
        return chosen
    if os.environ.get('RMW_IMPLEMENTATION', FAST_DDS_RMW) != FAST_DDS_RMW:
        return None
    try:
        profile = str(share_file(LARGE_DATA_PROFILE))
    except FileNotFoundError:
        return None
    os.environ[PROFILE_VARIABLE] = profile
    return profile
