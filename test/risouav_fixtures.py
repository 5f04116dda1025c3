"""Shared test fixtures (all test dirs): an isolated ROS domain per test, rclpy, the CLI."""

import itertools
import os
import shutil
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

_counter = itertools.count()

# Issue 17: end-to-end missions run on /clock at this many times real time (risouav mission
# --speed); RISOUAV_TEST_SPEED=real runs them in real time, as a user without --speed does.
_SPEED = os.environ.get('RISOUAV_TEST_SPEED', '4')
MISSION_SPEED = 1.0 if _SPEED == 'real' else float(_SPEED)
SPEED_ARGS = [] if _SPEED == 'real' else ['--speed', _SPEED]
# The same for a test that starts the mission launch file itself (its use_sim_time/speed args).
LAUNCH_SPEED_ARGS = {} if _SPEED == 'real' else {'use_sim_time': 'true', 'speed': _SPEED}


def worker_domain(base, size, salt):
    """
    A ROS_DOMAIN_ID in base..base+size-1, in this pytest-xdist worker's own share of them.

    `make test` runs the tests that fly no mission on several workers at once: each worker
    draws from its own slice, so two tests running side by side never share a domain.
    """
    workers = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    worker = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
    share = size // workers
    return base + worker * share + salt % share


DENSE_URBAN = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'maps',
                           'dense_urban')


def allocate_domain_id():
    """Pick a ROS_DOMAIN_ID in 1..100 unlikely to clash with parallel runs or other tests."""
    return worker_domain(1, 100, os.getpid() * 37 + next(_counter) * 11)


@pytest.fixture
def ros_domain(monkeypatch):
    """Give the test (and every process it starts) its own ROS domain on localhost."""
    domain = allocate_domain_id()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain


@pytest.fixture
def ros_context(ros_domain):
    """Provide an rclpy context on the test's domain, shut down after the test."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    context.try_shutdown()


def run_risouav(*args, timeout=60, env=None):
    """Run `risouav ARGS` as a user does (the installed command); return the CompletedProcess."""
    exe = shutil.which('risouav')
    cmd = [exe] if exe else [sys.executable, '-m', 'risouav_bridge.cli.main']
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout,
                          env=dict(os.environ if env is None else env, PYTHONUNBUFFERED='1'))


@pytest.fixture(scope='session')
def speed4_mission(tmp_path_factory):
    """
    `risouav mission maps/dense_urban --seed 0 --speed 4`, flown once per session.

    For the tests that check one plain mission from different sides (its clock in
    test_mission_speed, its MAVLink signing in test_mavlink_security), so that the suite flies
    it once. On its own ROS domain. Returns out (the --out dir), returncode, output and wall_s
    (the test process's own monotonic clock around the whole command); the tests assert.
    """
    out = tmp_path_factory.mktemp('speed4') / 'mission'
    env = dict(os.environ, ROS_DOMAIN_ID=str(allocate_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    t0 = time.monotonic()
    proc = run_risouav('mission', DENSE_URBAN, '--out', out, '--seed', 0, '--speed', 4,
                       timeout=900, env=env)
    return SimpleNamespace(out=out, returncode=proc.returncode, output=proc.stdout + proc.stderr,
                           wall_s=time.monotonic() - t0)
