"""Style test: flake8 at 99 columns, as ament_flake8 runs it."""

import pathlib

from ament_flake8.main import main_with_errors
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    pkg = pathlib.Path(__file__).resolve().parents[1]
    rc, errors = main_with_errors(argv=['--linelength', '99', str(pkg)])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
