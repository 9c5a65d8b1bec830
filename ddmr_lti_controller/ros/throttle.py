"""
A log line at most once per interval, decided before rclpy is asked.

rclpy's own ``throttle_duration_sec`` decides after it has identified the call site, and
that costs about 1 ms per call even when the line is suppressed (``inspect`` frames): a
flood of bad messages, each logged "throttled", would cost each node 1 ms per message.
:class:`Throttled` keeps the decision to a clock read, and says how many lines it held
back.
"""
from __future__ import annotations

import time
from typing import Callable, Union


class Throttled:
    """
    ``logger``'s lines of one severity through :meth:`__call__`, at most one per ``interval``.

    Each instance is one call site to rclpy with one severity (rclpy refuses a call site
    whose severity changes).
    """

    def __init__(self, logger, interval: float, severity: str = "warning"):
        if severity not in ("info", "warning", "error"):
            raise ValueError(f"severity must be 'info', 'warning' or 'error', got {severity!r}")
        self._logger, self._interval, self._severity = logger, float(interval), severity
        self._next = 0.0
        self.suppressed = 0  # lines held back since the last one logged

    def __call__(self, message: Union[str, Callable[[], str]]) -> None:
        """
        Log ``message`` unless a line was logged less than ``interval`` seconds ago.

        ``message`` may be a function that makes the text: it is called only when logged.
        """
        now = time.monotonic()
        if now < self._next:
            self.suppressed += 1
            return
        self._next = now + self._interval
        if callable(message):
            message = message()
        if self.suppressed:
            message += f" ({self.suppressed} more like it in the last {self._interval:g} s)"
            self.suppressed = 0
        if self._severity == "error":
            self._logger.error(message)
        elif self._severity == "info":
            self._logger.info(message)
        else:
            self._logger.warning(message)
