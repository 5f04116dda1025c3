"""Style test: docstrings checked by ament_pep257."""

import pathlib

from ament_pep257.main import main
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    pkg = pathlib.Path(__file__).resolve().parents[1]
    rc = main(argv=[str(pkg)])
    assert rc == 0, 'Found code style errors / warnings'
