"""Root conftest: the project's pytest plugins apply to every test directory."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), 'test'))

pytest_plugins = ['risouav_fixtures', 'launch_testing_risouav']
