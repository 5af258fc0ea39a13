"""--params-file: the offline tools take their settings from the node's parameter files."""

from pathlib import Path

import pytest

from wave_stereo_ros.offline import evaluate, replay_bag
from wave_stereo_ros.offline.parameters_file import (
    ParametersFileError,
    parse_with_parameters_file,
    read_parameters_file,
)
from wave_stereo_ros.settings import DEFAULTS

REALTIME = Path(__file__).resolve().parents[1] / 'config' / 'realtime.yaml'


def write(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return path


def test_the_node_sections_are_merged_and_nested_names_joined(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    iterations: 5\n'
                           '    point_cloud:\n      max_depth: 20\n'
                           'stereo_node:\n  ros__parameters:\n    network_scale: 0.5\n'
                           'other_node:\n  ros__parameters:\n    iterations: 9\n')
    assert read_parameters_file(path) == {'iterations': 5, 'point_cloud.max_depth': 20.0,
                                          'network_scale': 0.5}


@pytest.mark.parametrize('body, message', [
    ('    iteration: 5\n', 'sets iteration, which stereo_node does not have'),
    ('    iterations: 0\n', 'iterations in '),
    ('    iterations: "5"\n', 'iterations must be a int'),
    ('    backend: tensorflow\n', 'tensorflow'),
])
def test_a_value_the_node_would_refuse_is_named(tmp_path, body, message):
    path = write(tmp_path, '/**:\n  ros__parameters:\n' + body)
    with pytest.raises(ParametersFileError, match=message):
        read_parameters_file(path)


def test_a_file_without_node_parameters_or_not_yaml_is_refused(tmp_path):
    with pytest.raises(ParametersFileError, match='no ros__parameters for stereo_node'):
        read_parameters_file(write(tmp_path, 'other_node:\n  ros__parameters: {a: 1}\n'))
    with pytest.raises(ParametersFileError, match='cannot read parameter file'):
        read_parameters_file(write(tmp_path, '/**: [unclosed\n'))
    with pytest.raises(ParametersFileError, match='cannot read parameter file'):
        read_parameters_file(tmp_path / 'missing.yaml')


def test_evaluate_takes_the_realtime_profile_and_flags_still_win(capsys):
    args = parse_with_parameters_file(evaluate.build_parser(),
                                      ['--bundled-sample', '--params-file', str(REALTIME)])
    realtime = read_parameters_file(REALTIME)
    assert args.weights == 'compact' and args.iterations == [realtime['iterations']]
    assert args.network_scale == realtime['network_scale']
    printed = capsys.readouterr().out
    assert f'from {REALTIME}: ' in printed and 'weights=compact' in printed
    assert 'warmup' not in printed  # node-only parameters have no flag here
    args = parse_with_parameters_file(evaluate.build_parser(), [
        '--bundled-sample', '--params-file', str(REALTIME), '--iterations', '6', '7',
        '--network-scale', '1.0'])
    assert args.iterations == [6, 7] and args.network_scale == 1.0
    args = parse_with_parameters_file(evaluate.build_parser(), ['--bundled-sample'])
    assert args.weights == DEFAULTS['weights'] and args.iterations == [DEFAULTS['iterations']]


def test_replay_bag_takes_engine_and_output_settings_from_the_file(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    weights: compact\n    slop: 0.05\n'
                           '    point_cloud:\n      max_depth: 20.0\n    reliable_qos: true\n')
    args = parse_with_parameters_file(replay_bag.build_parser(),
                                      ['in', 'out', '--params-file', str(path)])
    assert (args.weights, args.slop, args.max_depth) == ('compact', 0.05, 20.0)
    with pytest.raises(SystemExit):
        parse_with_parameters_file(replay_bag.build_parser(),
                                   ['in', 'out', '--params-file', str(tmp_path / 'none.yaml')])
