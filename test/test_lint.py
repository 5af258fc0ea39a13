"""Lint as the ament templates do (flake8 rules and pep257 docstrings), with ruff."""

import subprocess
import sys
from pathlib import Path

from conftest import PACKAGE, REPO

LINTED = (PACKAGE, 'test', 'scripts', 'launch', 'setup.py')


def test_package_tests_scripts_launch_files_and_setup_pass_ruff():
    ruff = Path(sys.executable).with_name('ruff')
    result = subprocess.run([ruff, 'check', '--no-cache', *LINTED],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
