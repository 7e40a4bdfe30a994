"""The standard ROS 2 linters (ament_flake8, ament_pep257) over the package and tests."""
from ament_flake8.main import main_with_errors
from ament_pep257.main import main as pep257_main

from graph_helpers import REPO

PATHS = [str(REPO / 'fwfr_takeoff'), str(REPO / 'test'), str(REPO / 'launch'),
         str(REPO / 'setup.py')]


def test_flake8():
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


def test_pep257():
    assert pep257_main(argv=PATHS) == 0, 'pep257 found problems (see the output above)'
