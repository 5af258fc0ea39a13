"""pip install of wave_stereo_ros (library, offline tools, training) without a ROS build.

colcon builds the package with CMakeLists.txt instead (package.xml says ament_cmake), because only
that build generates the interface module wave_stereo_ros.msg. Name, version and description
come from package.xml and the executables from setup.cfg, so each is written once.
"""

import xml.etree.ElementTree as ElementTree
from pathlib import Path

from setuptools import find_packages, setup

HERE = Path(__file__).resolve().parent
MANIFEST = ElementTree.parse(HERE / 'package.xml').getroot()
NAME = MANIFEST.findtext('name')
SHARE = f'share/{NAME}'


def share_files(folder, pattern):
    """Relative paths of the files in `folder` to install under share/, as ROS does."""
    paths = sorted(str(path.relative_to(HERE)) for path in (HERE / folder).glob(pattern))
    return (f'{SHARE}/{folder}', paths)


setup(
    name=NAME,
    version=MANIFEST.findtext('version'),
    description=' '.join(MANIFEST.findtext('description').split()),
    license=MANIFEST.findtext('license'),
    python_requires='>=3.10',
    packages=find_packages(include=[NAME, f'{NAME}.*']),
    package_data={NAME: ['weights/*']},
    data_files=[
        (SHARE, ['package.xml']),
        share_files('msg', '*.msg'),
        share_files('config', '*.yaml'),
        share_files('config', '*.xml'),
        share_files('launch', '*.py'),
    ],
    install_requires=[
        'numpy', 'opencv-python-headless', 'torch', 'torchvision', 'timm', 'rosbags', 'mcap',
        'pyyaml', 'tqdm', 'matplotlib', 'scikit-image', 'onnx', 'onnxruntime', 'openvino',
    ],
    extras_require={'test': ['pytest']},
)
