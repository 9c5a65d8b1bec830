"""
Helpers of the whole suite that need no ROS: paths and scenario files.

Imported by ``test/core`` and ``test/ros`` alike (pytest's ``pythonpath`` in ``setup.cfg``
puts this folder on the path).
"""
from __future__ import annotations

import os

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIOS = os.path.join(REPO, "config", "scenarios")
PARAMS = os.path.join(REPO, "config", "params")
#: The paper's Sec. IV scenario.
PAPER = os.path.join(SCENARIOS, "epuck_line.yaml")
SUITE = os.path.join(SCENARIOS, "suite")

SCENARIO_TEXT = """\
name: epuck_line_short
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: line, start: [-1.0, 0.0], velocity: [0.03333333333333333, 0.03333333333333333]}
initial_pose: [-1.5, 0.0, 0.0]
duration: %(duration)s
control_period: 0.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
feedback: {features: "pose", saturation: "clip"}
synthesis: {method: "lbfgs", n_starts: %(n_starts)s}
"""


def write_scenario(folder, duration: float = 12.0, n_starts: int = 4,
                   name: str = "scenario.yaml") -> str:
    """Write a shortened copy of the paper scenario into ``folder``; return its path."""
    path = os.path.join(str(folder), name)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(SCENARIO_TEXT % {"duration": duration, "n_starts": n_starts})
    return path
