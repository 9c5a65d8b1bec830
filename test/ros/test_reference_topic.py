"""
The timed reference topic ``~/reference`` (nav_msgs/Path, absolute stamps) over DDS.

* a Path published to a running controller (``use_sim_time``, lockstep simulator): the
  simulated robot tracks it exactly as the offline rollout of the same samples predicts;
* semantics: before the first stamp the robot holds still; a new Path replaces the old at
  once; a Path with fewer than 2 poses, stamps that do not increase, a NaN, another frame,
  or one that ends in the past is refused and the old reference stays;
* a controller whose law needs a reference and has no source of one does not start;
* ``ddmr-reference`` as its own process publishes a scenario's trajectory that a controller
  started in another process receives (latched) with the samples and spacing asked for.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from nav_msgs.msg import Odometry, Path  # noqa: E402
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from ddmr_lti_controller import kanayama as kan  # noqa: E402
from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains, load_gains, write_gains  # noqa: E402
from ddmr_lti_controller.reference import ReferenceError, TimedReference  # noqa: E402
from ddmr_lti_controller.ros import conversions as cv  # noqa: E402
from ddmr_lti_controller.ros.qos import latched_qos, reliable_qos  # noqa: E402
from ddmr_lti_controller.rollout import Problem, metrics  # noqa: E402
from ddmr_lti_controller.scenario import load_scenario, loads_scenario  # noqa: E402
from ddmr_lti_controller.synthesis import run_synthesis  # noqa: E402
from ddmr_sim.sim_node import EpuckSimNode  # noqa: E402
from helpers import REPO  # noqa: E402
import numpy_oracle as oracle  # noqa: E402
from ros_helpers import (BIN, ROBOT, START_WAIT, WAIT, NodeProcess, odom_msg,  # noqa: E402
                         ros_env, spin_until)

H = 0.4  # [s]
#: A sampled S-curve (t [s], x [m], y [m]); headings from the segments.
T = np.arange(0.0, 24.01, 2.0)
X = -1.0 + 0.04 * T
Y = 0.15 * np.sin(0.25 * T)


def samples_scenario(features: str = "tracking_error_kanayama", duration: float = 24.0):
    """Build the offline twin of the Path: the same samples, the same interpolation."""
    text = f"""
trajectory: {{type: samples, t: {T.tolist()}, x: {X.tolist()}, y: {Y.tolist()}}}
initial_pose: [-1.1, -0.1, 0.3]
duration: {duration}
control_period: {H}
weights: {{P: [2, 2, 80], Q: [40, 40, 60]}}
feedback: {{features: "{features}"}}
synthesis: {{n_starts: 4, max_iterations: 40, ensemble: none}}
"""
    return loads_scenario(text)


def path_of(scenario, t0_ns: int = 0, frame: str = "odom") -> Path:
    """Return the scenario's samples as a Path with absolute stamps from ``t0_ns``."""
    poses = scenario.trajectory.pose(np.asarray(scenario.trajectory.t))  # vertex headings
    return cv.reference_path([t0_ns + cv.seconds_to_ns(t) for t in scenario.trajectory.t],
                             poses, frame)


class ReferenceHarness:
    """Controller (reference_topic) + probe; the simulator is added by the test."""

    def __init__(self, ctx, gains_path: str, namespace: str, sim_time: bool):
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=ctx)
        self.nodes = []
        self.ctx, self.namespace = ctx, namespace
        self._overrides = [
            Parameter("gains_file", value=gains_path), Parameter("reference_topic", value=True),
            Parameter("trigger", value="odom"), Parameter("use_stamped", value=True),
            Parameter("use_sim_time", value=sim_time), Parameter("odom_timeout", value=5.0)]
        self.controller = self.add(self._new_controller())
        self.probe = self.add(rclpy.create_node("reference_probe", namespace=namespace,
                                                context=ctx))
        self.path_pub = self.probe.create_publisher(Path, "lti_controller/reference",
                                                    latched_qos())
        self.odom: dict = {}
        self.probe.create_subscription(Odometry, "odom", self._on_odom, reliable_qos(200))

    def _on_odom(self, msg):
        self.odom.setdefault(cv.stamp_to_ns(msg.header.stamp), cv.odometry_pose(msg))

    def _new_controller(self):
        from ddmr_lti_controller.ros.controller_node import LtiControllerNode

        return LtiControllerNode(context=self.ctx, namespace=self.namespace,
                                 parameter_overrides=self._overrides)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def restart_controller(self):
        """Destroy the controller and start a fresh one in its place (a restart)."""
        old = self.controller
        self.nodes.remove(old)
        self.executor.remove_node(old)
        old.destroy_node()
        self.controller = self.add(self._new_controller())
        return self.controller

    def publish(self, path: Path) -> None:
        """Publish a Path and wait until the controller has taken or refused it."""
        core = self.controller.core
        before, n_logged = core.reference, self.controller.references_received
        self.path_pub.publish(path)
        assert spin_until(self.executor,
                          lambda: self.controller.references_received > n_logged, WAIT)
        return core.reference is not before

    def close(self):
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


def kanayama_gains_file(folder, feedforward: str) -> str:
    """Write Kanayama's law (textbook gains) as a K of tracking_error_kanayama."""
    path = str(folder / "gains.yaml")
    K = kan.kanayama_gain_matrix([1.4, 450.0, 29.7], ROBOT)
    write_gains(path, Gains(K, Features("tracking_error_kanayama"), "clip", ROBOT, H,
                            feedforward))
    return path


@pytest.fixture
def kanayama_gains(tmp_path):
    """Synthesise a K of tracking_error_kanayama (arc feed-forward) for the S-curve."""
    path = str(tmp_path / "gains.yaml")
    run_synthesis(samples_scenario(), path, "lbfgs")
    return path


def test_path_over_dds_is_tracked_as_the_offline_prediction(ros_context, kanayama_gains):
    """
    Track a Path received over DDS as the offline prediction does.

    use_sim_time: the controller's clock is the lockstep simulator's /clock; the Path is
    stamped in that time from 0, the simulator starts when the controller holds it.
    """
    scenario = samples_scenario()
    gains = load_gains(kanayama_gains)
    h = ReferenceHarness(ros_context, kanayama_gains, "/reference_track", sim_time=True)
    try:
        assert spin_until(h.executor, lambda: h.path_pub.get_subscription_count() > 0, WAIT)
        assert h.publish(path_of(scenario))
        sim = h.add(EpuckSimNode(context=ros_context, namespace=h.namespace, parameter_overrides=[
            Parameter("lockstep", value=True), Parameter("use_stamped", value=True),
            Parameter("control_period", value=H),
            Parameter("initial_pose", value=[float(v) for v in scenario.initial_pose])]))
        N = scenario.n_steps
        stamps = [cv.seconds_to_ns(k * H) for k in range(N + 1)]
        assert spin_until(h.executor, lambda: all(s in h.odom for s in stamps), 12 * WAIT), \
            f"lockstep reached step {sim.steps} of {N}"
    finally:
        h.close()
    offline = metrics(Problem.from_scenario(gains.apply_to(scenario)), gains.K)["states"]
    driven = np.array([h.odom[s] for s in stamps])
    np.testing.assert_allclose(driven[:, :2], offline[:, :2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(oracle.wrap_angle(driven[:, 2] - offline[:, 2]), 0.0, atol=1e-6)
    assert np.linalg.norm(driven[-1, :2] - offline[0, :2]) > 0.5  # it went somewhere


def test_reference_semantics_hold_replace_refuse(ros_context, tmp_path):
    """Wall clock (no sim time): Paths stamped relative to now."""
    path = kanayama_gains_file(tmp_path, "twist")
    h = ReferenceHarness(ros_context, path, "/reference_rules", sim_time=False)
    scenario = samples_scenario()
    try:
        ctrl = h.controller
        assert spin_until(h.executor, lambda: h.path_pub.get_subscription_count() > 0, WAIT)
        now = ctrl.get_clock().now().nanoseconds
        # no reference yet: zero command ("no reference yet")
        cmd = ctrl.core.command(cv.odometry_values(odom_msg(-1.0, 0.0, 0.0)), now)
        assert not cmd.valid and np.all(cmd.u == 0.0) and "no reference" in cmd.reason
        # a Path that starts in 5 s: held still until then, tracked from then on
        assert h.publish(path_of(scenario, t0_ns=now + 5_000_000_000))
        first = ctrl.core.reference
        assert isinstance(first, TimedReference)
        cmd = ctrl.core.law(np.array([-1.0, 0.0, 0.0]), now)
        assert not cmd.valid and "starts in" in cmd.reason and np.all(cmd.u == 0.0)
        cmd = ctrl.core.law(np.array([-1.0, 0.0, 0.0]), now + 6_000_000_000)
        assert cmd.valid and np.any(cmd.u != 0.0)
        # refused: the previous reference stays
        bad = {
            "frame": path_of(scenario, now, frame="map"),
            "one pose": path_of(scenario, now),
            "not increasing": path_of(scenario, now),
            "nan": path_of(scenario, now),
            "in the past": path_of(scenario, now - 10**12),
        }
        bad["one pose"].poses = bad["one pose"].poses[:1]
        bad["not increasing"].poses[3].header.stamp = bad["not increasing"].poses[2].header.stamp
        bad["nan"].poses[4].pose.position.y = float("nan")
        for label, msg in bad.items():
            assert not h.publish(msg), label
            assert ctrl.core.reference is first, label
        # a good one replaces it at once
        assert h.publish(path_of(scenario, t0_ns=now))
        assert ctrl.core.reference is not first and ctrl.core.reference.start_ns == now
    finally:
        h.close()


def test_controller_needing_a_reference_without_a_source_does_not_start(ros_context, tmp_path):
    path = str(tmp_path / "gains.yaml")
    write_gains(path, Gains(np.zeros((2, 3)), Features("tracking_error"), "clip", ROBOT, H, "arc"))
    from ddmr_lti_controller.ros.controller_node import LtiControllerNode

    with pytest.raises(InvalidParameterValueException) as info:
        LtiControllerNode(context=ros_context, parameter_overrides=[
            Parameter("gains_file", value=path)])
    text = str(info.value)
    assert "features" in text and "needs a reference" in text and "reference_topic" in text


def test_reference_tool_process_publishes_a_latched_scenario_path(ros_context, tmp_path):
    """The Path of ``ddmr-reference`` reaches a controller that subscribes after it is sent."""
    exe = os.path.join(BIN, "ddmr-reference")
    if not os.access(exe, os.X_OK):
        pytest.skip("ddmr-reference is not installed next to this interpreter")
    scenario_file = os.path.join(REPO, "config", "scenarios", "epuck_circle.yaml")
    scenario = load_scenario(scenario_file)
    gains = kanayama_gains_file(tmp_path, "arc")
    tool = NodeProcess([exe, scenario_file, "--start-in", "3", "--period", "0.8",
                        "--ros-args", "-r", "__ns:=/reference_tool"],
                       ros_env(tmp_path), tmp_path / "ddmr_reference.log")
    h = None
    try:
        tool.wait_for("latched for late subscribers")  # published before the controller exists
        h = ReferenceHarness(ros_context, gains, "/reference_tool", sim_time=False)
        assert spin_until(h.executor, lambda: h.controller.references_received > 0, START_WAIT), \
            tool.output()[-3000:]
        ref = h.controller.core.reference
        assert isinstance(ref, TimedReference)
        t = np.asarray(ref.samples.t)
        np.testing.assert_allclose(t, 0.8 * np.arange(76), rtol=0, atol=1e-9)  # 60 s / 0.8 s
        expected = scenario.trajectory.pose(t)
        np.testing.assert_allclose(np.column_stack([ref.samples.x, ref.samples.y]),
                                   expected[:, :2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(oracle.wrap_angle(np.asarray(ref.samples.theta)
                                                     - expected[:, 2]), 0.0, atol=1e-9)
    finally:
        if h is not None:
            h.close()
        code = tool.stop()
    assert code == 0, tool.output()[-3000:]
    assert "Traceback" not in tool.output()


def test_path_orientations_are_normalised_and_non_finite_ones_refused():
    """A Path's quaternions follow the odometry rule: normalised, refused if not finite."""
    scenario = samples_scenario()
    msg = path_of(scenario, t0_ns=10**9)
    o = msg.poses[2].pose.orientation
    o.x, o.y, o.z, o.w = 0.0, 0.0, 0.5, 0.5  # 90 degrees, not unit
    ref = cv.path_reference(msg, "odom")
    assert ref.samples.pose(np.array([ref.samples.t[2]]))[0, 2] % (2 * np.pi) == \
        pytest.approx(np.pi / 2, abs=1e-12)
    for value, match in ((float("inf"), "non-finite orientation"),
                         (float("nan"), "non-finite orientation"), (0.0, "zero-norm")):
        bad = path_of(scenario, t0_ns=10**9)
        o = bad.poses[3].pose.orientation
        o.x, o.y, o.z, o.w = 0.0, 0.0, value, value if value == 0.0 else 1.0
        with pytest.raises(ReferenceError, match=match):
            cv.path_reference(bad, "odom")
    bad = path_of(scenario, t0_ns=10**9)
    bad.poses[1].pose.position.x = float("inf")
    with pytest.raises(ReferenceError, match="non-finite position"):
        cv.path_reference(bad, "odom")


def test_restarted_controller_tracks_the_latched_path_at_the_same_times(ros_context, tmp_path):
    """The same latched Path gives a restarted controller the same law at the same stamps."""
    path = kanayama_gains_file(tmp_path, "arc")
    h = ReferenceHarness(ros_context, path, "/reference_restart", sim_time=False)
    scenario = samples_scenario()
    try:
        assert spin_until(h.executor, lambda: h.path_pub.get_subscription_count() > 0, WAIT)
        now = h.controller.get_clock().now().nanoseconds
        assert h.publish(path_of(scenario, t0_ns=now - 5_000_000_000))  # 5 s in progress
        pose, later = np.array([-0.8, 0.1, 0.2]), now + 3_000_000_000
        before = h.controller.core.law(pose, later)
        assert before.valid
        ctrl = h.restart_controller()
        assert spin_until(h.executor, lambda: ctrl.references_received > 0, WAIT)
        assert isinstance(ctrl.core.reference, TimedReference)
        assert ctrl.core.reference.start_ns == now - 5_000_000_000
        after = ctrl.core.law(pose, later)
        np.testing.assert_array_equal(after.u, before.u)
        assert after.t == before.t == pytest.approx(8.0)
        # once the latched Path has ended, a restarted controller refuses it and holds still
        h.path_pub.publish(path_of(scenario, t0_ns=now - 100_000_000_000))
        assert spin_until(h.executor, lambda: ctrl.references_received > 1, WAIT)
        ctrl = h.restart_controller()
        assert spin_until(h.executor, lambda: ctrl.references_received > 0, WAIT)
        assert ctrl.core.reference is None
        cmd = ctrl.core.command(cv.odometry_values(odom_msg(-1.0, 0.0, 0.0)), now)
        assert cmd.waiting and np.all(cmd.u == 0.0)
    finally:
        h.close()


def test_tracking_output_follows_the_path_in_force(ros_context, tmp_path):
    """~/desired_path is the Path in force (sent again on replacement), ~/tracking_error to it."""
    from std_msgs.msg import Float64

    path = kanayama_gains_file(tmp_path, "arc")
    h = ReferenceHarness(ros_context, path, "/reference_output", sim_time=False)
    scenario = samples_scenario()
    desired, errors = [], []
    h.probe.create_subscription(Path, "lti_controller/desired_path", desired.append,
                                latched_qos())
    h.probe.create_subscription(Float64, "lti_controller/tracking_error",
                                lambda m: errors.append(m.data), reliable_qos())
    odom_pub = h.probe.create_publisher(Odometry, "odom", reliable_qos())
    try:
        assert spin_until(h.executor, lambda: h.path_pub.get_subscription_count() > 0
                          and odom_pub.get_subscription_count() > 0, WAIT)
        now = h.controller.get_clock().now().nanoseconds
        for shift, n in ((0.0, 1), (0.3, 2)):
            msg = path_of(scenario, t0_ns=now - 1_000_000_000)
            for ps in msg.poses:
                ps.pose.position.y += shift
            assert h.publish(msg)
            odom_pub.publish(odom_msg(-1.0, 0.0, 0.0, t=now / 1e9))
            assert spin_until(h.executor, lambda: len(desired) >= n and len(errors) >= n, WAIT)
            assert len(desired[-1].poses) == len(msg.poses)
            assert desired[-1].poses[0].pose.position.y == pytest.approx(Y[0] + shift)
            row = h.controller.core.reference.pose(now, now)
            assert errors[-1] == pytest.approx(float(np.hypot(-1.0 - row[0], 0.0 - row[1])))
    finally:
        h.close()
