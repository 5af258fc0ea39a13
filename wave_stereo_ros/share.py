"""Find a file the install puts under share/wave_stereo_ros (msg/, config/) (stdlib only).

A colcon install has it where the ament index points, a pip install under
<prefix>/share/wave_stereo_ros, and a source checkout at the repository root.
"""

import sys
from pathlib import Path

PACKAGE = 'wave_stereo_ros'


def share_file(relative: str) -> Path:
    """Return the installed (or source) path of e.g. 'msg/StereoInferenceInfo.msg'."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)))
    except (ImportError, LookupError, OSError):
        pass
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
