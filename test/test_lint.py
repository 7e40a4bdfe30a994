"""The standard ROS 2 linters (ament_flake8, ament_pep257) and a type check of the core."""
import subprocess
import sys

import pytest
from ament_flake8.main import main_with_errors
from ament_pep257.main import main as pep257_main

from graph_helpers import REPO

pytestmark = pytest.mark.unit
PATHS = [str(REPO / 'fwfr_takeoff'), str(REPO / 'test'), str(REPO / 'launch'),
         str(REPO / 'setup.py')]


def test_flake8():
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


def test_pep257():
    assert pep257_main(argv=PATHS) == 0, 'pep257 found problems (see the output above)'


def test_mypy_on_the_core():
    out = subprocess.run([sys.executable, '-m', 'mypy', '--ignore-missing-imports',
                          '--no-error-summary', str(REPO / 'fwfr_takeoff' / 'core')],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
