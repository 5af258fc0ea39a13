"""The installed stereo_node executable, as `ros2 run wave_stereo_ros stereo_node` starts it.

A start-up failure must end with one clear line and exit status 1, never a traceback; a good
start runs until SIGINT and exits 0.
"""

import time
from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'stereo_node.yaml'


def run_to_exit(spawn, ros_executable, *ros_args, timeout=120.0):
    child = spawn([ros_executable('stereo_node'), '--ros-args', *ros_args], name='stereo_node')
    code = child.wait(timeout)
    return code, child.output()


YAML = ('--params-file', str(CONFIG))


@pytest.mark.parametrize('ros_args, expected', [
    ((*YAML, '-p', 'iterations:=99'), 'iterations out of range'),
    ((*YAML, '-p', 'slop:=0.0'), 'slop out of range'),
    (('-p', 'iterations:=eight'), "'iterations' to 'eight' of type 'STRING', expecting"),
    ((*YAML, '-p', 'point_cloud.min_depth:=50.0', '-p', 'point_cloud.max_depth:=10.0'),
     'point_cloud.min_depth (50.0) must be smaller than point_cloud.max_depth (10.0)'),
    ((*YAML, '-p', 'weights:=/nonexistent/zeroshot.pth'),
     'no weights file at /nonexistent/zeroshot.pth'),
    ((*YAML, '-p', 'device:=cuda:99'), "device 'cuda:99' requested"),
    ((*YAML, '-p', 'device:=cpu', '-p', 'precision:=fp64'), 'precision must be one of'),
])
def test_start_up_failure_is_one_clear_message_and_exit_status_1(
        spawn, ros_executable, ros_args, expected):
    code, output = run_to_exit(spawn, ros_executable, *ros_args)
    assert code == 1, output
    assert 'Traceback' not in output, output
    assert '[stereo_node]: cannot start:' in output
    assert expected in output, output


def test_help_lists_topics_and_parameters(spawn, ros_executable):
    child = spawn([ros_executable('stereo_node'), '--help'], name='stereo_node_help')
    assert child.wait(60.0) == 0
    output = child.output()
    for text in ('left/image_rect', 'points2', 'reliable_qos', 'point_cloud.decimation'):
        assert text in output


def test_good_start_runs_until_sigint_and_exits_cleanly(spawn, ros_executable, tmp_path,
                                                        auto_choice_on_cpu):
    torch = pytest.importorskip('torch')
    from wave_stereo_ros.model import WaveStereo, WaveStereoConfig, save_checkpoint

    torch.manual_seed(0)
    weights = tmp_path / 'random.pth'
    save_checkpoint(weights, WaveStereo(WaveStereoConfig()))
    child = spawn([ros_executable('stereo_node'), '--ros-args', *YAML,
                   '-p', f'weights:={weights}', '-p', 'device:=cpu', '-r', '__ns:=/startup'],
                  name='stereo_node_good', env={'RMW_FASTRTPS_PUBLICATION_MODE': None})
    deadline = time.monotonic() + 120.0
    chosen = auto_choice_on_cpu
    while f'ready: engine on {chosen.device} ({chosen.precision})' not in child.output():
        assert child.process.poll() is None, child.output()
        assert time.monotonic() < deadline, child.output()
        time.sleep(0.2)
    assert 'Fast DDS publication mode: ASYNCHRONOUS (RMW_FASTRTPS_PUBLICATION_MODE)' in (
        child.output())
    assert chosen.reason in child.output()  # the log says why auto chose it
    assert child.stop() == 0, child.output()
    assert 'Traceback' not in child.output()
