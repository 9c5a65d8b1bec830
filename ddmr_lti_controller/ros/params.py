"""
The parameters of the three nodes, each declared once (:mod:`.param_table`).

The tables :data:`SIMULATOR`, :data:`CONTROLLER`, :data:`SYNTHESIS` and :data:`FLEET_HOST`
(the host node of a fleet process, :mod:`.fleet`): every parameter
with its default, description, read-only flag and rules; the robot's defaults and
ranges are :class:`model.RobotParams`'s and :data:`model.ROBOT_RANGES`. ``docs/nodes.md``
shows them, and ``test/ros/test_params.py`` compares it with this file
(``python -m ddmr_lti_controller.ros.params --write docs/nodes.md`` regenerates it).
"""
from __future__ import annotations

import argparse
import sys
from typing import Optional

from rclpy.parameter import Parameter

from ..controller import CONTROL_LAWS, DEFAULT_KANAYAMA_GAINS
from ..features import FEATURE_KINDS, POSE_COMPONENTS, check_observed
from ..feedforward import FEEDFORWARD_MODES
from ..model import ROBOT_RANGES, SATURATION_MODES, RobotParams
from ..scenario import METHODS
from ..step_model import MIN_TIME_CONSTANT
from .param_table import (MAX_ROBOTS, Param, ParamTable, frame_name, namespaces_problem,
                          node_names, path_value, with_tables)


def observed_components(value) -> Optional[str]:
    """``observed``: the rule of :func:`features.check_observed`."""
    try:
        check_observed(list(value))
    except ValueError as exc:
        return str(exc)  # starts with "observed": used as the whole reason
    return None


# ======================================================================================
# the tables
# ======================================================================================

_ROBOT = RobotParams()  # the defaults of every robot parameter


def _robot() -> list:
    return [
        Param("wheel_radius", _ROBOT.wheel_radius, "Wheel radius r [m].", True,
              range=ROBOT_RANGES["wheel_radius"]),
        Param("wheel_base", _ROBOT.wheel_base, "Distance l between the two wheels [m].", True,
              range=ROBOT_RANGES["wheel_base"]),
        Param("max_wheel_speed", _ROBOT.max_wheel_speed, "Wheel speed limit u_max [rad/s]: "
              "abs(u_R), abs(u_L) <= u_max; the robot's own limit, so a runtime change may only "
              "lower it.", range=ROBOT_RANGES["max_wheel_speed"], ceiling=True),
        Param("saturation", "clip", "Wheel saturation: 'clip' each wheel, or 'scale' both "
              "(keeps the curvature).", choices=SATURATION_MODES),
    ]


SIMULATOR = ParamTable("epuck_sim", _robot() + [
    Param("initial_pose", [-1.5, 0.0, 0.0], "Initial and reset pose [x m, y m, theta rad] in "
          "the odom frame (a runtime change takes effect at the next reset).", length=3,
          range=(-1e9, 1e9)),
    Param("rate", 50.0, "Real-time tick rate [Hz] (one odometry message per tick).", True,
          range=(0.1, 1000.0)),
    Param("max_time_step", 0.1, "Real time: longest time [s] integrated at one tick; each tick "
          "integrates the time between its odometry stamp and the previous one (the steady "
          "clock's when they disagree by over 1 ms), up to this (a later tick is reported).",
          True, range=(1e-3, 10.0)),
    Param("control_period", 0.4, "Step duration h [s] per received command in lockstep mode.",
          True, range=(1e-3, 100.0)),
    Param("lockstep", False, "If true, advance exactly one control_period per command "
          "(simulated time, published on /clock).", True),
    Param("odom_noise", [0.0, 0.0], "Std. dev. of Gaussian noise on the published pose "
          "[sigma_position m, sigma_heading rad]; the true state is noise-free.", length=2,
          range=(0.0, 1e3)),
    Param("seed", 0, "Seed of the odometry noise generator (re-applied on reset).", True,
          range=(0, 2**31 - 1)),
    Param("wheel_radius_scale", [1.0, 1.0], "Plant mismatch: the simulated right and left "
          "wheels have radii [s_R r, s_L r]; commands are still converted with the nominal r "
          "(as a motor driver does). 1: the nominal robot.", True, length=2, range=(0.1, 10.0)),
    Param("wheel_base_scale", 1.0, "Plant mismatch: the simulated wheel base is this times "
          "wheel_base (the Webots e-puck needs 1.095 for its odometry).", True,
          range=(0.1, 10.0)),
    Param("actuation_latency", 0.0, "Plant effect: a command acts this long [s] after it is "
          "received, the previous one until then (lockstep: from t_k + latency within the "
          "period); at most control_period. 0: none.", True, range=(0.0, 100.0)),
    Param("wheel_slip", [0.0, 0.0], "Plant effect: [low, high] in [0, 1); each step (lockstep) "
          "or tick (real time) each wheel turns at 1 - s times its command, s drawn uniformly "
          "in the range from a generator seeded with seed. [0, 0]: no slip.", True, length=2,
          range=(0.0, 0.999)),
    Param("motor_time_constant", 0.0, "Plant effect: time constant T_m [s] of a first-order "
          "lag of each wheel's speed behind its command (the robot starts at rest); 0 or at "
          f"least {MIN_TIME_CONSTANT}. 0: none.", True, range=(0.0, 10.0)),
    Param("encoder_resolution", 0, "Plant effect: counts per wheel revolution of the encoders "
          "the published odometry integrates (the wheels' rotation floored to whole counts, one "
          "exact arc per step or tick with the simulated geometry: no drift by geometry or "
          "slip; e-puck: 1000). 0: the odometry is the true pose.", True,
          range=(0, 10**6)),
    Param("odom_period_jitter", 0.0, "Real time, a driver double: each tick comes 1/rate plus "
          "a delay drawn uniformly in [-jitter, jitter] [s] after the previous one (at most "
          "half the period; seeded with seed). 0: a steady rate.", True, range=(0.0, 10.0)),
    Param("odom_delay", [0.0, 0.0], "Real time, a driver double: each odometry message is "
          "published a delay drawn uniformly in [low, high] [s] after its stamp (in order; "
          "seeded with seed), as a driver's odometry arrives late. [0, 0]: at once.", True,
          length=2, range=(0.0, 1.0)),
    Param("cmd_timeout", 0.5, "Real time: a command older than this [s] stops the wheels.",
          True, range=(1e-3, 3600.0)),
    Param("use_stamped", False, "Subscribe geometry_msgs/TwistStamped instead of Twist on "
          "cmd_vel.", True),
    Param("summary_file", "", "Real time: when the node stops, write the run's summary here "
          "(JSON, atomically): each tick's stamp, true pose and wheel speeds, the commands "
          "received, the longest gap between two, and the stops by cmd_timeout (ddmr-fleet "
          "reads it). Empty: none.", True, check=path_value),
    Param("cmd_queue_depth", 1, "Depth (history KEEP_LAST, reliable) of the cmd_vel "
          "subscription, as the robot's driver has it (e-puck2 driver: 1; diff_drive_controller: "
          "10). In real time only the newest command counts at each tick whatever the depth; "
          "lockstep takes every command and uses at least 10.", True, range=(1, 1000)),
    Param("odom_frame", "odom", "header.frame_id of the published odometry.", check=frame_name),
    Param("base_frame", "base_link", "child_frame_id of the published odometry.",
          check=frame_name),
])


def simulator_rule(node, param) -> str | None:
    """
    Judge what no single range can: latency <= control_period, slip low <= high, T_m 0 or >= min.

    None leaves the parameter to the table's rules (a reason refuses it).
    """
    if param.name not in ("actuation_latency", "wheel_slip", "motor_time_constant",
                          "odom_delay", "odom_period_jitter"):
        return None
    if SIMULATOR[param.name].problem(param.value) is not None:
        return None  # the table's own rule says why
    if param.name == "motor_time_constant" and 0.0 < param.value < MIN_TIME_CONSTANT:
        return (f"motor_time_constant must be 0 (no lag) or at least {MIN_TIME_CONSTANT} s, "
                f"got {param.value}")
    if param.name == "wheel_slip" and param.value[0] > param.value[1]:
        return f"wheel_slip must be [low, high] with low <= high, got {list(param.value)}"
    if param.name == "odom_delay" and param.value[0] > param.value[1]:
        return f"odom_delay must be [low, high] with low <= high, got {list(param.value)}"
    if param.name == "odom_period_jitter" and node.has_parameter("rate"):
        half = 0.5 / node.get_parameter("rate").value
        if param.value > half:
            return (f"odom_period_jitter must be at most half the tick period ({half:g} s at "
                    f"rate {node.get_parameter('rate').value} Hz), got {param.value}")
    if param.name == "actuation_latency" and node.has_parameter("control_period"):
        h = node.get_parameter("control_period").value
        if param.value > h:
            return (f"actuation_latency must be at most control_period ({h} s): the command "
                    f"of t_k acts before t_k+1, got {param.value}")
    return None


CONTROLLER = ParamTable("lti_controller", _robot() + [
    Param("gains_file", "", "Gains file (written by ddmr-synthesize or gain_synthesis; "
          "package://<pkg>/<path> and ~/ are resolved). At start its gain_matrix, features, "
          "observed, feedforward, saturation, control_period and latency_compensation override "
          "these parameters; its wheel_radius, wheel_base and max_wheel_speed are the robot K "
          "was synthesised for: given other values, the controller refuses to start and names "
          "both; ~/reload_gains "
          "re-reads it. Without gains_file, gain_matrix must be given. Fixed at start; a "
          "symbolic link to a file outside its folder is refused.", True, check=path_value),
    Param("features", "pose", "Feature map phi: 'pose' (phi = C q), 'pose_affine' "
          "(phi = [C q, 1]), 'tracking_error' ([e_x, e_y, e_theta] in the robot frame), "
          "'tracking_error_kanayama' (with v_r e_y, v_r sin e_theta, v_r (cos e_theta - 1)) or "
          "'tracking_error_scheduled' (the error weighted by hat functions of v_r on -0.16 to "
          "0.16 m/s every 0.01 m/s: a gain table K(v_r), e.g. WPILib's LTV law); the tracking "
          "maps need a reference (scenario_file or reference_topic).", True,
          choices=FEATURE_KINDS),
    Param("feedforward", "auto", "Feed-forward u_ff of u = sat(u_ff + K phi): 'none', 'twist' "
          "(the reference's twist), 'arc' (the exact arc to the next reference pose) or 'auto' "
          "(the features' default: arc for the tracking maps, none for the pose maps).", True,
          choices=("auto",) + FEEDFORWARD_MODES),
    Param("reference_topic", False, "Subscribe ~/reference (nav_msgs/Path, absolute stamps, "
          "frame odom_frame; reliable, transient local): a new Path replaces the reference at "
          "once; before its first stamp the robot holds still, after its last it stabilises at "
          "the last pose.", True),
    Param("observed", list(POSE_COMPONENTS), "Observed pose components.", True,
          check=observed_components, constraint="non-empty subset of x, y, theta"),
    Param("gain_matrix", Parameter.Type.DOUBLE_ARRAY, "Gain K, row-major, 2 x features.dim "
          "values (columns: the observed components in the order x, y, theta, then 1 for "
          "pose_affine). Without it and without gains_file the node does not start. Runtime "
          "changes are validated; a rejected value keeps the old K.",
          constraint="2 * features.dim finite numbers"),
    Param("control_period", 0.4, "Control period h [s] (the period K was synthesized for; "
          "timer trigger period).", True, range=(1e-3, 100.0)),
    Param("predict_odometry", True, "Run the law at the pose predicted from the odometry to "
          "the instant of the command, by the exact arcs of the commands issued since its stamp, "
          "against the reference at that instant (a driver's odometry arrives late and with "
          "jitter; trigger timer uses the latest one). Odometry older than odom_timeout, or "
          "stamped ahead of the node's clock, is used as it is (a lockstep simulator's clock).",
          True),
    Param("latency_compensation", 0.0, "Actuation latency tau_c [s] the law compensates: it is "
          "evaluated at the pose predicted tau_c ahead by the exact arc of the command in force, "
          "against the reference tau_c ahead; at most control_period. A gains file sets it to "
          "the value K was synthesized with. 0: none.", True, range=(0.0, 100.0)),
    Param("use_stamped", False, "Publish geometry_msgs/TwistStamped on cmd_vel instead of "
          "Twist (as the Jazzy diff_drive_controller expects; the e-puck2 driver takes Twist). "
          "A cmd_vel subscriber of the other type is named in a warning, once.", True),
    Param("trigger", "odom", "'odom': answer every odometry message with exactly one command "
          "(lockstep); 'timer': a command every control_period from the latest odometry (real "
          "time).", True, choices=("odom", "timer")),
    Param("cmd_keepalive_period", 0.1, "trigger timer: re-publish the command in force every "
          "this many seconds between two control updates, so that a receiver's command timeout "
          "(epuck_sim cmd_timeout, diff_drive_controller cmd_vel_timeout) does not stop the "
          "robot while the controller runs. Only below control_period: at or above it every "
          "control update re-publishes the command, every control_period, and no keep-alive "
          "runs (the start log says which); trigger odom never re-publishes; 0 disables.",
          True, range=(0.0, 100.0)),
    Param("controller_mode", "lti", "Control law: 'lti' (u = sat(u_ff + K phi)) or 'kanayama' "
          "(baseline; needs scenario_file or reference_topic).", True, choices=CONTROL_LAWS),
    Param("kanayama_gains", list(DEFAULT_KANAYAMA_GAINS), "Kanayama law gains [k_x 1/s, "
          "k_y 1/m^2, k_theta 1/m].", length=3, range=(0.0, 1e9)),
    Param("scenario_file", "", "Optional scenario YAML: its trajectory is the reference of the "
          "tracking-error features, the feed-forward and the kanayama mode, timed from the "
          "first accepted odometry (t = 0 there, again after a restart); enables "
          "~/desired_path, ~/driven_path and ~/tracking_error. With reference_topic too, the "
          "first Path replaces it.", True,
          check=path_value),
    Param("odom_timeout", 0.5, "Without valid odometry for this long [s] a zero command is "
          "published once and the controller holds until odometry returns.", True,
          range=(1e-3, 3600.0)),
    Param("max_pose_jump", 0.5, "Largest accepted position change [m] between consecutive "
          "odometry messages; larger jumps are ignored (zero command).", True,
          range=(1e-6, 1e6)),
    Param("speed_margin", 1.5, "Odometry whose position moved faster than speed_margin x "
          "wheel_radius x max_wheel_speed (the values at start), plus max_position_noise, since "
          "the last accepted message or within the last second is ignored (zero command); 0 "
          "turns this guard off.", True, range=(0.0, 100.0),
          constraint="0 (off) or >= 1", check=lambda v: None if v == 0.0 or v >= 1.0 else
          f"must be 0 (off) or >= 1, got {v!r}"),
    Param("max_position_noise", 0.05, "Position noise [m] of the odometry that the speed guard "
          "allows on top of the speed (raise it above 7 sigma for a noisy pose source).", True,
          range=(0.0, 10.0)),
    Param("max_tracking_error", 0.0, "Divergence guard [m]: a robot farther than this from "
          "its reference (position) is stopped, with an error in the log, until a new "
          "reference (a ~/reference Path) arrives; a K that diverges then stops its robot "
          "instead of driving it away. A controller that follows its scenario only "
          "(reference_topic false) stays stopped until it restarts. 0: off.", True,
          range=(0.0, 1e6)),
    Param("max_stamp_lead", 1.0, "Odometry stamped more than max_stamp_lead + control_period "
          "[s] ahead of the node's clock is ignored (zero command), so that one forged stamp "
          "cannot become the time base of the reference.", True, range=(0.0, 3600.0)),
    Param("max_reference_poses", 100_000, "Most poses of a ~/reference Path; a larger Path is "
          "refused by its size, before it is deserialised.", True, range=(2, 10_000_000)),
    Param("odom_queue_depth", 10, "Depth of the odometry subscription and command publisher "
          "queues (reliable, keep last): how many messages a stall of the controller may leave "
          "waiting without a loss. Raise it for high-rate odometry (500 Hz: 10 messages are "
          "20 ms); every queued message is answered, so a deep queue also replays old poses "
          "after a stall.", True, range=(1, 10000)),
    Param("odom_frame", "odom", "frame_id of the published paths.", check=frame_name),
    Param("base_frame", "base_link", "frame_id of a TwistStamped command.", check=frame_name),
])

SYNTHESIS = ParamTable("gain_synthesis", [
    Param("scenario_file", "", "Scenario YAML to synthesize K for (read at every request; "
          "package://<pkg>/<path> and ~/ are resolved). Fixed at start; a symbolic link to a "
          "file outside its folder is refused.", True, check=path_value),
    Param("gains_file", "", "Gains file to write (atomically) and that the controllers reload "
          "(package://<pkg>/<path> and ~/ are resolved). Fixed at start; a symbolic link to a "
          "file outside its folder is refused (never written through).", True,
          check=path_value),
    Param("method", "lbfgs", "Synthesis method.", choices=METHODS),
    Param("n_starts", 0, "Starting gains of lbfgs (0: the scenario's synthesis.n_starts, "
          "whose default is 1024 on the nominal robot, max(16, 1024 // members) over an "
          "ensemble).", range=(0, 4096)),
    Param("controller_nodes", ["lti_controller"], "Controllers whose ~/reload_gains is called "
          "after a successful synthesis (relative names resolve in this node's namespace).",
          check=node_names, constraint="non-empty list of node names"),
    Param("reload_timeout", 10.0, "Longest wait [s] for each controller's reload_gains "
          "answer (the request is re-sent every 1 s meanwhile).",
          range=(1e-3, 600.0)),
])

#: The host node of ``epuck_sim_fleet`` and ``lti_controller_fleet`` (:mod:`.fleet`).
FLEET_HOST = ParamTable("fleet_host", [
    Param("robots", Parameter.Type.STRING_ARRAY, "Absolute namespaces of the robots this "
          "process hosts, one node each (e.g. ['/robot_0', '/robot_1']); each robot's "
          "parameters come from the --params-file blocks of its node's full name.", True,
          check=namespaces_problem, constraint=f"1 to {MAX_ROBOTS} distinct absolute namespaces"),
])

TABLES = (SIMULATOR, CONTROLLER, SYNTHESIS, FLEET_HOST)


def readme_with_tables(text: str) -> str:
    """``text`` (``docs/nodes.md``) with every node's table between its markers regenerated."""
    return with_tables(text, TABLES)


def main(argv=None) -> int:
    """``python -m ddmr_lti_controller.ros.params [--write FILE | --check FILE]``."""
    ap = argparse.ArgumentParser(description="Print or update the parameter tables of a "
                                             "Markdown file (docs/nodes.md).")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="FILE", help="regenerate the tables in this file")
    group.add_argument("--check", metavar="FILE", help="exit 1 if its tables are out of date")
    args = ap.parse_args(argv)
    if args.write or args.check:
        path = args.write or args.check
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        new = readme_with_tables(text)
        if args.check:
            return 0 if new == text else 1
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(new)
        return 0
    for table in TABLES:
        print(f"#### `{table.node}`\n\n{table.markdown()}\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
