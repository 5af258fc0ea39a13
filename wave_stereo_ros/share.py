"""Find a file the install puts under share/wave_stereo_ros (msg/, config/) (stdlib only).

A colcon install has it where the ament index points, a pip install under
<prefix>/share/wave_stereo_ros, and a source checkout at the repository root. The index is
read as ament_index_python reads it, so that this bottom layer needs no ROS package.
"""

import os
import sys
from pathlib import Path
from typing import Optional

PACKAGE = 'wave_stereo_ros'


def ament_share_directory(package: str = PACKAGE) -> Optional[Path]:
    """Return <prefix>/share/<package> of the first AMENT_PREFIX_PATH entry that indexes it."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        marker = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        if prefix and marker.is_file():
            return Path(prefix) / 'share' / package
    return None


def share_file(relative: str) -> Path:
    """Return the installed (or source) path of e.g. 'msg/StereoInferenceInfo.msg'."""
    candidates = []
    indexed = ament_share_directory()
    if indexed is not None:
        candidates.append(indexed)
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE)
    candidates.append(Path(__file__).resolve().parents[1])
    for folder in candidates:
        path = folder / relative
        if path.is_file():
            return path
    searched = ', '.join(str(folder) for folder in candidates)
    raise FileNotFoundError(
        f'{relative} not found (searched {searched}); reinstall {PACKAGE} '
        '(colcon build or pip install) so its share/ files are installed')
