"""config/stereo_node.yaml and launch/stereo.launch.py agree with the node and are accepted."""

import ast
from pathlib import Path

import pytest
import rclpy
import yaml

from wave_stereo_ros.offline.parameters_file import flatten
from wave_stereo_ros.ros.parameters import PARAMETER_DEFAULTS, PARAMETERS
from wave_stereo_ros.ros.stereo_inputs import INPUTS
from wave_stereo_ros.ros.stereo_node import StereoNode
from wave_stereo_ros.settings import NAMESPACE

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'stereo_node.yaml'
REALTIME = REPO / 'config' / 'realtime.yaml'
LAUNCH = REPO / 'launch' / 'stereo.launch.py'


class InertEngine:
    """Enough of an engine for a node that never sees a frame."""

    device, precision = 'none', 'fp32'

    def __init__(self, **arguments):
        self.arguments = arguments


def yaml_parameters(path=CONFIG):
    document = yaml.safe_load(path.read_text())
    assert list(document) == ['/**'], 'the file should apply to the node under any namespace'
    return flatten(document['/**']['ros__parameters'])


def test_yaml_holds_exactly_the_declared_defaults_with_their_types():
    values = yaml_parameters()
    assert values == PARAMETER_DEFAULTS
    for name, value in values.items():
        assert type(value) is type(PARAMETER_DEFAULTS[name]), name


def test_every_parameter_has_a_description_and_numbers_have_ranges():
    for spec in PARAMETERS:
        descriptor = spec.descriptor()
        assert descriptor.description, spec.name
        if isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool):
            assert descriptor.integer_range or descriptor.floating_point_range, spec.name


def start_node(args):
    context = rclpy.Context()
    rclpy.init(context=context, args=['stereo_node', '--ros-args', *args])
    engines = []

    def factory(**arguments):
        engines.append(InertEngine(**arguments))
        return engines[-1]

    return context, StereoNode(factory, context=context), engines


def test_rcl_applies_the_yaml_to_the_node_in_a_namespace(tmp_path):
    edited = tmp_path / 'edited.yaml'
    edited.write_text(CONFIG.read_text().replace('iterations: 8', 'iterations: 5')
                      .replace('decimation: 1', 'decimation: 4'))
    context, node, engines = start_node(['--params-file', str(edited), '-r', '__ns:=/stereo'])
    try:
        assert node.get_fully_qualified_name() == '/stereo/stereo_node'
        assert node.get_parameter('iterations').value == 5
        assert node.get_parameter('point_cloud.decimation').value == 4
        assert node.get_parameter('upsample_mode').value == 'consistency_guided'
        assert engines[0].arguments['iterations'] == 5
        assert node.get_publisher_names_and_types_by_node('stereo_node', '/stereo')
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_the_realtime_file_applies_over_the_defaults_and_reaches_the_engine():
    context, node, engines = start_node(['--params-file', str(CONFIG),
                                         '--params-file', str(REALTIME)])
    try:
        realtime = yaml_parameters(REALTIME)
        assert realtime['weights'] == 'compact' and set(realtime) < set(PARAMETER_DEFAULTS)
        for name, value in realtime.items():
            assert node.get_parameter(name).value == value, name
        assert node.get_parameter('max_disparity').value == PARAMETER_DEFAULTS['max_disparity']
        profile = ('weights', 'network_scale', 'iterations')
        assert {k: engines[0].arguments[k] for k in profile} == {k: realtime[k] for k in profile}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_inconsistent_yaml_values_stop_the_start(tmp_path):
    edited = tmp_path / 'edited.yaml'
    edited.write_text(CONFIG.read_text().replace('min_depth: 0.0', 'min_depth: 200.0'))
    context = rclpy.Context()
    rclpy.init(context=context, args=['stereo_node', '--ros-args', '--params-file', str(edited)])
    try:
        with pytest.raises(ValueError, match='min_depth'):
            StereoNode(InertEngine, context=context)
    finally:
        rclpy.try_shutdown(context=context)


def test_launch_file_is_valid_python_naming_the_yaml_and_executable():
    source = LAUNCH.read_text()
    tree = ast.parse(source)
    compile(tree, str(LAUNCH), 'exec')
    functions = [node.name for node in tree.body if isinstance(node, ast.FunctionDef)]
    assert 'generate_launch_description' in functions
    strings = {node.value for node in ast.walk(tree)
               if isinstance(node, ast.Constant) and isinstance(node.value, str)}
    assert {'stereo_node.yaml', 'stereo_node', 'wave_stereo_ros', 'config'} <= strings
    assert not {topic for topic, _ in INPUTS} & strings, 'the topic names have one home: settings'


def test_launch_description_builds_when_launch_ros_is_installed():
    pytest.importorskip('launch_ros', reason='launch_ros is not on PyPI; a ROS install has it')
    namespace = {}
    exec(compile(LAUNCH.read_text(), str(LAUNCH), 'exec'), namespace)
    description = namespace['generate_launch_description']()
    assert any(type(entity).__name__ == 'Node' for entity in description.entities)
    defaults = {entity.name: ''.join(part.text for part in entity.default_value)
                for entity in description.entities if hasattr(entity, 'default_value')}
    assert defaults['namespace'] == NAMESPACE.strip('/')
    input_arguments = ('left_image', 'right_image', 'left_camera_info', 'right_camera_info')
    assert [defaults[name] for name in input_arguments] == [topic for topic, _ in INPUTS]


def test_install_has_the_yaml_and_launch_file(package_prefix):
    share = package_prefix / 'share' / 'wave_stereo_ros'
    assert (share / 'config' / 'stereo_node.yaml').read_text() == CONFIG.read_text()
    assert (share / 'config' / 'realtime.yaml').read_text() == REALTIME.read_text()
    assert (share / 'launch' / 'stereo.launch.py').read_text() == LAUNCH.read_text()
