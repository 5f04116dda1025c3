"""Shared fixtures (all test dirs): an isolated ROS_DOMAIN_ID per test and an rclpy context."""

import itertools
import os

import pytest

_counter = itertools.count()


def allocate_domain_id():
    """Pick a ROS_DOMAIN_ID in 1..100 unlikely to clash with parallel runs or other tests."""
    return 1 + (os.getpid() * 37 + next(_counter) * 11) % 100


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
