"""Lint as the ament templates do (flake8 rules and pep257 docstrings), with ruff."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import PACKAGE, REPO

LINTED = (PACKAGE, 'test', 'scripts', 'launch', 'setup.py')


def ruff_command():
    """Return the command that runs ruff: beside sys.executable, on PATH, or `python -m ruff`.

    Skip the test, naming the places looked in, where none of them has it.
    """
    beside = Path(sys.executable).with_name('ruff')
    if beside.is_file():
        return [str(beside)]
    on_path = shutil.which('ruff')
    if on_path is not None:
        return [on_path]
    if importlib.util.find_spec('ruff') is not None:
        return [sys.executable, '-m', 'ruff']
    pytest.skip(f'ruff is not installed: not at {beside}, not on PATH, and `{sys.executable} '
                '-m ruff` finds no ruff module (pip install ruff)')


def test_package_tests_scripts_launch_files_and_setup_pass_ruff():
    result = subprocess.run([*ruff_command(), 'check', '--no-cache', *LINTED],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_is_looked_for_beside_python_then_on_path_then_as_a_module(tmp_path, monkeypatch):
    python = tmp_path / 'venv' / 'bin' / 'python'
    monkeypatch.setattr(sys, 'executable', str(python))
    monkeypatch.setenv('PATH', str(tmp_path / 'bin'))
    monkeypatch.setattr(importlib.util, 'find_spec', lambda name: None)
    with pytest.raises(pytest.skip.Exception) as skipped:
        ruff_command()
    reason = str(skipped.value)
    assert str(python.with_name('ruff')) in reason and 'PATH' in reason and '-m ruff' in reason

    monkeypatch.setattr(importlib.util, 'find_spec', lambda name: object())
    assert ruff_command() == [str(python), '-m', 'ruff']
    for folder in (tmp_path / 'bin', python.parent):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / 'ruff').write_text('#!/bin/sh\n')
        (folder / 'ruff').chmod(0o755)
    assert ruff_command() == [str(python.with_name('ruff'))]
    (python.with_name('ruff')).unlink()
    assert ruff_command() == [str(tmp_path / 'bin' / 'ruff')]
