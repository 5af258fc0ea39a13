"""Start stereo_node under a namespace with config/stereo_node.yaml and input remappings.

ros2 launch wave_stereo_ros stereo.launch.py namespace:=stereo \
    left_image:=/camera/left/image_rect right_image:=/camera/right/image_rect \
    left_camera_info:=/camera/left/camera_info right_camera_info:=/camera/right/camera_info

Outputs stay relative to the namespace (/stereo/disparity, /stereo/points2, ...).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from wave_stereo_ros.settings import NAMESPACE, NODE_NAME, TOPICS

PACKAGE = 'wave_stereo_ros'
DEFAULT_PARAMETERS = os.path.join(get_package_share_directory(PACKAGE), 'config',
                                  'stereo_node.yaml')
# launch argument -> (the node's relative input topic, what it is); the topics' home is settings
INPUT_REMAPPINGS = {
    'left_image': (TOPICS.left_image, 'rectified left image (sensor_msgs/Image)'),
    'right_image': (TOPICS.right_image, 'rectified right image (sensor_msgs/Image)'),
    'left_camera_info': (TOPICS.left_info, 'left sensor_msgs/CameraInfo'),
    'right_camera_info': (TOPICS.right_info, 'right sensor_msgs/CameraInfo'),
}


def generate_launch_description():
    """Declare the namespace, parameter file and input topics, then start the node."""
    arguments = [
        DeclareLaunchArgument('namespace', default_value=NAMESPACE.strip('/'),
                              description='Namespace of the node and its outputs.'),
        DeclareLaunchArgument('params_file', default_value=DEFAULT_PARAMETERS,
                              description='YAML file with the stereo_node parameters.'),
    ]
    arguments += [
        DeclareLaunchArgument(name, default_value=topic, description=f'Topic of the {what}.')
        for name, (topic, what) in INPUT_REMAPPINGS.items()
    ]
    node = Node(
        package=PACKAGE,
        executable='stereo_node',
        name=NODE_NAME,
        namespace=LaunchConfiguration('namespace'),
        parameters=[LaunchConfiguration('params_file')],
        remappings=[(topic, LaunchConfiguration(name))
                    for name, (topic, _) in INPUT_REMAPPINGS.items()],
        output='screen',
    )
    return LaunchDescription(arguments + [node])
