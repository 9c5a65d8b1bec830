"""Scenario files: the shipped paper scenario, every rejection path, and a YAML fuzz."""
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ddmr_lti_controller.scenario import (ScenarioError, load_scenario, loads_scenario,
                                          parse_scenario)
from helpers import PAPER

CONFIG = PAPER


def paper_doc():
    with open(CONFIG) as fh:
        return yaml.safe_load(fh)


def test_paper_scenario_matches_section_iv():
    sc = load_scenario(CONFIG)
    assert (sc.robot.wheel_radius == 0.0205 and sc.robot.wheel_base == 0.052
            and sc.robot.max_wheel_speed == 7.0)
    assert sc.n_steps == 150 and sc.control_period == 0.4
    np.testing.assert_array_equal(sc.P, [2, 2, 80])
    np.testing.assert_array_equal(sc.Q, [40, 40, 60])
    np.testing.assert_array_equal(sc.initial_pose, [-1.5, 0.0, 0.0])
    ref = sc.reference()
    np.testing.assert_allclose(ref[-1, :2], [1.0, 2.0], atol=1e-12)  # the end point (1, 2) m
    np.testing.assert_allclose(sc.initial_gain(), np.full((2, 3), 1e-6))


def _set(doc, path, value):
    node = doc
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return doc


@pytest.mark.parametrize("path,value,message", [
    ("duration", -1.0, "duration: must be > 0"),
    ("duration", 60.1, "duration: 60.1 s is not a whole number"),
    ("control_period", float("nan"), "control_period: expected a finite number"),
    ("control_period", "fast", "control_period: expected a number"),
    ("initial_pose", [0.0, 1.0], "initial_pose: expected 3 numbers"),
    ("weights.Q", [1, 2, -3], r"weights.Q\[2\]: must be >= 0"),
    ("weights.P", [0, 0, 0], None),
    ("robot.wheel_radius", 0.0, "robot.wheel_radius: must be >= 0.0001"),
    ("robot.max_wheel_speed", float("inf"), "robot.max_wheel_speed: expected a finite number"),
    ("robot.wheels", 2, "robot.wheels: unknown key"),
    ("trajectory.type", "spiral", "trajectory.type: expected one of"),
    ("trajectory.velocity", [0.0, 0.0], "trajectory.velocity: must not be zero"),
    ("feedback.features", "polar", "feedback.features: expected one of"),
    ("feedback.observed", ["x", "z"], r"feedback.observed\[1\]"),
    ("feedback.saturation", "soft", "feedback.saturation"),
    ("synthesis.method", "newton", "synthesis.method"),
    ("synthesis.n_starts", 0, "synthesis.n_starts: must be >= 1"),
    ("synthesis.n_starts", True, "synthesis.n_starts: expected a number"),
    ("synthesis.initial_gain", [1, 2, 3], "synthesis.initial_gain: expected 6 numbers"),
    ("extra", 1, "extra: unknown key"),
])
def test_bad_values_name_the_key(path, value, message):
    doc = _set(paper_doc(), path, value)
    if path == "weights.P":
        doc["weights"]["Q"] = [0, 0, 0]
        message = "weights: P and Q are all zero"
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(doc)


def test_missing_keys_and_bad_documents():
    doc = paper_doc()
    del doc["trajectory"]
    with pytest.raises(ScenarioError, match="trajectory: missing required key"):
        parse_scenario(doc)
    with pytest.raises(ScenarioError, match="invalid YAML"):
        loads_scenario("robot: [1, 2\n")
    with pytest.raises(ScenarioError, match="expected a mapping"):
        loads_scenario("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario("/nonexistent/scenario.yaml")
    with pytest.raises(ScenarioError, match="exceeds the limit"):
        parse_scenario(_set(paper_doc(), "control_period", 1e-6))


def test_trajectory_types_parse(tmp_path):
    base = paper_doc()
    for traj in ({"type": "circle", "center": [0, 0], "radius": 0.5, "angular_rate": 0.1},
                 {"type": "figure_eight", "center": [0, 0], "amplitude": [0.5, 0.25],
                  "period": 60},
                 {"type": "point", "pose": [0, 0, 0]},
                 {"type": "samples", "t": [0, 30, 60], "x": [0, 1, 2], "y": [0, 0.5, 0]}):
        doc = dict(base, trajectory=traj)
        assert parse_scenario(doc).reference().shape == (151, 3)
    csv = tmp_path / "path.csv"
    csv.write_text("t,x,y\n0,0,0\n60,1,1\n")
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(dict(base, trajectory={"type": "samples",
                                                                           "csv": "path.csv"})))
    sc = load_scenario(str(tmp_path / "s.yaml"))
    np.testing.assert_allclose(sc.reference()[-1, :2], [1, 1])
    with pytest.raises(ScenarioError, match="sample times must be strictly increasing"):
        parse_scenario(dict(base, trajectory={"type": "samples", "t": [0, 0], "x": [0, 1],
                                              "y": [0, 1]}))


# --------------------------------------------------------------------------- fuzz
_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-10**6, 10**6),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
_values = st.recursive(_scalars, lambda children: st.one_of(
    st.lists(children, max_size=5), st.dictionaries(st.text(max_size=12), children, max_size=5)),
    max_leaves=25)
_keys = st.sampled_from(["robot", "trajectory", "initial_pose", "duration", "control_period",
                         "weights", "feedback", "synthesis", "name", "bogus"])


def _mutations():
    """Documents near the valid paper scenario: a few keys replaced by random values."""
    return st.lists(st.tuples(_keys, _values), max_size=4)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=st.one_of(_values, _mutations()))
def test_fuzz_any_document_gives_scenario_or_clear_error(doc):
    if isinstance(doc, list) and all(isinstance(m, tuple) for m in doc):
        base = paper_doc()
        for key, value in doc:
            base[key] = value
        doc = base
    text = yaml.safe_dump(doc) if not isinstance(doc, str) else doc
    try:
        sc = loads_scenario(text)
    except ScenarioError as exc:
        assert str(exc)  # a message, never a traceback of another type
    else:
        assert sc.n_steps >= 1 and np.all(np.isfinite(sc.reference()))


_paths = st.sampled_from(["duration", "control_period", "initial_pose", "initial_pose.0",
                          "weights.Q", "weights.Q.2", "weights.P", "robot.wheel_radius",
                          "robot.max_wheel_speed", "trajectory.start", "trajectory.velocity",
                          "trajectory.velocity.1", "trajectory.type", "feedback.features",
                          "feedback.observed", "synthesis.seed", "synthesis.n_starts",
                          "synthesis.initial_gain", "synthesis.gain_bound", "synthesis.step"])


def _set_path(doc, path, value):
    node, keys = doc, path.split(".")
    for k in keys[:-1]:
        nxt = node[int(k)] if isinstance(node, list) else node.get(k)
        if not isinstance(nxt, (dict, list)):
            return
        node = nxt
    last = keys[-1]
    if isinstance(node, list):
        if last.isdigit() and int(last) < len(node):
            node[int(last)] = value
    else:
        node[last] = value


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(changes=st.lists(st.tuples(_paths, _values), min_size=1, max_size=3))
def test_fuzz_nested_values_give_scenario_or_clear_error(changes):
    doc = paper_doc()
    for path, value in changes:
        _set_path(doc, path, value)
    try:
        sc = loads_scenario(yaml.safe_dump(doc))
    except ScenarioError as exc:
        assert str(exc)
    else:
        assert np.all(np.isfinite(sc.reference())) and np.all(np.isfinite(sc.initial_pose))


@pytest.mark.parametrize("path,value,message", [
    ("duration", 1.7976931348623157e308, "duration: magnitude above"),
    ("control_period", 1e-300, "exceeds the limit"),
    ("duration", 10 ** 400, "duration: magnitude above"),
    ("synthesis.seed", 10 ** 400, "synthesis.seed: magnitude above"),
    ("initial_pose", [1e308, 0.0, 0.0], r"initial_pose\[0\]: magnitude above"),
])
def test_extreme_numbers_are_rejected_not_overflowed(path, value, message):
    doc = _set(paper_doc(), path, value)
    with pytest.raises(ScenarioError, match=message):
        loads_scenario(yaml.safe_dump(doc))


def test_malformed_csv_row_names_the_line(tmp_path):
    (tmp_path / "p.csv").write_text("t,x,y\n0,0,0\n1,1\n")
    doc = dict(paper_doc(), trajectory={"type": "samples", "csv": "p.csv"})
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match="line 3: column 'y'"):
        load_scenario(str(tmp_path / "s.yaml"))


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=200))
def test_fuzz_random_text(text):
    try:
        loads_scenario(text)
    except ScenarioError:
        pass


def test_with_changes_checks_the_scenario_once_with_every_change():
    """A change of map together with its initial gain is one valid scenario."""
    from ddmr_lti_controller.features import Features

    sc = load_scenario(PAPER).with_changes(synthesis={"initial_gain": np.full((2, 3), 0.1)})
    changed = sc.with_changes(features=Features("pose_affine"),
                              synthesis={"initial_gain": np.full((2, 4), 0.1)})
    assert changed.synthesis.initial_gain.shape == (2, 4)
    with pytest.raises(ScenarioError, match="synthesis.initial_gain: expected 2 x 4"):
        sc.with_changes(features=Features("pose_affine"))  # the old K0 does not fit
    with pytest.raises(ScenarioError, match="duration"):
        sc.with_changes(duration=60.1)
    with pytest.raises(ScenarioError, match="synthesis.initial_gain: entries exceed"):
        sc.with_changes(synthesis={"initial_gain": np.full((2, 3), 60.0)})


def test_the_horizon_is_checked_before_the_sections_after_it():
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["duration"] = 60.1
    doc["weights"]["Q"][2] = -3
    with pytest.raises(ScenarioError, match="^duration: "):
        loads_scenario(yaml.safe_dump(doc))


def test_gains_of_another_map_apply_to_a_scenario_with_an_initial_gain():
    from ddmr_lti_controller.features import Features
    from ddmr_lti_controller.gains import Gains

    sc = load_scenario(PAPER).with_changes(synthesis={"initial_gain": np.full((2, 3), 0.1)})
    gains = Gains(np.zeros((2, 4)), Features("pose_affine"), "clip", sc.robot, 0.4)
    applied = gains.apply_to(sc)
    assert applied.features.kind == "pose_affine" and applied.synthesis.initial_gain is None


@pytest.mark.parametrize("changes, message", [
    ({"synthesis": {"n_starts": 0}}, "synthesis.n_starts: must be >= 1"),
    ({"synthesis": {"gain_bound": -1.0}}, "synthesis.gain_bound: must be > 0"),
    ({"synthesis": {"seed": -5}}, "synthesis.seed: must be >= 0"),
    ({"synthesis": {"init_scale": 0.0}}, "synthesis.init_scale: must be > 0"),
    ({"P": np.zeros(3), "Q": np.zeros(3)}, "weights: P and Q are all zero"),
])
def test_with_changes_cannot_make_what_a_file_could_not(changes, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(PAPER).with_changes(**changes)
