"""
The architecture, checked: the core imports no ROS, the controller no optimiser.

Each import runs in a fresh interpreter, so that what an earlier test imported cannot
hide a dependency.
"""
from __future__ import annotations

import ast
import os
import pkgutil
import subprocess
import sys

import pytest

import ddmr_lti_controller
from helpers import REPO

ROS_MODULES = ("rclpy", "rcl_interfaces", "geometry_msgs", "nav_msgs", "std_msgs", "std_srvs",
               "builtin_interfaces", "rosgraph_msgs")
CORE = sorted(m.name for m in pkgutil.iter_modules(ddmr_lti_controller.__path__)
              if not m.ispkg) + ["tools.cli"]


def modules_loaded_by(statement: str) -> set:
    """Top-level names in ``sys.modules`` after ``statement`` in a fresh interpreter."""
    code = f"import sys\n{statement}\nprint('\\n'.join(sorted(sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=REPO, check=False)
    assert proc.returncode == 0, proc.stderr
    return set(proc.stdout.split())


def test_the_core_is_every_module_outside_ros_and_tools():
    assert {"model", "step_model", "features", "rollout", "kernel", "controller", "synthesis",
            "gains", "kanayama", "lower_bound", "optim"} <= set(CORE)


def test_the_simulator_core_imports_no_ros():
    loaded = modules_loaded_by("import ddmr_sim.simulator, ddmr_sim.realtime")
    assert not sorted(m for m in loaded if m.split(".")[0] in ROS_MODULES)


#: The project modules each node loads, exactly: a new import into a node is a decision.
CORE_OF = {"constants", "controller", "features", "feedforward", "gains", "kanayama", "model",
           "odometry", "reference", "rollout", "scenario", "step_model", "trajectory",
           "validation"}
ROS_OF = {"ros", "ros.conversions", "ros.fleet", "ros.param_table", "ros.parameter_service",
          "ros.params", "ros.path_message", "ros.qos", "ros.run", "ros.throttle"}
NODE_MODULES = {
    "ddmr_lti_controller.ros.controller_node": CORE_OF | {"resources"} | ROS_OF | {
        "ros.controller_node", "ros.controller_setup", "ros.command_output", "ros.gains_reload",
        "ros.reference_topic", "ros.serialized_take", "ros.tracking"},
    "ddmr_sim.sim_node": CORE_OF | ROS_OF,
    # the offline layer: the synthesis and what it needs, and the node's plumbing only
    "ddmr_lti_controller.ros.synthesis_node": CORE_OF | {
        "costate", "ensemble", "kernel", "optim", "paper_method", "resources", "stability",
        "starts",
        "synthesis", "synthesis_result", "ros", "ros.param_table", "ros.parameter_service",
        "ros.params", "ros.run", "ros.synthesis_node", "ros.throttle"},
}


@pytest.mark.parametrize("node", sorted(NODE_MODULES))
def test_each_node_loads_exactly_its_allowed_project_modules(node):
    loaded = modules_loaded_by(f"import {node}")
    project = {m for m in loaded if m.split(".")[0] in ("ddmr_lti_controller", "ddmr_sim")}
    allowed = {"ddmr_lti_controller"} | {f"ddmr_lti_controller.{m}" for m in NODE_MODULES[node]}
    if node.startswith("ddmr_sim"):
        allowed |= {"ddmr_sim", "ddmr_sim.realtime", "ddmr_sim.sim_node", "ddmr_sim.simulator"}
    assert project == allowed, (f"more: {sorted(project - allowed)}, "
                                f"fewer: {sorted(allowed - project)}")


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_no_ros(module):
    loaded = modules_loaded_by(f"import ddmr_lti_controller.{module}")
    ros = sorted(m for m in loaded if m.split(".")[0] in ROS_MODULES)
    assert not ros, f"ddmr_lti_controller.{module} pulls in {ros[:5]}"


@pytest.mark.parametrize("node", ["ddmr_lti_controller.ros.controller_node", "ddmr_sim.sim_node"])
def test_runtime_nodes_import_no_optimiser(node):
    """The controller and the simulator run a law and a model: no scipy.optimize, no synthesis."""
    loaded = modules_loaded_by(f"import {node}")
    assert "scipy.optimize" not in loaded
    offline = {f"ddmr_lti_controller.{m}" for m in (
        "synthesis", "lower_bound", "ensemble", "optim", "kernel", "starts", "costate")}
    assert not offline & loaded, sorted(offline & loaded)
    assert "numba" not in loaded  # no JIT compiler, no compile time at a node's start


def test_core_tests_import_no_ros():
    here = os.path.dirname(os.path.abspath(__file__))
    for name in sorted(os.listdir(here)):
        if not name.endswith(".py"):
            continue
        tree = ast.parse(open(os.path.join(here, name), encoding="utf-8").read())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for imported in names:
                root = imported.split(".")[0]
                assert root not in ROS_MODULES and root != "ros_helpers", (name, imported)
                assert not imported.startswith("ddmr_lti_controller.ros"), (name, imported)
                assert (not imported.startswith("ddmr_sim")
                        or imported in ("ddmr_sim", "ddmr_sim.simulator", "ddmr_sim.realtime")), \
                    (name, imported)


def test_no_test_or_benchmark_edits_the_import_path():
    """The paths are pytest's ``pythonpath`` (setup.cfg) and ``bench`` is a package."""
    edit = "sys.path" + ".insert"  # (so that this file does not name it)
    for folder in ("test", "bench"):
        for base, _, files in os.walk(os.path.join(REPO, folder)):
            for name in files:
                if name.endswith(".py"):
                    with open(os.path.join(base, name), encoding="utf-8") as fh:
                        assert edit not in fh.read(), os.path.join(base, name)


def test_the_per_step_model_is_plain_python():
    """step_model imports only the standard library's math: the nodes run it uncompiled."""
    tree = ast.parse(open(os.path.join(REPO, "ddmr_lti_controller", "step_model.py"),
                          encoding="utf-8").read())
    imported = {a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for a in node.names}
    imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert imported == {"math", "__future__"}
