"""
Latency compensation: the law evaluated at the pose predicted ``tau_c`` ahead.

The controller predicts by the exact arc of the command in force and compares with the
reference row ``tau_c`` ahead; :class:`rollout.Problem` with ``latency_compensation``
models that very loop, so the compiled J and its adjoint (to central differences), the
controller core against the simulator core in lockstep, and the gains file's key.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ddmr_lti_controller import kernel, model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.controller import ControllerCore, SettingError
from ddmr_lti_controller.gains import Gains, GainsFileError, gains_from_parameters
from ddmr_lti_controller.reference import ScenarioReference
from ddmr_lti_controller.rollout import Plant, Problem, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_sim.simulator import Simulator, slip_factors
from helpers import SUITE, kanayama_circle, relative_gradient_error


@pytest.fixture(scope="module")
def circle():
    return kanayama_circle()


def test_the_row_ahead_moves_along_the_row_s_own_arc(circle):
    _, pb, _ = circle
    rows, h = pb.reference_rows, pb.h
    ahead = np.empty(5)
    sm.row_ahead(rows[3], h, ahead)  # a whole period ahead is the next row's pose
    np.testing.assert_allclose(ahead[:3], rows[4, :3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ahead[3:], rows[3, 3:])
    compensated = dataclasses.replace(pb, latency_compensation=0.1)
    sm.row_ahead(rows[7], 0.1, ahead)
    np.testing.assert_array_equal(compensated.law_rows[7], ahead)
    np.testing.assert_array_equal(pb.law_rows, pb.reference_rows)


@pytest.mark.parametrize("tau_c,plant", [
    (0.1, {}),
    (0.4, {"actuation_latency": np.array([0.4])}),
    (0.2, {"actuation_latency": np.array([0.2]), "motor_time_constant": np.array([0.05]),
           "slip": True, "mismatch": True, "noise": True}),
])
def test_compensated_gradient_matches_finite_differences(circle, tau_c, plant):
    _, pb, K = circle
    plant = dict(plant)
    rng = np.random.default_rng(4)
    if plant.pop("slip", False):
        plant["wheel_slip"] = slip_factors(5, pb.n_steps, 0.0, 0.15)[None]
    if plant.pop("mismatch", False):
        plant["wheel_to_twist"] = model.mismatched_wheel_to_twist(pb.robot, (1.03, 0.97),
                                                                  1.05)[None]
    if plant.pop("noise", False):
        plant["measurement_noise"] = rng.normal(0.0, 0.005, (1, pb.n_steps, 3))
    compensated = dataclasses.replace(pb, latency_compensation=tau_c)
    assert relative_gradient_error(compensated, K, Plant(**plant)) < 1e-6


def test_no_compensation_is_the_loop_without_it_and_compensation_pays_under_latency(circle):
    _, pb, K = circle
    J0, G0 = kernel.value_and_grad(pb, K)
    J1, G1 = kernel.value_and_grad(dataclasses.replace(pb, latency_compensation=0.0), K)
    assert J1[0] == J0[0]
    np.testing.assert_array_equal(G1, G0)
    late = Plant(actuation_latency=np.array([pb.h]))
    plain = kernel.value_and_grad(pb, K, plant=late)[0][0]
    compensated = kernel.value_and_grad(dataclasses.replace(pb, latency_compensation=pb.h), K,
                                        plant=late)[0][0]
    assert compensated < plain  # the same K, a whole period late: the prediction helps


def test_a_compensation_beyond_the_period_is_refused(circle):
    _, pb, _ = circle
    with pytest.raises(ValueError, match="latency_compensation must be in"):
        dataclasses.replace(pb, latency_compensation=pb.h * 1.5)


@pytest.mark.parametrize("tau,lag", [(0.1, 0.0), (0.4, 0.0), (0.2, 0.05)])
def test_the_controller_core_in_lockstep_is_the_compensated_rollout(circle, tau, lag):
    sc, pb, K = circle
    core = ControllerCore(K, pb.features, pb.robot, reference=ScenarioReference.from_scenario(sc),
                          feedforward="twist", control_period=pb.h, latency_compensation=tau)
    core.first_stamp_ns = 0
    sim = Simulator(pb.robot, initial_pose=pb.q0, control_period=pb.h, actuation_latency=tau,
                    motor_time_constant=lag)
    states = [sim.q.copy()]
    for k in range(pb.n_steps):
        cmd = core.law(sim.measured_pose(), round(k * pb.h * 1e9))
        sim.lockstep_step(cmd.v, cmd.omega)
        states.append(sim.q.copy())
    plant = Plant(actuation_latency=np.array([tau]), motor_time_constant=np.array([lag]))
    offline = simulate(dataclasses.replace(pb, latency_compensation=tau), K, plant=plant)
    assert np.max(np.abs(np.array(states) - offline.states[0])) < 1e-9
    uncompensated = simulate(pb, K, plant=plant).states[0]
    assert np.max(np.abs(np.array(states) - uncompensated)) > 1e-3


def test_a_zero_command_is_the_one_in_force_after_it(circle):
    sc, pb, K = circle
    core = ControllerCore(K, pb.features, pb.robot, reference=ScenarioReference.from_scenario(sc),
                          feedforward="twist", control_period=pb.h, latency_compensation=0.1)
    core.first_stamp_ns = 0
    assert core.law(pb.q0, 0).valid and np.any(core.in_force != 0.0)
    core.zero("odometry timeout")
    np.testing.assert_array_equal(core.in_force, 0.0)


def test_the_gains_file_carries_the_compensation_and_refuses_one_beyond_its_period(circle):
    sc, pb, K = circle
    gains = Gains.for_scenario(sc.with_changes(latency_compensation=0.1), np.zeros((2, 3)))
    params = gains.parameters()
    assert params["latency_compensation"] == 0.1
    assert gains_from_parameters(params).latency_compensation == 0.1
    del params["latency_compensation"]  # a file written before the key: none
    assert gains_from_parameters(params).latency_compensation == 0.0
    with pytest.raises(GainsFileError, match="latency_compensation"):
        gains_from_parameters({**params, "latency_compensation": 0.5})
    assert "latency_compensation 0.1 (running: 0.0)" in gains.mismatches(
        gains.features, gains.robot, gains.control_period, latency_compensation=0.0)


def test_the_controller_settings_refuse_a_compensation_beyond_the_period(circle):
    _, pb, _ = circle
    settings = {"controller_mode": "lti", "feedforward": "none", "gain_matrix": np.zeros(6),
                "wheel_radius": 0.0205, "wheel_base": 0.052, "max_wheel_speed": 6.28,
                "saturation": "clip", "max_pose_jump": 0.5, "kanayama_gains": [1.0, 1.0, 1.0],
                "control_period": 0.4, "latency_compensation": 0.5}
    from ddmr_lti_controller.features import Features  # noqa: PLC0415
    with pytest.raises(SettingError) as info:
        ControllerCore.from_settings(settings, Features("pose"))
    assert info.value.name == "latency_compensation"


def test_a_scenario_compensation_beyond_its_period_is_refused(tmp_path):
    from ddmr_lti_controller.scenario_file import ScenarioError  # noqa: PLC0415
    text = open(f"{SUITE}/circle.yaml", encoding="utf-8").read()
    assert "feedback: {" in text
    for value, ok in ((0.2, True), (0.5, False), (-0.1, False)):
        path = tmp_path / "circle.yaml"
        path.write_text(text.replace("feedback: {", f"feedback: {{latency_compensation: {value}, ",
                                     1), encoding="utf-8")
        if ok:
            assert Problem.from_scenario(load_scenario(str(path))).latency_compensation == value
        else:
            with pytest.raises(ScenarioError, match="feedback.latency_compensation"):
                load_scenario(str(path))
