"""
Wheel-speed lag and encoder quantisation, plant effects of the one model.

Lag: ``T_m m' = u - m`` per wheel, integrated by :func:`step_model.lag_step` (held to an
independent ODE solver at 1e-9 m), its pull-back :func:`step_model.lag_vjp` to central
differences, and the compiled loop's gradient with lag to central differences of its own J.
Encoders: the law sees the odometry of wheel angles floored to whole counts; the gradient
is that of the loop whose odometry error is a fixed realisation, so it equals the gradient
of the noise plant with that very error. The simulator core in lockstep against the
compiled rollout for each effect; the ensemble's draws.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ddmr_lti_controller import kernel, model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.controller import ControllerCore
from ddmr_lti_controller.ensemble import EnsembleSpec, draw_members
from ddmr_lti_controller.reference import ScenarioReference
from ddmr_lti_controller.rollout import Plant, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.scenario_file import ScenarioError, parse_ensemble
from ddmr_sim.simulator import Simulator, encoder_phase, slip_factors
from helpers import SUITE, kanayama_circle, relative_gradient_error


@pytest.fixture(scope="module")
def circle():
    return kanayama_circle()


# ----------------------------------------------------------------------- the lag segment

def segment_draws(count, seed=1):
    """Random segments over the e-puck's speeds, the range the panel rule is made for."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(-3.0, 3.0), *rng.uniform(-0.13, 0.13, 2), *rng.uniform(-5.0, 5.0, 2),
               rng.uniform(sm.MIN_TIME_CONSTANT, 0.3), rng.uniform(0.0, 0.4))


def test_the_lag_segment_is_the_ode_solution_within_1e_9_m():
    worst = 0.0
    for theta, v0, vu, w0, wu, tm, dt in segment_draws(60):
        def rhs(t, s):
            decay = math.exp(-t / tm)
            v, w = vu + (v0 - vu) * decay, wu + (w0 - wu) * decay
            return [v * math.cos(s[2]), v * math.sin(s[2]), w]
        exact = solve_ivp(rhs, (0.0, dt), [0.1, -0.2, theta], method="DOP853", rtol=1e-13,
                          atol=1e-15).y[:, -1]
        x, y, th = sm.lag_step(0.1, -0.2, theta, v0, w0, vu, wu, tm, dt)
        worst = max(worst, math.hypot(x - exact[0], y - exact[1]), abs(th - exact[2]))
    assert worst < 1e-9, worst


def test_a_short_time_constant_tends_to_the_arc_and_a_settled_wheel_is_the_arc():
    x, y, th, *_ = sm.arc_step(0.0, 0.0, 0.3, 0.1, 2.0, 0.4)
    settled = sm.lag_step(0.0, 0.0, 0.3, 0.1, 2.0, 0.1, 2.0, 0.05, 0.4)
    np.testing.assert_allclose(settled, (x, y, th), rtol=0, atol=1e-15)
    fast = sm.lag_step(0.0, 0.0, 0.3, 0.0, 0.0, 0.1, 2.0, sm.MIN_TIME_CONSTANT, 0.4)
    assert math.hypot(fast[0] - x, fast[1] - y) < 0.1 * 0.005 * 1.01  # lags by ~ v T_m
    assert math.hypot(fast[0] - x, fast[1] - y) > 0.1 * 0.005 * 0.9


def test_the_lag_pull_back_is_the_central_differences():
    rng = np.random.default_rng(2)
    for theta, v0, vu, w0, wu, tm, dt in segment_draws(30, seed=3):
        lam = rng.standard_normal(3)
        a, *g = sm.lag_vjp(theta, v0, w0, vu, wu, tm, dt, *lam)
        p = np.array([theta, v0, w0, vu, wu])
        fd = np.empty(5)
        for i in range(5):
            d = np.zeros(5)
            d[i] = 1e-6
            fd[i] = (np.dot(lam, sm.lag_step(0.1, 0.2, *(p + d), tm, dt))
                     - np.dot(lam, sm.lag_step(0.1, 0.2, *(p - d), tm, dt))) / 2e-6
        fd[0] -= lam[2]  # lag_vjp gives the heading's part beyond the identity
        np.testing.assert_allclose([a, *g], fd, rtol=0, atol=2e-8)


def test_the_wheel_speed_and_angle_of_a_segment_are_closed_form():
    tm, dt, m0, u = 0.1, 0.3, 2.0, -1.0
    decay = sm.lag_decay(tm, dt)
    assert sm.lag_motor(m0, u, decay) == pytest.approx(u + (m0 - u) * math.exp(-3.0), rel=1e-15)
    angle = solve_ivp(lambda t, s: [u + (m0 - u) * math.exp(-t / tm)], (0.0, dt), [0.0],
                      rtol=1e-13, atol=1e-15).y[0, -1]
    assert sm.lag_angle(m0, u, tm, dt, decay) == pytest.approx(angle, abs=1e-12)


# ----------------------------------------------------------------------- the compiled loop

LAG_PLANTS = {
    "lag": dict(motor_time_constant=np.array([0.1])),
    "lag+latency": dict(motor_time_constant=np.array([0.1]), actuation_latency=np.array([0.15])),
    "lag+latency h": dict(motor_time_constant=np.array([0.05]), actuation_latency=np.array([0.4])),
    "lag+latency+slip+mismatch": dict(motor_time_constant=np.array([0.05]),
                                      actuation_latency=np.array([0.3]), slip=True,
                                      mismatch=True),
}


def plant_of(pb, spec):
    spec = dict(spec)
    if spec.pop("slip", False):
        spec["wheel_slip"] = slip_factors(5, pb.n_steps, 0.0, 0.15)[None]
    if spec.pop("mismatch", False):
        spec["wheel_to_twist"] = model.mismatched_wheel_to_twist(pb.robot, (1.03, 0.97),
                                                                 1.05)[None]
    return Plant(**spec)


@pytest.mark.parametrize("name", sorted(LAG_PLANTS))
def test_lag_gradient_matches_finite_differences(circle, name):
    _, pb, K = circle
    plant = plant_of(pb, LAG_PLANTS[name])
    assert relative_gradient_error(pb, K, plant) < 1e-6
    lagged = simulate(pb, K, plant=plant).states[0]
    without = simulate(pb, K, plant=Plant(**{**plant.__dict__,
                                             "motor_time_constant": None})).states[0]
    assert np.max(np.abs(lagged - without)) > 1e-3  # the lag matters


def test_zero_time_constant_is_no_lag_member_by_member(circle):
    _, pb, K = circle
    KK = np.repeat(K[None], 2, axis=0)
    both = simulate(pb, KK, plant=Plant(motor_time_constant=np.array([0.0, 0.1])))
    plain = simulate(pb, K)
    np.testing.assert_array_equal(both.states[0], plain.states[0])
    assert np.max(np.abs(both.states[1] - plain.states[0])) > 1e-3
    _, G0 = kernel.value_and_grad(pb, K)
    _, G1 = kernel.value_and_grad(pb, K, plant=Plant(motor_time_constant=np.zeros(1)))
    np.testing.assert_array_equal(G1, G0)


def test_a_time_constant_or_a_resolution_the_model_cannot_take_is_refused(circle):
    _, pb, K = circle
    with pytest.raises(ValueError, match="motor_time_constant must be 0"):
        simulate(pb, K, plant=Plant(motor_time_constant=np.array([0.001])))
    for bad in (np.inf, 1e10, 12.5, -1.0):  # inf would make a count of 0 rad
        with pytest.raises(ValueError, match="encoder_resolution must be a whole number"):
            simulate(pb, K, plant=Plant(encoder_resolution=np.array([bad])))


@pytest.mark.parametrize("extra", [{}, {"motor_time_constant": np.array([0.1]),
                                        "actuation_latency": np.array([0.1])}])
def test_the_encoders_gradient_is_that_of_their_odometry_error_held_fixed(circle, extra):
    _, pb, K = circle
    plant = Plant(encoder_resolution=np.array([1000.0]), encoder_phase=np.array([[0.3, 0.7]]),
                  **extra)
    ro = simulate(pb, K, plant=plant)
    error = ro.observed - ro.states[:, :-1]  # odometry minus the true pose
    assert 1e-4 < np.max(np.abs(error[..., :2])) < 1e-2  # a count is 0.13 mm of wheel
    held = Plant(measurement_noise=error, **extra)
    J, G = kernel.value_and_grad(pb, K, plant=plant)
    J_held, G_held = kernel.value_and_grad(pb, K, plant=held)
    assert J[0] == J_held[0]
    np.testing.assert_array_equal(G, G_held)


def test_the_odometry_turns_whole_counts(circle):
    _, pb, K = circle
    coarse = simulate(pb, K, plant=Plant(encoder_resolution=np.array([20.0])))
    # the first odometry is the start; afterwards it moves by whole counts of each wheel
    np.testing.assert_array_equal(coarse.observed[0, 0], pb.q0)
    d_theta = np.diff(coarse.observed[0, :, 2])
    r, base = pb.robot.wheel_radius, pb.robot.wheel_base
    counts_difference = d_theta / (r / base * 2.0 * math.pi / 20.0)  # n_R - n_L per period
    np.testing.assert_allclose(counts_difference, np.round(counts_difference), atol=1e-9)
    fine = simulate(pb, K, plant=Plant(encoder_resolution=np.array([10.0**6])))
    np.testing.assert_allclose(fine.observed[0], fine.states[0, :-1], rtol=0, atol=1e-5)


# --------------------------------------------------------------------- the simulator core

SIM_CASES = [
    dict(motor_time_constant=0.1),
    dict(motor_time_constant=0.05, actuation_latency=0.1, wheel_slip=(0.0, 0.15)),
    dict(encoder_resolution=1000),
    dict(encoder_resolution=1000, motor_time_constant=0.1, actuation_latency=0.2),
    dict(encoder_resolution=1000, wheel_slip=(0.0, 0.15), wheel_base_scale=1.05),
]


@pytest.mark.parametrize("case", SIM_CASES, ids=lambda c: "+".join(sorted(c)))
def test_the_simulator_in_lockstep_is_the_compiled_rollout(circle, case):
    sc, pb, K = circle
    core = ControllerCore(K, pb.features, pb.robot, reference=ScenarioReference.from_scenario(sc),
                          feedforward="twist", control_period=pb.h)
    core.first_stamp_ns = 0
    sim = Simulator(pb.robot, initial_pose=pb.q0, control_period=pb.h, seed=7, **case)
    states, seen = [sim.q.copy()], []
    for k in range(pb.n_steps):
        pose = sim.measured_pose()
        seen.append(pose)
        cmd = core.law(pose, round(k * pb.h * 1e9))
        sim.lockstep_step(cmd.v, cmd.omega)
        states.append(sim.q.copy())
    plant = Plant(
        motor_time_constant=np.array([case.get("motor_time_constant", 0.0)]),
        actuation_latency=np.array([case.get("actuation_latency", 0.0)]),
        wheel_slip=(slip_factors(7, pb.n_steps, *case["wheel_slip"])[None]
                    if "wheel_slip" in case else None),
        encoder_resolution=np.array([float(case.get("encoder_resolution", 0))]),
        encoder_phase=encoder_phase(7)[None],
        wheel_to_twist=(model.mismatched_wheel_to_twist(pb.robot, (1.0, 1.0), 1.05)[None]
                        if "wheel_base_scale" in case else None))
    offline = simulate(pb, K, plant=plant)
    assert np.max(np.abs(np.array(states) - offline.states[0])) < 1e-9
    assert np.max(np.abs(np.array(seen) - offline.observed[0])) < 1e-9
    plain = simulate(pb, K).states[0]
    assert np.max(np.abs(np.array(states) - plain)) > 1e-4  # the effect is there


def test_the_simulator_refuses_effects_it_cannot_model():
    robot = load_scenario(f"{SUITE}/circle.yaml").robot
    with pytest.raises(ValueError, match="motor_time_constant"):
        Simulator(robot, motor_time_constant=0.001)
    with pytest.raises(ValueError, match="encoder_resolution"):
        Simulator(robot, encoder_resolution=-5)


def test_in_real_time_the_lagged_wheels_reach_the_command():
    robot = load_scenario(f"{SUITE}/circle.yaml").robot
    sim = Simulator(robot, initial_pose=(0.0, 0.0, 0.0), rate=50.0, cmd_timeout=10.0,
                    motor_time_constant=0.05)
    sim.realtime_tick(0.0)
    assert sim.set_command(0.05, 0.0, 0.0)
    for i in range(1, 51):
        sim.realtime_tick(i * 0.02)
    u = 0.05 / robot.wheel_radius
    np.testing.assert_allclose(sim.wheel_speed, [u, u], rtol=1e-8)  # e^-20 after 1 s
    assert sim.q[0] == pytest.approx(0.05 * (1.0 - 0.05 * (1.0 - math.exp(-20.0))), rel=1e-9)


# --------------------------------------------------------------------------- the ensemble

def test_the_ensemble_draws_lag_and_encoders_last_and_member_0_has_neither(circle):
    _, pb, _ = circle
    base = EnsembleSpec(members=8, seed=3, actuation_latency=(0.1, 0.3), wheel_slip=(0.0, 0.1))
    more = EnsembleSpec(members=8, seed=3, actuation_latency=(0.1, 0.3), wheel_slip=(0.0, 0.1),
                        motor_time_constant=(0.05, 0.15), encoder_resolution=(500, 1000))
    a, b = draw_members(base, pb, 8), draw_members(more, pb, 8)
    np.testing.assert_array_equal(a.wheel_slip, b.wheel_slip)
    assert a.motor_time_constant is None and b.motor_time_constant[0] == 0.0
    assert np.all((b.motor_time_constant[1:] >= 0.05) & (b.motor_time_constant[1:] <= 0.15))
    assert b.encoder_resolution[0] == 0.0
    r = b.encoder_resolution[1:]
    assert np.all((r >= 500) & (r <= 1000) & (r == np.round(r)))
    assert np.all((b.encoder_phase >= 0.0) & (b.encoder_phase < 1.0))
    plant = b.plant(2)
    np.testing.assert_array_equal(plant.motor_time_constant[8:], b.motor_time_constant)
    np.testing.assert_array_equal(plant.encoder_phase[8:], b.encoder_phase)
    np.testing.assert_array_equal(b.subset(np.array([3])).encoder_resolution,
                                  b.encoder_resolution[[3]])


@pytest.mark.parametrize("block,where", [
    ({"motor_time_constant": [0.001, 0.1]}, "motor_time_constant"),
    ({"motor_time_constant": [0.2, 0.1]}, "motor_time_constant"),
    ({"encoder_resolution": [1000.5, 2000]}, "encoder_resolution"),
    ({"encoder_resolution": [2000, 1000]}, "encoder_resolution"),
])
def test_a_scenario_lag_or_encoder_range_it_cannot_draw_is_refused(block, where):
    with pytest.raises(ScenarioError, match=f"synthesis.ensemble.{where}"):
        parse_ensemble(block)


def test_the_encoders_odometry_errs_only_by_the_quantisation(circle):
    """Slip and a wrong geometry move the robot as they move its odometry: no drift."""
    _, pb, K = circle
    T = model.mismatched_wheel_to_twist(pb.robot, (1.04, 0.97), 1.08)[None]
    fine = simulate(pb, K, plant=Plant(encoder_resolution=np.array([10.0**7]),
                                       wheel_slip=slip_factors(3, pb.n_steps, 0.0, 0.15)[None],
                                       wheel_to_twist=T))
    np.testing.assert_allclose(fine.observed[0], fine.states[0, :-1], rtol=0, atol=1e-5)
