"""Helpers shared by the in-process ROS 2 tests (every wait is bounded)."""
from __future__ import annotations

import time
from typing import Callable, TypeVar

T = TypeVar("T")


def spin_until(executor, predicate: Callable[[], T], timeout_s: float) -> T:
    """Spin ``executor`` until ``predicate()`` is truthy or ``timeout_s`` [s] have passed.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor holding the nodes under test.
    predicate : callable
        Checked before every ``spin_once(timeout_sec=0.01)``.
    timeout_s : float
        Deadline [s] (wall time, monotonic clock).

    Returns
    -------
    The last value of ``predicate()`` (falsy when the deadline passed first).
    """
    deadline = time.monotonic() + timeout_s
    result = predicate()
    while not result and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        result = predicate()
    return result


def spin_for(executor, duration_s: float) -> None:
    """Spin ``executor`` for ``duration_s`` [s] of wall time."""
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
