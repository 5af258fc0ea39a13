"""WAVE-Stereo deep stereo matching for ROS 2 Jazzy.

The colcon build generates the interface module ``wave_stereo_ros.msg`` into the install's copy
of this package. ``extend_path`` lets a source checkout placed first on ``sys.path`` still find
that generated module, so sources can be edited without a rebuild.
"""

from pkgutil import extend_path

__path__ = extend_path(__path__, __name__)
