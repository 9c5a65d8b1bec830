"""The throttled log of the nodes' hot paths: decided before rclpy is asked."""
import time

from ddmr_lti_controller.ros.throttle import Throttled


class FakeLogger:
    def __init__(self):
        self.lines = []

    def warning(self, message):
        self.lines.append(("warning", message))

    def error(self, message):
        self.lines.append(("error", message))


def test_one_line_per_interval_and_the_count_of_the_rest():
    log = FakeLogger()
    warn = Throttled(log, 3600.0)
    made = []
    for k in range(1000):
        warn(lambda k=k: made.append(k) or f"line {k}")
    assert log.lines == [("warning", "line 0")] and made == [0]  # the rest never formatted
    assert warn.suppressed == 999
    warn._next = time.monotonic()  # the interval is over
    warn("again")
    assert log.lines[-1] == ("warning", "again (999 more like it in the last 3600 s)")
    assert warn.suppressed == 0
    error = Throttled(log, 0.0, "error")
    error("e1")
    error("e2")
    assert log.lines[-2:] == [("error", "e1"), ("error", "e2")]
