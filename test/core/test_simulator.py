"""The simulated plant without ROS: lockstep steps, real-time ticks, timeouts, noise."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ddmr_lti_controller import model
from ddmr_lti_controller import step_model as sm
from ddmr_sim.simulator import Simulator

ROBOT = model.RobotParams()
START = np.array([-1.5, 0.0, 0.0])
H = 0.4


def applied(v, w, mode="clip"):
    """Saturated wheel speeds [rad/s] of a twist: ``sat(T^-1 [v, w])`` of the model."""
    uR, uL = sm.twist_to_wheels(v, w, ROBOT.wheel_radius, ROBOT.wheel_base)
    return np.array(sm.saturate(uR, uL, ROBOT.max_wheel_speed, mode == "scale")[:2])


def step(q, u, dt):
    """Pose after ``dt`` [s] with the wheel speeds ``u`` held: the twist of (1), the exact arc."""
    v, w = sm.wheels_to_twist(u[0], u[1], ROBOT.wheel_radius, ROBOT.wheel_base)
    return np.array(sm.arc_step(q[0], q[1], q[2], v, w, dt)[:3])


def test_lockstep_steps_are_the_model_and_stamps_are_k_h():
    sim = Simulator(ROBOT, initial_pose=START, control_period=H)
    q = START.copy()
    for k, (v, w) in enumerate([(0.05, 0.0), (0.05, 0.5), (0.0, 2.0), (0.2, 1.0)], start=1):
        assert sim.answers_current_step(round((k - 1) * H * 1e9))
        assert not sim.answers_current_step(round((k - 2) * H * 1e9))  # an older odometry
        assert sim.lockstep_step(v, w)
        q = step(q, applied(v, w), H)
        np.testing.assert_allclose(sim.q, q, rtol=0, atol=1e-15)
        assert sim.stamp_ns == round(k * H * 1e9) and sim.sim_time == pytest.approx(k * H)
    assert np.max(np.abs(sim.u)) == ROBOT.max_wheel_speed  # (0.2, 1.0) saturates


def test_lockstep_non_finite_command_stops_the_wheels_for_that_step():
    sim = Simulator(ROBOT, initial_pose=START, control_period=H)
    assert sim.lockstep_step(0.05, 0.3)
    q = sim.q.copy()
    for v, w in [(float("nan"), 0.0), (0.01, float("inf")), (float("-inf"), float("nan"))]:
        assert not sim.lockstep_step(v, w)
        np.testing.assert_array_equal(sim.q, q)  # no old command kept: the robot stands
        np.testing.assert_array_equal(sim.u, 0.0)
    assert sim.steps == 4


class Clock:
    """A steady clock the test advances."""

    def __init__(self, t=1000.0):
        self.t = t


def test_realtime_tick_integrates_the_elapsed_time_within_the_cap():
    sim = Simulator(ROBOT, initial_pose=START, rate=50.0, max_time_step=0.1, cmd_timeout=100.0)
    clock = Clock()
    v, w = 0.05, 0.4
    assert sim.set_command(v, w, clock.t)
    expected = step(START, applied(v, w), 0.02)
    tick = sim.realtime_tick(clock.t)  # the first tick: one nominal period
    assert tick.dt == pytest.approx(0.02) and not tick.late
    for dt in (0.02, 0.037, 0.02, 0.09, 0.25, 0.02):  # on time, late, within the cap, beyond it
        clock.t += dt
        tick = sim.realtime_tick(clock.t)
        expected = step(expected, applied(v, w), min(dt, 0.1))
        assert tick.late == (dt > 0.04)
    # (tick durations are differences of clock readings near 1000 s: round-off ~1e-13 s)
    np.testing.assert_allclose(sim.q, expected, rtol=0, atol=1e-12)
    assert sim.late_ticks == 2 and sim.lost_time == pytest.approx(0.15, abs=1e-12)


def test_realtime_tick_with_stamps_integrates_their_difference_while_the_clocks_agree():
    """
    The stamps' difference is integrated while it agrees with the steady clock's to 1 ms.

    A stamp that jumps (a clock set back or forward) gets the steady difference instead,
    and the tick says by how much the clocks disagreed.
    """
    sim = Simulator(ROBOT, initial_pose=START, rate=50.0, max_time_step=0.1, cmd_timeout=100.0)
    v, w = 0.05, 0.4
    assert sim.set_command(v, w, 0.0)
    stamp, now = 1_700_000_000_000_000_000, 0.0  # [ns], [s]
    sim.realtime_tick(now, stamp)  # the first tick: one nominal period
    expected = step(START, applied(v, w), 0.02)
    # (stamp step [ns], steady step [s], integrated [s], jump reported [s] or None)
    for d_ns, d_s, integrated, jump in ((20_000_400, 0.02, 0.0200004, None),
                                        (19_999_100, 0.02, 0.0199991, None),
                                        (-5_000_000_000, 0.02, 0.02, -5.02),
                                        (3_600_000_000_000, 0.03, 0.03, 3599.97)):
        stamp, now = stamp + d_ns, now + d_s
        tick = sim.realtime_tick(now, stamp)
        assert tick.dt == pytest.approx(integrated, abs=1e-12)
        assert (tick.clock_jump is None) == (jump is None)
        if jump is not None:
            assert tick.clock_jump == pytest.approx(jump, abs=1e-9)
        expected = step(expected, applied(v, w), tick.dt)
    np.testing.assert_array_equal(sim.q, expected)
    assert sim.late_ticks == 0


def test_realtime_command_times_out_once_and_non_finite_keeps_the_previous():
    sim = Simulator(ROBOT, initial_pose=START, rate=50.0, cmd_timeout=0.2)
    t = 0.0
    assert sim.realtime_tick(t).u.tolist() == [0.0, 0.0]  # no command yet
    assert sim.set_command(0.05, 0.5, t)
    assert not sim.set_command(float("nan"), 0.0, t + 0.05)  # refused: the previous stays
    ticks = []
    for k in range(1, 20):
        ticks.append(sim.realtime_tick(t + 0.02 * k))
    moving = [tk for tk in ticks if np.any(tk.u != 0.0)]
    np.testing.assert_allclose(moving[0].u, applied(0.05, 0.5))
    assert len(moving) == 10  # up to 0.2 s after the command
    assert [tk.went_stale for tk in ticks].count(True) == 1 and sim.stale
    assert sim.set_command(0.05, 0.0, t + 0.5) and not sim.stale  # resumed


def test_noise_only_on_the_measured_pose_and_reset_reseeds():
    sim = Simulator(ROBOT, initial_pose=START, odom_noise=(0.01, 0.02), seed=7)
    first = [sim.measured_pose() for _ in range(3)]
    np.testing.assert_array_equal(sim.q, START)
    assert not np.allclose(first[0], START, atol=1e-9)
    assert np.all(np.abs(first[0] - START) < 0.2)
    sim.lockstep_step(0.05, 0.2)
    sim.reset()
    np.testing.assert_array_equal(sim.q, START)
    assert sim.steps == 0
    np.testing.assert_array_equal([sim.measured_pose() for _ in range(3)], first)
    quiet = Simulator(ROBOT, initial_pose=START)
    np.testing.assert_array_equal(quiet.measured_pose(), START)


def test_runtime_updates_by_name():
    sim = Simulator(ROBOT, initial_pose=START)
    sim.update(max_wheel_speed=5.0, saturation="scale", initial_pose=[0.3, -0.2, 1.0],
               odom_noise=[0.0, 0.0], cmd_timeout=1.0)
    assert sim.robot.max_wheel_speed == 5.0 and sim.saturation == "scale"
    np.testing.assert_array_equal(sim.q, START)  # the new initial pose applies at reset
    sim.reset()
    np.testing.assert_array_equal(sim.q, [0.3, -0.2, 1.0])
    sim.lockstep_step(0.2, 0.0)
    assert np.max(np.abs(sim.u)) == 5.0
    with pytest.raises(KeyError, match="rate"):
        sim.update(rate=10.0)


def test_steady_stamps_advance_with_the_steady_clock_and_reanchor_on_a_jump():
    """The odometry stamps of a real-time tick: steady differences, whatever the delay."""
    from ddmr_sim.realtime import SteadyStamps

    stamps = SteadyStamps(tolerance=0.05)
    t0_ns = 1_700_000_000_000_000_000
    assert stamps.stamp(10.0, t0_ns) == t0_ns
    # the node clock read 3 ms late (a thread switch between the two reads): ignored
    assert stamps.stamp(10.02, t0_ns + 23_000_000) == t0_ns + 20_000_000
    assert stamps.stamp(10.04, t0_ns + 40_000_000) == t0_ns + 40_000_000
    # the clock was set 2 s ahead: the stamps follow it from here, once re-anchored
    assert stamps.stamp(10.06, t0_ns + 2_060_000_000) == t0_ns + 2_060_000_000
    assert stamps.stamp(10.08, t0_ns + 2_081_000_000) == t0_ns + 2_080_000_000


def test_the_run_log_keeps_ticks_the_longest_command_gap_and_the_stops_after_a_command():
    from ddmr_sim.realtime import RunLog
    log = RunLog()
    log.tick(0, (0.0, 0.0, 0.0), (0.0, 0.0), late=False, went_stale=True)  # before any command
    for arrived in (10.0, 10.064, 10.3, 10.364):
        log.command(arrived)
    log.tick(64_000_000, (0.1, 0.2, 0.3), (1.0, -1.0), late=True, went_stale=True)
    doc = json.loads(log.to_json(node="/r/epuck_sim"))
    assert doc["node"] == "/r/epuck_sim" and doc["commands"] == 4
    assert doc["max_command_gap_s"] == pytest.approx(0.236)
    assert (doc["stale_stops"], doc["late_ticks"], doc["truncated"]) == (1, 1, False)
    assert doc["ticks"][0] == [0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # no stop yet
    assert doc["ticks"][1] == [64_000_000, 0.1, 0.2, 0.3, 1.0, -1.0, 1.0, 1.0, 1.0]
    log.tick(128_000_000, (0.1, 0.2, 0.3), (0.0, 0.0), late=False, went_stale=False)
    assert json.loads(log.to_json())["ticks"][2][6:] == [0.0, 0.0, 0.0]  # no new command
