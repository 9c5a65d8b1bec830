"""
Closed loop over DDS: simulator + controller in one process reproduce the offline prediction.

* lockstep, the whole paper scenario (150 steps): the largest position difference from
  :func:`rollout.simulate` is below 1e-6 m;
* real time (simulator at 50 Hz of wall time, controller timer at the control period): the
  final position is within 2 cm of the prediction (a copy of the paper scenario shortened
  to 10 s: 25 steps, ~10 s of wall time);
* the ``ddmr-demo`` entry point (``--json``, ``--plot``, ``--gains``) on a short scenario.

The runs use :func:`ddmr_lti_controller.tools.loop.run_loop` in the test's fresh context (one
executor, nodes destroyed before the context is shut down, every wait bounded).
"""
from __future__ import annotations

import dataclasses

import json
import os

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from ddmr_lti_controller.gains import load_gains  # noqa: E402
from ddmr_lti_controller.tools.loop import run_loop  # noqa: E402
from ddmr_lti_controller import model  # noqa: E402
from ddmr_lti_controller.rollout import Plant, Problem, metrics, simulate  # noqa: E402
from ddmr_lti_controller.scenario import load_scenario  # noqa: E402
from ddmr_lti_controller.synthesis import run_synthesis  # noqa: E402
from ddmr_lti_controller.tools import demo  # noqa: E402
from helpers import PAPER, SUITE, write_scenario  # noqa: E402


def synthesized(scenario, folder) -> tuple[str, object]:
    path = str(folder / "gains.yaml")
    run_synthesis(scenario, path, "lbfgs")
    return path, load_gains(path)


def test_lockstep_over_dds_reproduces_offline_prediction(ros_context, tmp_path):
    scenario = load_scenario(PAPER)
    assert scenario.n_steps == 150
    gains_path, gains = synthesized(scenario, tmp_path)
    run = run_loop(scenario, gains_path, context=ros_context, namespace="/test_lockstep")
    offline = metrics(Problem.from_scenario(scenario), gains.K)
    deviation = np.linalg.norm(run.states[:, :2] - offline["states"][:, :2], axis=1)
    assert run.states.shape == (151, 3) and run.steps == 150
    assert deviation.max() < 1e-6, deviation.max()
    np.testing.assert_allclose(run.states[:, 2], offline["states"][:, 2], atol=1e-6)  # heading too
    np.testing.assert_allclose(run.inputs, offline["inputs"], atol=1e-6)
    result = demo.compare(scenario, gains, run)
    for key in ("J", "E", "final_position_error", "max_wheel_speed"):
        assert result["ros"][key] == pytest.approx(result["offline"][key], rel=1e-6, abs=1e-9), key
    assert result["max_trajectory_deviation"] == pytest.approx(deviation.max())


@pytest.mark.parametrize("kind,feedforward", [("tracking_error", "arc"),
                                              ("tracking_error_kanayama", "arc"),
                                              ("tracking_error_kanayama", "twist")])
def test_lockstep_with_error_features_reproduces_offline_prediction(ros_context, tmp_path, kind,
                                                                    feedforward):
    """
    Run the tracking-error laws online as the offline rollout does.

    Reference and feed-forward come from the node's scenario_file, timed from its first
    odometry.
    """
    doc = yaml.safe_load(open(os.path.join(SUITE, "circle.yaml"), encoding="utf-8"))
    doc.update(initial_pose=[-0.5, -0.5, 0.0], duration=20.0,
               feedback={"features": kind, "feedforward": feedforward},
               synthesis={"method": "lbfgs", "n_starts": 4, "max_iterations": 40,
                          "ensemble": "none"})
    path = tmp_path / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(doc))
    scenario = load_scenario(str(path))
    gains_path, gains = synthesized(scenario, tmp_path)
    assert gains.features.kind == kind and gains.feedforward == feedforward
    run = run_loop(scenario, gains_path, context=ros_context, namespace=f"/lockstep_{kind}")
    offline = metrics(Problem.from_scenario(scenario), gains.K)
    deviation = np.linalg.norm(run.states[:, :2] - offline["states"][:, :2], axis=1)
    assert run.steps == scenario.n_steps
    assert deviation.max() < 1e-6, deviation.max()
    np.testing.assert_allclose(run.inputs, offline["inputs"], atol=1e-6)
    assert np.max(np.abs(offline["inputs"])) == gains.robot.max_wheel_speed  # it saturates


def test_lockstep_against_a_mismatched_simulator_reproduces_the_member_prediction(
        ros_context, tmp_path):
    """
    ``wheel_radius_scale`` / ``wheel_base_scale`` of the simulator are the ensemble's plant.

    The DDS loop with a mismatched simulated robot follows the offline rollout of the same
    member (:class:`rollout.Plant`), and not the nominal prediction.
    """
    scenario = load_scenario(write_scenario(tmp_path, duration=20.0, n_starts=4))
    gains_path, gains = synthesized(scenario, tmp_path)
    scales, base = [1.03, 0.97], 1.095
    run = run_loop(scenario, gains_path, context=ros_context, namespace="/test_mismatch",
                   simulator_overrides={"wheel_radius_scale": scales, "wheel_base_scale": base})
    pb = Problem.from_scenario(scenario)
    T = model.mismatched_wheel_to_twist(gains.robot, scales, base)
    member = simulate(pb, gains.K, plant=Plant(wheel_to_twist=T[None])).states[0]
    nominal = simulate(pb, gains.K).states[0]
    assert run.steps == scenario.n_steps
    assert np.max(np.linalg.norm(run.states[:, :2] - member[:, :2], axis=1)) < 1e-6
    assert np.max(np.linalg.norm(run.states[:, :2] - nominal[:, :2], axis=1)) > 0.01


@pytest.mark.parametrize("effect", ["actuation_latency", "wheel_slip", "motor_time_constant",
                                    "encoder_resolution"])
def test_lockstep_with_a_plant_effect_reproduces_the_member_prediction(ros_context, tmp_path,
                                                                       effect):
    """
    The simulator's plant effects are the model's.

    ``actuation_latency``, ``wheel_slip``, ``motor_time_constant`` and
    ``encoder_resolution``.

    The DDS loop follows the offline rollout with that effect (:class:`rollout.Plant`; the
    slip factors and the encoders' initial angles replayed from the simulator's seed) to
    1e-6 m, and not the one without.
    """
    from ddmr_sim.simulator import encoder_phase, slip_factors  # noqa: PLC0415

    scenario = load_scenario(write_scenario(tmp_path, duration=20.0, n_starts=4))
    gains_path, gains = synthesized(scenario, tmp_path)
    pb = Problem.from_scenario(scenario)
    if effect == "actuation_latency":
        tau = 0.25 * scenario.control_period
        overrides, plant = {effect: tau}, Plant(actuation_latency=np.array([tau]))
    elif effect == "wheel_slip":
        overrides = {effect: [0.0, 0.15], "seed": 7}
        plant = Plant(wheel_slip=slip_factors(7, pb.n_steps, 0.0, 0.15)[None])
    elif effect == "motor_time_constant":
        overrides, plant = {effect: 0.1}, Plant(motor_time_constant=np.array([0.1]))
    else:  # coarse encoders, so that their odometry moves the run by more than 1e-3 m
        overrides = {effect: 50, "seed": 7}
        plant = Plant(encoder_resolution=np.array([50.0]), encoder_phase=encoder_phase(7)[None])
    run = run_loop(scenario, gains_path, context=ros_context, namespace=f"/test_{effect}",
                   simulator_overrides=overrides)
    # the loop records the odometry: the true pose, or with encoders the poses the law saw
    prediction = simulate(pb, gains.K, plant=plant)
    recorded, member = run.states, prediction.states[0]
    if effect == "encoder_resolution":
        recorded, member = run.states[:-1], prediction.observed[0]
    nominal = simulate(pb, gains.K).states[0][:len(recorded)]
    assert run.steps == scenario.n_steps
    assert np.max(np.linalg.norm(recorded[:, :2] - member[:, :2], axis=1)) < 1e-6
    assert np.max(np.linalg.norm(recorded[:, :2] - nominal[:, :2], axis=1)) > 1e-3


def test_lockstep_with_latency_compensation_from_the_gains_file(ros_context, tmp_path):
    """
    The gains file carries ``latency_compensation``, the controller node takes it.

    Synthesised for the compensated loop, K runs over DDS against a simulator whose
    commands act a quarter period late; the run is the compensated rollout to 1e-6 m.
    """
    path = write_scenario(tmp_path, duration=20.0, n_starts=4)
    text = open(path, encoding="utf-8").read()
    block = 'feedback: {features: "pose", saturation: "clip"}'
    assert block in text
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text.replace(block, block[:-1] + ", latency_compensation: 0.1}"))
    scenario = load_scenario(path)
    gains_path, gains = synthesized(scenario, tmp_path)
    assert gains.latency_compensation == 0.1
    run = run_loop(scenario, gains_path, context=ros_context, namespace="/test_compensated",
                   simulator_overrides={"actuation_latency": 0.1})
    late = Plant(actuation_latency=np.array([0.1]))
    pb = Problem.from_scenario(scenario)
    member = simulate(pb, gains.K, plant=late).states[0]
    uncompensated = simulate(dataclasses.replace(pb, latency_compensation=0.0), gains.K,
                             plant=late).states[0]
    assert np.max(np.linalg.norm(run.states[:, :2] - member[:, :2], axis=1)) < 1e-6
    assert np.max(np.linalg.norm(run.states[:, :2] - uncompensated[:, :2], axis=1)) > 1e-3


def test_realtime_final_position_within_2cm_of_prediction(ros_context, tmp_path):
    scenario = load_scenario(write_scenario(tmp_path, duration=10.0, n_starts=4))
    gains_path, gains = synthesized(scenario, tmp_path)
    run = run_loop(scenario, gains_path, realtime=True, context=ros_context,
                   namespace="/test_realtime")
    offline = metrics(Problem.from_scenario(scenario), gains.K)
    final_error = np.linalg.norm(run.states[-1, :2] - offline["states"][-1, :2])
    assert final_error < 0.02, final_error
    moved = np.linalg.norm(offline["states"][-1, :2] - offline["states"][0, :2])
    assert moved > 0.2  # the comparison is not trivial: the robot travelled
    assert run.mode == "realtime" and run.wall_s >= 0.9 * scenario.duration
    assert np.all(np.abs(run.inputs) <= gains.robot.max_wheel_speed)


def test_demo_main_json_plot_and_gains(tmp_path, capsys):
    scenario = write_scenario(tmp_path, duration=8.0, n_starts=2)
    png, gains_path = tmp_path / "demo.png", tmp_path / "demo_gains.yaml"
    code = demo.main([scenario, "--json", "--plot", str(png), "--gains", str(gains_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    result = json.loads(out.strip().splitlines()[-1])
    for key in ("offline", "ros", "max_trajectory_deviation", "steps", "wall_s"):
        assert key in result
    for side in ("offline", "ros"):
        assert set(result[side]) >= {"J", "E", "final_position_error", "max_wheel_speed"}
    assert result["steps"] == 20 and result["max_trajectory_deviation"] < 1e-6
    assert result["ros"]["J"] == pytest.approx(result["offline"]["J"], rel=1e-6)
    assert png.stat().st_size > 1000
    assert np.allclose(load_gains(str(gains_path)).K, result["K"])


def test_demo_main_bad_scenario_exit_code(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: [")
    assert demo.main([str(bad)]) == demo.EXIT_BAD_INPUT
    assert "ddmr-demo" in capsys.readouterr().err
