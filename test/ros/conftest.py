"""
Fixtures of the ROS tests: a fresh context per test, and the controller harness.

Teardown order: the test's nodes and executors (the harness closes them), then the
context.
"""
import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers import ControllerHarness  # noqa: E402


@pytest.fixture
def ros_context():
    """Yield a fresh, initialised :class:`rclpy.Context`, shut down after the test."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture
def harness(ros_context):
    """
    Yield a :class:`ros_helpers.ControllerHarness`, closed after the test.

    The harness runs a single-threaded executor.
    """
    h = ControllerHarness(ros_context)
    try:
        yield h
    finally:
        h.close()


@pytest.fixture
def home(tmp_path):
    """Yield a home folder of the test's own, with ``~/.ros/ddmr_lti_controller``."""
    folder = tmp_path / "home"
    (folder / ".ros" / "ddmr_lti_controller").mkdir(parents=True)
    return folder


@pytest.fixture
def procs():
    """Node processes of a test; any still running at teardown is killed."""
    started = []
    yield started
    for p in started:
        p.kill()
