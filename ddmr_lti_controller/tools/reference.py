"""
``ddmr-reference``: publish a scenario's trajectory as a timed reference (nav_msgs/Path).

::

    ddmr-reference SCENARIO [--topic lti_controller/reference] [--start-in 2.0]
                   [--period 0.4] [--duration 60] [--frame odom] [--ros-args ...]

samples the scenario's trajectory every ``--period`` seconds over its ``duration`` (or
``--duration`` seconds)
(``t_k = k h``, ``k = 0..N``, with its headings), stamps sample ``k`` with the absolute
time ``now + start_in + t_k`` of this node's clock (``--ros-args -p use_sim_time:=true``
for a simulator's /clock) and publishes it once, latched (reliable, transient local, the
QoS of the controller's ``~/reference``), so that a controller started later receives it
too. It stays up until Ctrl-C or SIGTERM. This is what a planner would publish; a
controller with ``reference_topic: true`` tracks it from its first stamp on.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ..constants import EXIT_BAD_INPUT, NS_PER_S
from ..scenario import ScenarioError, load_scenario


#: Most samples published (the controller's default max_reference_poses is 100,000).
MAX_SAMPLES = 1_000_000


def sample_trajectory(scenario, period: float, duration: float | None = None):
    """
    Return ``(t, poses)``: the trajectory at ``t_k = k h`` over the scenario's duration.

    Parameters
    ----------
    scenario : Scenario
        Its ``trajectory`` and ``duration`` [s] are used.
    period : float
        Sample spacing ``h`` [s]; the last sample is at ``duration`` (``N = ceil(T / h)``
        samples after the first, the last one clipped to ``T``).
    duration : float or None
        ``T`` [s] (None: the scenario's).

    Returns
    -------
    t : ndarray (N+1,)
        Sample times [s] from 0.
    poses : ndarray (N+1, 3)
        ``[x_d, y_d, theta_d]`` ([m], [m], [rad], heading continuous).

    """
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"--period must be a positive number of seconds, got {period}")
    T = scenario.duration if duration is None else duration
    if not (np.isfinite(T) and T >= period):
        raise ValueError(f"--duration must be at least one period ({period} s), got {T}")
    n = int(np.ceil(T / period - 1e-9))
    if n > MAX_SAMPLES:
        raise ValueError(f"--duration {T} s at --period {period} s gives {n} samples; at most "
                         f"{MAX_SAMPLES} (a controller takes at most its max_reference_poses)")
    t = np.minimum(np.arange(n + 1) * period, T)
    if t.size > 2 and t[-1] - t[-2] < 1e-6:  # a last step of < 1 us would round to 0 ns
        t = np.delete(t, -2)
    return t, scenario.trajectory.pose(t)


def make_node(scenario, topic: str, start_in: float, period: float, frame: str,
              duration: float | None = None):
    """Create the node that publishes the reference once, latched, at its start."""
    import rclpy

    from ..ros import conversions as cv
    from ..ros.qos import latched_qos
    from nav_msgs.msg import Path

    node = rclpy.create_node("ddmr_reference")
    t, poses = sample_trajectory(scenario, period, duration)
    start_ns = node.get_clock().now().nanoseconds + round(start_in * NS_PER_S)
    stamps = [start_ns + round(float(tk) * NS_PER_S) for tk in t]
    publisher = node.create_publisher(Path, topic, latched_qos())
    publisher.publish(cv.reference_path(stamps, poses, frame))
    node.get_logger().info(
        f"published {len(stamps)} poses on {publisher.topic_name} (frame {frame!r}), "
        f"stamped {stamps[0] / NS_PER_S:.3f} s to {stamps[-1] / NS_PER_S:.3f} s; "
        "latched for late subscribers until Ctrl-C")
    return node


def main(argv=None) -> int:
    """Entry point of ``ddmr-reference``; returns the exit code."""
    from rclpy.utilities import remove_ros_args

    from ..ros.run import run_node

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="ddmr-reference", description=(
        "Publish a scenario's trajectory once as a latched nav_msgs/Path with absolute "
        "stamps (the controller's ~/reference), then stay up until Ctrl-C."))
    ap.add_argument("scenario", help="scenario YAML whose trajectory and duration are published")
    ap.add_argument("--topic", default="lti_controller/reference",
                    help="topic (default lti_controller/reference, relative to the namespace)")
    ap.add_argument("--start-in", type=float, default=2.0,
                    help="the first sample is stamped this many seconds from now (default 2)")
    ap.add_argument("--period", type=float, default=None,
                    help="sample spacing [s] (default: the scenario's control_period)")
    ap.add_argument("--duration", type=float, default=None,
                    help="seconds of the trajectory published (default: the scenario's duration)")
    ap.add_argument("--frame", default="odom", help="frame_id of the Path (default odom)")
    args = ap.parse_args(remove_ros_args(["ddmr-reference"] + argv)[1:])
    try:
        scenario = load_scenario(args.scenario)
        period = scenario.control_period if args.period is None else args.period
        sample_trajectory(scenario, period, args.duration)  # validates before ROS starts
        if not (np.isfinite(args.start_in) and args.start_in >= 0):
            raise ValueError(f"--start-in must be >= 0 seconds, got {args.start_in}")
    except (OSError, ScenarioError, ValueError) as exc:
        print(f"ddmr-reference: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return run_node("ddmr-reference", lambda: make_node(scenario, args.topic, args.start_in,
                                                        period, args.frame, args.duration),
                    args=["ddmr-reference"] + argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
