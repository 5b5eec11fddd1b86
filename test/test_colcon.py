"""The colcon path a user with a real ROS 2 Jazzy install takes, tested.

Builds the package with `colcon build` in a temporary workspace, sources install/setup.bash
and runs every installed executable under install/arm2r/lib/arm2r with --help (what
`ros2 run arm2r <exe> --help` executes). Also checks the ament index marker and the share/
data files are installed.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


def _console_scripts() -> list[str]:
    text = (REPO / 'setup.py').read_text()
    return re.findall(r"'(\w+) = arm2r\.[\w.]+:\w+'", text)


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    colcon = VENV_BIN / 'colcon'
    assert colcon.exists(), 'colcon-common-extensions must be in the venv (requirements.txt)'
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'arm2r'
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'out', '__pycache__', '.pytest_cache',
        '.ruff_cache', '.hypothesis', '*.egg-info'))
    env = dict(os.environ, PATH=f'{VENV_BIN}:{os.environ["PATH"]}')
    result = subprocess.run(
        [str(colcon), 'build', '--event-handlers', 'console_direct-'],
        cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws / 'install'


def test_entry_points_listed():
    assert set(_console_scripts()) >= {
        'dynamics_node', 'kinematics_node', 'torque_controller_node', 'bringup', 'bag', 'demo'}


def test_ament_index_and_share_files(colcon_install):
    share = colcon_install / 'arm2r' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'arm2r').is_file()
    assert (share / 'arm2r' / 'package.xml').is_file()
    assert (share / 'arm2r' / 'config' / 'arm2r.yaml').is_file()


@pytest.mark.parametrize('exe', _console_scripts())
def test_installed_executable_answers_help(colcon_install, exe):
    lib = colcon_install / 'arm2r' / 'lib' / 'arm2r'
    assert (lib / exe).is_file(), f'{exe} not installed under lib/arm2r'
    # Source the setup file in the same shell that runs the executable (as a user does).
    script = f'source "{colcon_install}/setup.bash" && "{lib / exe}" --help'
    result = subprocess.run(['bash', '-c', script], capture_output=True, text=True, timeout=60,
                            cwd='/')  # not the repo: the installed package must be used
    assert result.returncode == 0, result.stderr[-2000:]
    assert 'usage' in result.stdout.lower(), result.stdout[-2000:]
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('exe', _console_scripts())
def test_venv_executable_answers_help_from_any_directory(exe, tmp_path):
    """Without a ROS install: `make venv` installs arm2r (editable) into .venv, so each console
    script in .venv/bin runs from any directory (not only `python -m` from the repo root)."""
    script = VENV_BIN / exe
    assert script.is_file(), f'{script} missing: make venv installs the package into .venv'
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    result = subprocess.run([str(script), '--help'], capture_output=True, text=True, timeout=60,
                            cwd=tmp_path, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f'usage: {exe}' in result.stdout, result.stdout[-2000:]


@pytest.mark.parametrize('exe', ['bag', 'demo'])
def test_a_missing_optional_package_is_one_line(exe, tmp_path):
    code = ('import sys; sys.modules["mcap"] = None\n'
            f'from arm2r.optional import {exe}_main\n'
            f'sys.exit({exe}_main(["--help"]))\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60, cwd=REPO)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f'error: {exe} needs the Python package(s) mcap (pip install -r requirements.txt, or '
        'make venv)']
