"""Principled starts: closed forms of the reference fit, the DLQR start and a warm start."""
import numpy as np
import pytest
import yaml

from ddmr_lti_controller import starts
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.gains import Gains, write_gains
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import ScenarioError, load_scenario, loads_scenario
from helpers import PAPER, SCENARIOS, SUITE

CIRCLE = f"{SCENARIOS}/epuck_circle.yaml"


def compiled(path, kind):
    sc = load_scenario(path).with_changes(features=Features(kind),
                                          synthesis={"initial_gain": None})
    return sc, Problem.from_scenario(sc)


def test_reference_fit_reproduces_a_circles_wheel_speeds_with_the_affine_bias():
    # a circle needs constant wheel speeds: the bias column of pose_affine gives them exactly
    _, pb = compiled(CIRCLE, "pose_affine")
    K = starts.reference_fit(pb)
    rows = pb.reference_rows[:-1]
    fitted = pb.features.value(rows[:, :3], rows) @ K.T
    np.testing.assert_allclose(fitted, starts.reference_inputs(pb) - pb.u_ff, atol=1e-9)


def test_reference_fit_is_left_out_where_phi_vanishes_on_the_reference():
    _, pb = compiled(CIRCLE, "tracking_error")
    assert starts.reference_fit(pb) is None


def test_dlqr_start_stabilises_the_error_dynamics_and_maps_into_the_error_features():
    _, pb = compiled(CIRCLE, "tracking_error")
    A, B = starts.error_dynamics(pb)
    L = starts.lqr_gain(pb, 1e-2)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ L))) < 1.0
    # phi = [e_x, e_y, e_theta] = -eps to first order, so the fitted K is L itself (up to
    # the curvature of the map over the sampled perturbations: 0.7 % here)
    K = starts.imitation_fit(pb, L)
    assert np.max(np.abs(K - L)) < 0.02 * np.max(np.abs(L))


def test_a_point_gets_no_dlqr_start():
    # at rest the linearisation cannot move sideways: not stabilisable by a smooth law
    _, pb = compiled(f"{SUITE}/point.yaml", "pose")
    assert starts.lqr_gain(pb, 1e-2) is None


def test_warm_start_from_a_related_gains_file(tmp_path):
    sc = load_scenario(PAPER)
    K = np.array([[-4.9, 5.0, -4.1], [-4.4, 4.4, -3.3]])
    write_gains(str(tmp_path / "related.yaml"), Gains.for_scenario(sc, K))
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["synthesis"] = {"method": "lbfgs", "warm_start": "related.yaml"}
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    warm = load_scenario(str(path))
    np.testing.assert_array_equal(warm.synthesis.warm_start, K)
    label, K0 = starts.principled_starts(warm)[0]
    assert label == "warm_start"
    np.testing.assert_array_equal(K0, K)


def test_warm_start_for_other_features_is_refused_naming_the_key(tmp_path):
    sc = load_scenario(PAPER)
    write_gains(str(tmp_path / "related.yaml"), Gains.for_scenario(sc, np.zeros((2, 3))))
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["feedback"] = {"features": "pose_affine"}
    doc["synthesis"] = {"method": "lbfgs", "warm_start": str(tmp_path / "related.yaml")}
    with pytest.raises(ScenarioError, match=r"^synthesis\.warm_start: the file is for features"):
        loads_scenario(yaml.safe_dump(doc))
    doc["synthesis"]["warm_start"] = str(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match=r"^synthesis\.warm_start: .*cannot read"):
        loads_scenario(yaml.safe_dump(doc))
