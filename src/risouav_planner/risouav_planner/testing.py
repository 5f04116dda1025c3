"""
Pytest plugin of the RISoUAV packages' own tests: what they need without the root conftest.

With it, a package's tests also run without the repository's root conftest.py
(`colcon test --packages-select <pkg>`, or pytest from inside the package).

- maps_dir: the shipped maps/ (RISOUAV_ROOT, which ros2_ws/env.sh sets, else the first
  directory above this file that holds maps/, found through the symlink install).
- Hypothesis is derandomized (profile 'ci', no example database), so that a run never depends
  on a draw; HYPOTHESIS_PROFILE=random searches randomly, and what it finds becomes an @example.
- The project's shared plugins in the repository's test/ (risouav_fixtures: ros_domain,
  ros_context; launch_testing_risouav: launch, test_node, wait_until) are loaded when the root
  conftest.py has not loaded them already (pytest refuses a plugin registered twice).

A package's test/conftest.py imports `pytest_configure` from here (one line); pytest and
hypothesis are test dependencies only, and nothing else imports this module.
"""

import os
import pathlib
import sys

from hypothesis import settings
import pytest

SHARED_PLUGINS = ('risouav_fixtures', 'launch_testing_risouav')

settings.register_profile('ci', derandomize=True, database=None, deadline=None)
settings.register_profile('random', derandomize=False, database=None, deadline=None)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci'))


def repo_root():
    """Return the checkout that holds maps/ and the shared test/ plugins."""
    env = pathlib.Path(os.environ.get('RISOUAV_ROOT') or '/nonexistent')
    if (env / 'maps').is_dir():
        return env
    for d in pathlib.Path(__file__).resolve().parents:
        if (d / 'maps').is_dir():
            return d
    raise RuntimeError(f'no maps/ in RISOUAV_ROOT or above {__file__}')


def use_in(config):
    """Register this plugin and the shared ones, each once, on a pytest config."""
    shared = str(repo_root() / 'test')
    if shared not in sys.path:
        sys.path.insert(0, shared)
    for name in (__name__,) + SHARED_PLUGINS:
        if not config.pluginmanager.has_plugin(name):
            config.pluginmanager.import_plugin(name)


def pytest_configure(config):
    """Register this plugin and the shared ones unless already registered (idempotent)."""
    use_in(config)


@pytest.fixture(scope='session')
def maps_dir():
    """Return the repository's maps/ directory."""
    return repo_root() / 'maps'
