"""The layer rules of docs/architecture.md hold: import-linter's contracts in .importlinter."""

import configparser
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import PACKAGE, REPO

from wave_stereo_ros import share


def lint_imports_command():
    """Return the command that runs import-linter's `lint-imports`; skip where it is missing."""
    beside = Path(sys.executable).with_name('lint-imports')
    if beside.is_file():
        return [str(beside)]
    if importlib.util.find_spec('importlinter') is not None:
        return [sys.executable, '-c',
                'from importlinter.cli import lint_imports_command; lint_imports_command()']
    pytest.skip(f'import-linter is not installed (no {beside}, no importlinter module for '
                f'{sys.executable}): pip install import-linter==2.17, as requirements.txt pins')


def test_every_import_linter_contract_is_kept():
    # lint-imports puts its working folder first on sys.path, so the source tree is checked.
    result = subprocess.run([*lint_imports_command(), '--no-cache', '--no-logo'], cwd=REPO,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert ', 0 broken.' in result.stdout, result.stdout


def test_the_contracts_cover_every_layer_and_list_no_exceptions():
    config = configparser.ConfigParser()
    config.read(REPO / '.importlinter')
    contracts = [config[name] for name in config.sections() if name.startswith('importlinter:')]
    assert not [c.name for c in contracts if 'ignore_imports' in c], 'no exceptions: move the code'
    layers = config['importlinter:contract:layers']
    assert layers['exhaustive'] == 'True'
    named = {part.strip(' ()') for line in layers['layers'].split('\n')
             for part in line.split('|') if part.strip()}
    top_level = {path.stem for path in (REPO / PACKAGE).iterdir()
                 if (path.suffix == '.py' and path.stem != '__init__')
                 or (path / '__init__.py').is_file()}
    assert top_level <= named, f'give these a layer in .importlinter: {top_level - named}'


def test_share_reads_the_ament_index_as_ament_index_python_does(tmp_path, monkeypatch):
    # share.py is in the bottom layer, stdlib only, so it reads the index itself.
    plain, indexed, second = tmp_path / 'plain', tmp_path / 'indexed', tmp_path / 'second'
    for prefix in (indexed, second):
        marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
        marker.parent.mkdir(parents=True)
        marker.write_text('')
        (prefix / 'share' / PACKAGE).mkdir()
    plain.mkdir()
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(map(str, (plain, indexed, second))))
    assert share.ament_share_directory() == indexed / 'share' / PACKAGE
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        pass
    else:
        assert Path(get_package_share_directory(PACKAGE)) == indexed / 'share' / PACKAGE
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(plain))
    assert share.ament_share_directory() is None
    monkeypatch.delenv('AMENT_PREFIX_PATH')
    assert share.ament_share_directory() is None
