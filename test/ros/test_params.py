"""
The parameter tables: declared once, and the nodes, the shipped files and docs/nodes.md agree.

* every numeric parameter of every node has a range in its descriptor, enforced at start
  and at runtime; every array states its rule in ``additional_constraints``;
* the tables of docs/nodes.md are the ones :mod:`ddmr_lti_controller.ros.params` generates;
* every key of a shipped parameter file, and of a gains file, is a parameter of its node.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains  # noqa: E402
from ddmr_lti_controller.model import RobotParams  # noqa: E402
from ddmr_lti_controller.ros.controller_node import LtiControllerNode  # noqa: E402
from ddmr_lti_controller.ros.params import (CONTROLLER, SIMULATOR, SYNTHESIS, TABLES,  # noqa: E402
                                            readme_with_tables)
from ddmr_lti_controller.ros.synthesis_node import GainSynthesisNode  # noqa: E402
from ddmr_sim.sim_node import EpuckSimNode  # noqa: E402
from helpers import PARAMS, REPO  # noqa: E402
from ros_helpers import K_A  # noqa: E402

NUMERIC = {ParameterType.PARAMETER_INTEGER: "integer_range",
           ParameterType.PARAMETER_DOUBLE: "floating_point_range"}
NUMERIC_ARRAYS = (ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY)
NODES = {EpuckSimNode: SIMULATOR, LtiControllerNode: CONTROLLER, GainSynthesisNode: SYNTHESIS}
#: what a node needs to start at all (a controller needs a gain)
BASE = {LtiControllerNode: [Parameter("gain_matrix", value=[float(v) for v in K_A.ravel()])]}


@pytest.mark.parametrize("cls", list(NODES), ids=lambda c: c.__name__)
def test_every_numeric_parameter_has_an_enforced_range(ros_context, cls):
    """
    Every numeric parameter has an enforced range.

    Scalar numbers: a range in the descriptor, containing the default, enforced at runtime
    (writable) or at start (read-only). Number arrays (rclpy applies no range to arrays):
    their rule is stated in ``additional_constraints`` and checked by the node.
    """
    base = BASE.get(cls, [])
    node = cls(context=ros_context, parameter_overrides=base)
    checked = []
    try:
        declared = set(node.list_parameters([], 0).names) - {
            "use_sim_time", "start_type_description_service"}
        assert declared == set(NODES[cls].params), "the node declares exactly its table"
        for name in sorted(declared):
            desc = node.describe_parameter(name)
            assert desc.description, f"{cls.__name__}.{name}: no description"
            value = node.get_parameter(name).value
            if desc.type in NUMERIC_ARRAYS:
                assert desc.additional_constraints, f"{cls.__name__}.{name}: unconstrained array"
                continue
            if desc.type not in NUMERIC:
                continue
            field = NUMERIC[desc.type]
            ranges = getattr(desc, field)
            assert len(ranges) == 1, f"{cls.__name__}.{name}: no {field} in its descriptor"
            low, high = ranges[0].from_value, ranges[0].to_value
            assert low < high and low <= value <= high, (name, low, high, value)
            beyond = high + 1 if desc.type == ParameterType.PARAMETER_INTEGER else high * 2.0 + 1.0
            if not desc.read_only:
                result = node.set_parameters([Parameter(name, value=beyond)])[0]
                assert not result.successful, f"{cls.__name__}.{name} = {beyond} accepted"
                assert name in result.reason
                assert node.get_parameter(name).value == value
            checked.append((name, beyond))
    finally:
        node.destroy_node()
    assert checked, f"{cls.__name__} declares no numeric parameter?"
    for name, beyond in checked:  # every one (read-only too) is enforced at start
        with pytest.raises(InvalidParameterValueException) as info:
            cls(context=ros_context, parameter_overrides=base + [Parameter(name, value=beyond)])
        assert name in str(info.value)


def test_the_docs_tables_are_generated_from_the_tables():
    path = os.path.join(REPO, "docs", "nodes.md")
    text = open(path, encoding="utf-8").read()
    assert readme_with_tables(text) == text, (
        "docs/nodes.md parameter tables differ from ddmr_lti_controller/ros/params.py; run "
        "`.venv/bin/python -m ddmr_lti_controller.ros.params --write docs/nodes.md`")
    for table in TABLES:
        for p in table:
            assert f"| `{p.name}` |" in text


@pytest.mark.parametrize("table", (SIMULATOR, CONTROLLER, SYNTHESIS), ids=lambda t: t.node)
def test_shipped_file_sets_only_parameters_of_its_node(table):
    with open(os.path.join(PARAMS, f"{table.node}.yaml"), encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    keys = set(doc[f"/**/{table.node}"]["ros__parameters"])
    assert keys <= set(table.params), sorted(keys - set(table.params))


def test_gains_file_sets_only_controller_parameters():
    gains = Gains(np.ones((2, 3)), Features(), "clip", RobotParams(), 0.4)
    assert set(gains.parameters()) <= set(CONTROLLER.params)


@pytest.mark.parametrize("name", ["wheel_radius", "wheel_base", "max_wheel_speed"])
def test_a_robot_the_synthesis_accepts_is_one_the_nodes_accept(name, tmp_path):
    """
    One range per robot parameter (``model.ROBOT_RANGES``): scenarios, gains, nodes.

    At its ends a scenario gives a gains file the nodes take; beyond them the scenario
    is refused, naming the key.
    """
    from ddmr_lti_controller.gains import Gains, load_gains, write_gains
    from ddmr_lti_controller.model import ROBOT_RANGES
    from ddmr_lti_controller.scenario import ScenarioError, load_scenario, loads_scenario
    from helpers import PAPER

    low, high = ROBOT_RANGES[name]
    for value in (low, high):
        doc = dict(load_scenario(PAPER).document, robot={name: value})
        parsed = loads_scenario(yaml.safe_dump(doc))
        path = str(tmp_path / f"{name}_{value}.yaml")
        write_gains(path, Gains.for_scenario(parsed, np.zeros((2, 3))))
        robot = load_gains(path).robot
        for table in (CONTROLLER, SIMULATOR):
            assert table[name].problem(getattr(robot, name)) is None, (table.node, value)
    for value in (low * 0.5, high * 2.0):
        doc = dict(load_scenario(PAPER).document, robot={name: value})
        with pytest.raises(ScenarioError, match=f"robot.{name}"):
            loads_scenario(yaml.safe_dump(doc))
        for table in (CONTROLLER, SIMULATOR):
            assert table[name].problem(value) is not None
