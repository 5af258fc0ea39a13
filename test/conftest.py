"""Shared test setup: a private DDS domain per run, scratch ROS_HOME/TMPDIR, child processes.

The environment is fixed here, at import, before any test module can import rclpy, and child
processes inherit it: every run gets a random ``ROS_DOMAIN_ID`` and loopback-only discovery, so
tests never meet other people's nodes on a shared machine, and logs stay out of ``~/.ros``.

Fixtures for other tests:
- ``spawn(argv, name=None, env=None, cwd=None) -> Child`` starts a process in its own process
  group (a Python child: ``[sys.executable, "-c", code]``); every child is stopped after the test.
- ``auto_choice_on_cpu``: the backend, precision and device string that ``auto`` picks here;
- ``ros_executable(name) -> Path`` resolves an executable the way ``ros2 run wave_stereo_ros
  NAME`` does, after ``scripts/setup.sh`` and ``source .env.sh``.

The marker ``@pytest.mark.needs_precision(backend, precision)`` skips a test where that runtime
reports it cannot run the precision on this CPU (OpenVINO bf16 without AMX or avx512_bf16),
with the runtime's own capability list as the reason; everywhere else the test runs.
"""

import os
import random
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import pytest

PACKAGE = 'wave_stereo_ros'
REPO = Path(__file__).resolve().parents[1]

_SCRATCH = Path(tempfile.mkdtemp(prefix='wave_stereo_ros_test_'))
os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_HOME'] = str(_SCRATCH / 'ros_home')
os.environ['TMPDIR'] = str(_SCRATCH / 'tmp')
(_SCRATCH / 'tmp').mkdir()
tempfile.tempdir = None  # make tempfile read the new TMPDIR
# A suite started in the background (`setsid nohup make test &`) inherits SIGINT ignored, and
# its children would too, so Ctrl-C (and Child.stop's first signal) would not reach them. A
# handler, unlike an ignore, is reset to the default by exec: children start as in a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_report_header(config):
    """Say which DDS domain this run uses, to tell runs apart in logs."""
    return (f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (random), discovery LOCALHOST, "
            f'scratch {_SCRATCH}')


def pytest_configure(config):
    """Register the capability marker."""
    config.addinivalue_line('markers', 'needs_precision(backend, precision): skip where the '
                            'runtime reports this CPU cannot run that precision')


def pytest_runtest_setup(item):
    """Skip a test whose ``needs_precision`` this machine's runtime does not report."""
    for mark in item.iter_markers('needs_precision'):
        from wave_stereo_ros.inference.capabilities import unavailable

        backend, precision = mark.args
        missing = unavailable(backend, precision)
        if missing:
            pytest.skip(f'needs {backend} {precision}: {missing}')


@pytest.fixture(scope='session')
def auto_choice_on_cpu():
    """Return what ``backend: auto`` and ``precision: auto`` give here with ``device: cpu``.

    Attributes ``backend``, ``precision``, ``reason`` and ``device``, the engine's device string
    (``cpu`` for torch, ``openvino:CPU`` for OpenVINO).
    """
    from types import SimpleNamespace

    from wave_stereo_ros.inference.capabilities import this_machine
    from wave_stereo_ros.inference.runtime_choice import choose_runtime

    chosen = choose_runtime(this_machine(), device='cpu')
    device = 'cpu' if chosen.backend == 'torch' else f'{chosen.backend}:CPU'
    return SimpleNamespace(**vars(chosen), device=device)


def pytest_unconfigure(config):
    """Remove the run's scratch folder (ROS logs, temporary files)."""
    shutil.rmtree(_SCRATCH, ignore_errors=True)


class Child:
    """A process in its own process group, so that stopping it also stops what it started.

    Its stdout and stderr go together to ``log_path``; ``output()`` reads them.
    """

    def __init__(self, argv, log_path, env, cwd):
        self.log_path = log_path
        with open(log_path, 'wb') as log:
            self.process = subprocess.Popen(
                [str(arg) for arg in argv], stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, env=env, cwd=cwd, start_new_session=True)

    def output(self):
        """Return what the child printed so far."""
        return self.log_path.read_text(errors='replace')

    def wait(self, timeout):
        """Wait for the child to exit by itself; return its exit code."""
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f'{self.process.args} still running after {timeout} s; output:\n{self.output()}'
            ) from None

    def stop(self, timeout=10.0):
        """Stop the group: SIGINT (rclpy shuts down cleanly), then SIGTERM, then SIGKILL.

        Returns the child's exit code.
        """
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            self._signal_group(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        self._signal_group(signal.SIGKILL)  # whatever the leader left behind in its group
        return self.process.wait()

    def _signal_group(self, sig):
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass


@pytest.fixture
def spawn(tmp_path):
    """Start child processes that inherit this run's ROS environment; stop them all afterwards.

    ``env`` entries are added to (or, with value None, removed from) the inherited environment.
    """
    children = []

    def start(argv, name=None, env=None, cwd=None):
        merged = dict(os.environ)
        for key, value in (env or {}).items():
            if value is None:
                merged.pop(key, None)
            else:
                merged[key] = str(value)
        label = name or Path(str(argv[0])).name
        log_path = tmp_path / f'{label}-{len(children)}.log'
        child = Child(argv, log_path, merged, cwd)
        children.append(child)
        return child

    yield start
    for child in children:
        child.stop()


@pytest.fixture(scope='session')
def package_prefix():
    """Install prefix of wave_stereo_ros, found as ``ros2 run`` finds it (the ament index)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        pytest.fail(f'{PACKAGE} is not on AMENT_PREFIX_PATH: run scripts/setup.sh, then '
                    'source .env.sh (or source install/setup.bash after colcon build)')


@pytest.fixture(scope='session')
def ros_executable(package_prefix):
    """Return ``name -> Path`` of an installed executable, where ``ros2 run`` looks for it."""

    def resolve(name):
        path = package_prefix / 'lib' / PACKAGE / name
        assert path.is_file(), f'{path} missing: rerun scripts/setup.sh (colcon build)'
        assert os.access(path, os.X_OK), f'{path} is not executable'
        return path

    return resolve
