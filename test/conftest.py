"""Shared pytest setup: keep DDS on this machine and provide ROS 2 fixtures.

The environment is fixed at import time, before any test imports rclpy, so that a
plain ``pytest`` run (without ``make``) cannot talk to other hosts or other domains.
"""
import os
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = os.environ.get("ROS_DOMAIN_ID", "42")

import pytest  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ros_helpers import spin_for, spin_until  # noqa: E402,F401  (re-exported for tests)


@pytest.fixture
def ros_context():
    """A fresh, initialised :class:`rclpy.Context`, shut down after the test.

    Tests destroy their nodes and shut their executor down before this teardown runs.
    """
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
