"""The shared fixtures of conftest.py: DDS isolation and children in their own process group."""

import os
import sys
import tempfile
import time
from pathlib import Path

IGNORES_CTRL_C_AND_FORKS = """
import signal, subprocess, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
grandchild = subprocess.Popen(['sleep', '300'])
print(grandchild.pid, flush=True)
time.sleep(300)
"""


def running(pid):
    """Return whether `pid` is a live process (a zombie waiting to be reaped is not)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def first_line(child, timeout):
    """Wait until the child has printed a line; return it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        lines = child.output().splitlines()
        if lines:
            return lines[0]
        time.sleep(0.05)
    raise AssertionError(f'no output from {child.process.args} within {timeout} s')


def test_runs_get_a_private_domain_and_scratch_folders():
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 100
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    scratch = Path(os.environ['ROS_HOME']).parent
    assert Path(tempfile.gettempdir()).is_relative_to(scratch)


def test_child_inherits_the_run_environment_plus_extras(spawn):
    code = 'import os; print(os.environ["ROS_DOMAIN_ID"], os.environ["EXTRA"])'
    child = spawn([sys.executable, '-c', code], env={'EXTRA': 'yes'})
    assert child.wait(timeout=60) == 0
    assert child.output().split() == [os.environ['ROS_DOMAIN_ID'], 'yes']


def test_stop_escalates_past_ignored_sigint_and_ends_the_whole_group(spawn):
    child = spawn([sys.executable, '-c', IGNORES_CTRL_C_AND_FORKS])
    grandchild = int(first_line(child, timeout=60))
    assert child.stop(timeout=1.0) == -15  # SIGINT ignored, SIGTERM ended it
    deadline = time.monotonic() + 5
    while running(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not running(grandchild), f'grandchild {grandchild} outlived stop()'
