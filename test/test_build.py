"""The colcon install and the pip wheel contain what `ros2 run`, launch files and users need."""

import configparser
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from conftest import PACKAGE, REPO

SITE_PACKAGES = Path('lib') / f'python{sys.version_info.major}.{sys.version_info.minor}' / \
    'site-packages'


def console_scripts():
    """Return {name: 'module:function'} as setup.cfg declares them (for pip and for CMake)."""
    config = configparser.ConfigParser()
    config.read(REPO / 'setup.cfg')
    lines = config['options.entry_points']['console_scripts'].strip().splitlines()
    return dict((part.strip() for part in line.split('=')) for line in lines)


def source_files(folder, suffix):
    return sorted(path.relative_to(REPO / folder) for path in (REPO / folder).rglob(f'*{suffix}')
                  if '__pycache__' not in path.parts)


def test_package_xml_is_a_valid_format_3_interface_package():
    from catkin_pkg.package import parse_package

    manifest = parse_package(REPO / 'package.xml')
    manifest.validate()
    assert manifest.package_format == 3
    assert manifest.get_build_type() == 'ament_cmake'
    assert 'rosidl_interface_packages' in [group.name for group in manifest.member_of_groups]
    assert 'rosidl_default_generators' in [d.name for d in manifest.buildtool_depends]
    runtime = {d.name for d in manifest.exec_depends}
    assert {'rclpy', 'sensor_msgs', 'stereo_msgs', 'std_msgs', 'diagnostic_msgs',
            'message_filters', 'python3-numpy', 'python3-opencv',
            'rosidl_default_runtime'} <= runtime
    assert 'cv_bridge' not in runtime  # nothing imports it: images are decoded with numpy/OpenCV


def test_stereo_node_runs_the_way_ros2_run_finds_it(ros_executable):
    executable = ros_executable('stereo_node')
    result = subprocess.run([executable, '--help'], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'usage' in result.stdout.lower()


def test_every_console_script_has_a_launcher_with_a_working_interpreter(ros_executable):
    scripts = console_scripts()
    # `benchmark` is the deprecated alias of `backend_benchmark`, kept for one release.
    assert set(scripts) == {'stereo_node', 'play_bag', 'replay_bag', 'evaluate', 'dataset_to_bag',
                            'train', 'export', 'backend_benchmark', 'benchmark'}
    for name, target in scripts.items():
        text = ros_executable(name).read_text()
        interpreter = Path(text.splitlines()[0].removeprefix('#!'))
        assert os.access(interpreter, os.X_OK), f'{name}: shebang names {interpreter}'
        module, function = target.split(':')
        assert f'from {module} import {function}\n' in text, f'{name} does not call {target}'


def test_share_holds_package_xml_msg_config_launch_and_the_index_marker(package_prefix):
    share = package_prefix / 'share' / PACKAGE
    assert (share / 'package.xml').read_text() == (REPO / 'package.xml').read_text()
    assert (package_prefix / 'share/ament_index/resource_index/packages' / PACKAGE).is_file()
    for folder, suffix in (('msg', '.msg'), ('config', '.yaml'), ('launch', '.py')):
        for relative in source_files(folder, suffix):
            installed = share / folder / relative
            assert installed.is_file() and \
                installed.read_bytes() == (REPO / folder / relative).read_bytes(), \
                f'{installed} is missing or stale: rerun scripts/setup.sh'
    assert (share / 'msg' / 'StereoInferenceInfo.msg').is_file()


def test_installed_package_works_without_the_source_tree(package_prefix, tmp_path):
    site = package_prefix / SITE_PACKAGES
    for relative in source_files(PACKAGE, '.py'):
        assert (site / PACKAGE / relative).is_file(), \
            f'{relative} not installed: rerun scripts/setup.sh'
    code = ('import wave_stereo_ros, wave_stereo_ros.msg, wave_stereo_ros.inference.result;'
            'print(wave_stereo_ros.__file__);'
            'print(wave_stereo_ros.msg.StereoInferenceInfo.__module__)')
    env = dict(os.environ, PYTHONPATH=str(site))
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=tmp_path, env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    init_file, message_module = result.stdout.split()
    assert Path(init_file) == site / PACKAGE / '__init__.py'
    assert Path(init_file).read_text() == (REPO / PACKAGE / '__init__.py').read_text()
    assert message_module == 'wave_stereo_ros.msg._stereo_inference_info'


@pytest.mark.skipif(not (REPO / '.env.sh').is_file(),
                    reason='.env.sh is written by scripts/setup.sh (the PyPI setup) only')
def test_env_file_alone_sets_up_ros_and_can_be_sourced_twice(package_prefix, tmp_path):
    script = ('source .env.sh && source .env.sh && python -c "import rclpy, wave_stereo_ros.msg" '
              '&& env -0')
    bare = {'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path)}
    result = subprocess.run(['bash', '-c', script], cwd=REPO, env=bare, capture_output=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr.decode()
    env = dict(item.split('=', 1) for item in result.stdout.decode().split('\0') if item)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_HOME'] == str(REPO / 'log' / 'ros')
    assert env['AMENT_PREFIX_PATH'].split(':')[0] == str(package_prefix)
    assert env['PYTHONPATH'].split(':') == [str(REPO), str(package_prefix / SITE_PACKAGES)]
    for name in ('PATH', 'LD_LIBRARY_PATH'):
        entries = env[name].split(':')
        assert len(entries) == len(set(entries)), f'{name} repeats entries: {entries}'


@pytest.mark.skipif(str(REPO) not in sys.path,
                    reason='the source tree is not on PYTHONPATH (source .env.sh puts it there)')
def test_source_tree_and_generated_interface_import_together():
    import wave_stereo_ros
    import wave_stereo_ros.inference.result
    from wave_stereo_ros.msg import StereoInferenceInfo

    assert Path(wave_stereo_ros.inference.result.__file__).is_relative_to(REPO / PACKAGE), \
        'source edits would need a rebuild: source .env.sh, which puts the tree first'
    assert StereoInferenceInfo(dropped_frames=7).dropped_frames == 7


def test_pip_wheel_installs_library_scripts_and_msg(tmp_path):
    # Build from a copy: setuptools leaves build/ and egg-info behind in the tree it builds.
    tree = tmp_path / 'tree'
    tree.mkdir()
    for name in ('setup.py', 'setup.cfg', 'package.xml'):
        shutil.copy2(REPO / name, tree / name)
    for folder in (PACKAGE, 'msg', 'config', 'launch'):
        shutil.copytree(REPO / folder, tree / folder,
                        ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
    wheel_dir = tmp_path / 'wheel'
    subprocess.run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '--no-build-isolation',
                    '--quiet', '--wheel-dir', wheel_dir, tree], check=True, timeout=300)
    (wheel,) = wheel_dir.glob(f'{PACKAGE}-*.whl')
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        entry_points = next(n for n in names if n.endswith('.dist-info/entry_points.txt'))
        declared = archive.read(entry_points).decode()
    for relative in source_files(PACKAGE, '.py'):
        assert f'{PACKAGE}/{relative.as_posix()}' in names, \
            f'{relative} is not in the wheel: does each folder above it have an __init__.py?'
    for name, target in console_scripts().items():
        assert f'{name} = {target}' in declared
    data = next(n for n in names if n.endswith('.data/data/share/wave_stereo_ros/package.xml'))
    assert data.replace('package.xml', 'msg/StereoInferenceInfo.msg') in names

    # Install it into a bare venv that borrows the dependencies, away from the colcon install,
    # and check the message definition is found through sys.prefix.
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', venv], check=True)
    dependencies = sysconfig.get_paths()['purelib']
    (venv / SITE_PACKAGES / 'dependencies.pth').write_text(f'{dependencies}\n')
    venv_python = venv / 'bin' / 'python'
    env = {key: value for key, value in os.environ.items()
           if key not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    subprocess.run([sys.executable, '-m', 'pip', '--python', venv_python, 'install', '--quiet',
                    '--no-deps', wheel], check=True, timeout=300, env=env)
    code = ('import wave_stereo_ros.pipeline.typestore as t;'
            'print(t.typestore().types[t.INFERENCE_INFO].__name__);'
            'print(t.__file__)')
    result = subprocess.run([venv_python, '-c', code], capture_output=True, text=True,
                            cwd=tmp_path, env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    class_name, module_file = result.stdout.split()
    assert class_name == 'wave_stereo_ros__msg__StereoInferenceInfo'
    assert Path(module_file).is_relative_to(venv)
    for name in console_scripts():
        assert os.access(venv / 'bin' / name, os.X_OK)


def test_readme_is_short_and_its_documentation_links_resolve():
    import re

    readme = (REPO / 'README.md').read_text()
    assert len(readme) < 8000  # set-up, quick start and links; the reference lives in docs/
    assert 'make demo' in readme and 'make test' in readme
    links = re.findall(r'\]\((docs/[^)]+)\)', readme)
    assert {'docs/node.md', 'docs/offline.md', 'docs/training.md', 'docs/deployment.md',
            'docs/architecture.md'} <= set(links)
    for link in links:
        assert (REPO / link).is_file(), link
