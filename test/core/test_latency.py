"""
Actuation latency, a plant effect of the one model (:class:`rollout.Plant`).

The command computed from the odometry at ``t_k`` acts from ``t_k + tau``, the previous
one before that: two exact arcs per period. The compiled loop against the NumPy oracle's
rollout and against finite differences of its own J; the simulator core in lockstep
against the compiled rollout; the ensemble's draws of ``tau``.
"""
from __future__ import annotations

import numpy as np
import pytest

import numpy_oracle
from ddmr_lti_controller import kernel
from ddmr_lti_controller.controller import ControllerCore
from ddmr_lti_controller.ensemble import EnsembleSpec, draw_members
from ddmr_lti_controller.reference import ScenarioReference
from ddmr_lti_controller.rollout import Plant, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.scenario_file import ScenarioError
from ddmr_sim.simulator import Simulator
from helpers import SUITE, central_differences, kanayama_circle

TAUS = np.array([0.0, 0.05, 0.2, 0.4])  # [s] on the suite's circle, h = 0.4 s


@pytest.fixture(scope="module")
def circle():
    return kanayama_circle()


def test_latency_rollout_is_two_arcs_per_period_as_the_oracle_computes(circle):
    _, pb, K = circle
    plant = Plant(actuation_latency=TAUS)
    ro = simulate(pb, np.repeat(K[None], TAUS.size, axis=0), plant=plant)
    states, inputs, _, _ = numpy_oracle.simulate(pb, np.repeat(K[None], TAUS.size, axis=0),
                                                 plant)
    np.testing.assert_allclose(ro.states, states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ro.inputs, inputs, rtol=0, atol=1e-10)
    J_oracle, _ = numpy_oracle.cost(pb, states)
    np.testing.assert_allclose(ro.J, J_oracle, rtol=1e-12)
    # no latency is the loop without it, and latency changes the run
    plain = simulate(pb, K)
    np.testing.assert_array_equal(ro.states[0], plain.states[0])
    assert np.all(np.diff(ro.J) != 0.0)
    assert np.max(np.abs(ro.states[3] - plain.states[0])) > 1e-3


@pytest.mark.parametrize("tau", [0.05, 0.2, 0.4])
def test_latency_gradient_matches_finite_differences(circle, tau):
    _, pb, K = circle
    plant = Plant(actuation_latency=np.array([tau]))
    J, G = kernel.value_and_grad(pb, K, plant=plant)
    fd = central_differences(pb, K, plant)
    assert np.max(np.abs(fd - G[0])) / np.max(np.abs(G[0])) < 1e-6


def test_zero_latency_gradient_is_the_plain_one(circle):
    _, pb, K = circle
    J0, G0 = kernel.value_and_grad(pb, K)
    J1, G1 = kernel.value_and_grad(pb, K, plant=Plant(actuation_latency=np.zeros(1)))
    assert J1[0] == J0[0]
    np.testing.assert_allclose(G1, G0, rtol=1e-13, atol=1e-13 * np.max(np.abs(G0)))


def test_latency_outside_the_period_is_refused(circle):
    _, pb, K = circle
    with pytest.raises(ValueError, match="actuation_latency must be in"):
        simulate(pb, K, plant=Plant(actuation_latency=np.array([pb.h * 1.01])))


@pytest.mark.parametrize("tau,slip", [(0.1, None), (0.4, None), (0.0, (0.0, 0.15)),
                                      (0.1, (0.0, 0.15))])
def test_the_simulator_in_lockstep_is_the_compiled_rollout(circle, tau, slip):
    """The controller core and the simulator core, one step each per period."""
    sc, pb, K = circle
    core = ControllerCore(K, pb.features, pb.robot, reference=ScenarioReference.from_scenario(sc),
                          feedforward="twist", control_period=pb.h)
    core.first_stamp_ns = 0  # t = 0 at the first step
    sim = Simulator(pb.robot, initial_pose=pb.q0, control_period=pb.h, actuation_latency=tau,
                    wheel_slip=slip or (0.0, 0.0), seed=7)
    states = [sim.q.copy()]
    for k in range(pb.n_steps):
        cmd = core.law(sim.q, round(k * pb.h * 1e9))
        sim.lockstep_step(cmd.v, cmd.omega)
        states.append(sim.q.copy())
    plant = Plant(actuation_latency=np.array([tau]),
                  wheel_slip=None if slip is None else slip_of(7, pb.n_steps, *slip)[None])
    offline = simulate(pb, K, plant=plant).states[0]
    assert np.max(np.abs(np.array(states) - offline)) < 1e-9


def test_the_simulator_refuses_a_latency_beyond_the_period():
    sc = load_scenario(f"{SUITE}/circle.yaml")
    with pytest.raises(ValueError, match="actuation_latency must be in"):
        Simulator(sc.robot, control_period=0.4, actuation_latency=0.5)


def test_in_real_time_a_command_acts_tau_after_it_arrives():
    sc = load_scenario(f"{SUITE}/circle.yaml")
    tau, period = 0.05, 0.02
    sim = Simulator(sc.robot, initial_pose=(0.0, 0.0, 0.0), control_period=0.4,
                    rate=1.0 / period, cmd_timeout=10.0, actuation_latency=tau)
    sim.realtime_tick(0.0)
    assert sim.set_command(0.05, 0.0, 0.0)
    now = 0.0
    while now < tau - 1e-12:  # before t + tau the robot has not moved
        now += period
        sim.realtime_tick(min(now, 0.04))
    assert sim.q[0] == 0.0
    sim.realtime_tick(0.06)  # from 0.05 s on it drives: 0.01 s of 0.05 m/s by t = 0.06 s
    assert sim.q[0] == pytest.approx(0.05 * 0.01, abs=1e-12)


def test_the_ensemble_draws_latency_last_and_member_0_has_none(circle):
    sc, pb, _ = circle
    base = EnsembleSpec(members=16, seed=3, wheel_radius_scale=(0.95, 1.05),
                        odometry_noise=(0.01, 0.01))
    with_tau = EnsembleSpec(members=16, seed=3, wheel_radius_scale=(0.95, 1.05),
                            odometry_noise=(0.01, 0.01), actuation_latency=(0.1, 0.3))
    a = draw_members(base, pb, 16)
    b = draw_members(with_tau, pb, 16)
    np.testing.assert_array_equal(a.wheel_radius_scale, b.wheel_radius_scale)
    np.testing.assert_array_equal(a.noise, b.noise)
    assert a.actuation_latency is None and b.actuation_latency[0] == 0.0
    assert np.all((b.actuation_latency[1:] >= 0.1) & (b.actuation_latency[1:] <= 0.3))
    np.testing.assert_array_equal(b.plant().actuation_latency, b.actuation_latency)
    np.testing.assert_array_equal(b.subset(np.array([2, 5])).actuation_latency,
                                  b.actuation_latency[[2, 5]])


def test_a_scenario_latency_range_beyond_the_period_is_refused(tmp_path):
    text = open(f"{SUITE}/circle.yaml", encoding="utf-8").read()
    path = tmp_path / "circle.yaml"
    block = 'synthesis: {method: "lbfgs", ensemble: {members: 4, actuation_latency: [0.1, 0.5]}}'
    line = next(li for li in text.splitlines() if li.startswith("synthesis:"))
    path.write_text(text.replace(line, block), encoding="utf-8")
    with pytest.raises(ScenarioError, match="synthesis.ensemble.actuation_latency"):
        load_scenario(str(path))


# ------------------------------------------------------------------------------ wheel slip

def slip_of(seed, steps, low, high):
    from ddmr_sim.simulator import slip_factors  # noqa: PLC0415
    return slip_factors(seed, steps, low, high)


@pytest.mark.parametrize("tau", [None, 0.1])
def test_slip_rollout_is_the_oracles_and_its_gradient_the_finite_differences(circle, tau):
    _, pb, K = circle
    f = slip_of(5, pb.n_steps, 0.0, 0.15)[None]
    plant = Plant(wheel_slip=f, actuation_latency=None if tau is None else np.array([tau]))
    ro = simulate(pb, K, plant=plant)
    states, _, _, _ = numpy_oracle.simulate(pb, K[None], plant)
    np.testing.assert_allclose(ro.states, states, rtol=0, atol=1e-12)
    assert np.max(np.abs(ro.states[0] - simulate(pb, K).states[0])) > 1e-3  # slip matters
    J, G = kernel.value_and_grad(pb, K, plant=plant)
    fd = central_differences(pb, K, plant)
    assert np.max(np.abs(fd - G[0])) / np.max(np.abs(G[0])) < 1e-6


def test_no_slip_is_the_loop_without_it(circle):
    _, pb, K = circle
    J0, G0 = kernel.value_and_grad(pb, K)
    J1, G1 = kernel.value_and_grad(pb, K, plant=Plant(wheel_slip=np.ones((1, pb.n_steps, 2))))
    assert J1[0] == J0[0]
    np.testing.assert_array_equal(G1, G0)


def test_the_ensemble_draws_slip_after_everything_else(circle):
    _, pb, _ = circle
    base = EnsembleSpec(members=8, seed=3, actuation_latency=(0.1, 0.3))
    more = EnsembleSpec(members=8, seed=3, actuation_latency=(0.1, 0.3), wheel_slip=(0.0, 0.15))
    a, b = draw_members(base, pb, 8), draw_members(more, pb, 8)
    np.testing.assert_array_equal(a.actuation_latency, b.actuation_latency)
    assert a.wheel_slip is None and b.wheel_slip.shape == (8, pb.n_steps, 2)
    np.testing.assert_array_equal(b.wheel_slip[0], 1.0)  # the nominal member does not slip
    assert np.all((b.wheel_slip[1:] >= 0.85) & (b.wheel_slip[1:] <= 1.0))
    np.testing.assert_array_equal(b.plant(2).wheel_slip[8:], b.wheel_slip)


def test_the_simulator_refuses_a_slip_range_it_cannot_apply():
    sc = load_scenario(f"{SUITE}/circle.yaml")
    for bad in ((0.2, 0.1), (0.0, 1.0), (-0.1, 0.1)):
        with pytest.raises(ValueError, match="wheel_slip"):
            Simulator(sc.robot, wheel_slip=bad)


def test_after_a_timeout_no_old_command_comes_back_with_the_latency():
    """A stale command is stopped: the next one is preceded by none, not by the old one."""
    sc = load_scenario(f"{SUITE}/circle.yaml")
    sim = Simulator(sc.robot, initial_pose=(0.0, 0.0, 0.0), control_period=0.4, rate=50.0,
                    cmd_timeout=0.5, actuation_latency=0.3)
    sim.realtime_tick(0.0)
    assert sim.set_command(0.1, 0.0, 0.0)
    for now in np.arange(0.02, 1.0 + 1e-9, 0.02):  # it acts from 0.3 s, goes stale at 0.5 s
        sim.realtime_tick(float(now))
    stopped = sim.q.copy()
    assert stopped[0] > 0.0 and np.array_equal(sim.u, np.zeros(2))
    assert sim.set_command(0.0, 0.0, 1.0)  # a fresh zero command
    for now in np.arange(1.02, 1.6 + 1e-9, 0.02):
        sim.realtime_tick(float(now))
    np.testing.assert_array_equal(sim.q, stopped)


def test_the_ensemble_refuses_a_slip_range_it_cannot_draw(circle):
    _, pb, _ = circle
    for bad in ((0.2, 0.1), (0.0, 1.0)):
        with pytest.raises(ValueError, match="wheel_slip"):
            draw_members(EnsembleSpec(members=4, wheel_slip=bad), pb, 4)
