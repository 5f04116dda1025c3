"""risouav_bridge's tests take their fixtures from risouav_planner.testing (see there)."""

from risouav_planner.testing import pytest_configure  # noqa: F401  (the hook pytest calls)
