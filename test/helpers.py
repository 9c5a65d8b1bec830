"""
Helpers of the whole suite that need no ROS: paths and scenario files.

Imported by ``test/core`` and ``test/ros`` alike (pytest's ``pythonpath`` in ``setup.cfg``
puts this folder on the path).
"""
from __future__ import annotations

import os

import numpy as np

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
synthesis: {method: "lbfgs", n_starts: %(n_starts)s, ensemble: none}
"""


def write_scenario(folder, duration: float = 12.0, n_starts: int = 4,
                   name: str = "scenario.yaml") -> str:
    """Write a shortened copy of the paper scenario into ``folder``; return its path."""
    path = os.path.join(str(folder), name)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(SCENARIO_TEXT % {"duration": duration, "n_starts": n_starts})
    return path


def kanayama_closed_form(q, row, gains, robot, saturation="clip"):
    """
    Return Kanayama's wheel speeds by his formula (1990): ``(sat(z), z)``, ``z = T^-1 [v, w]``.

    ``e_x = c dx + s dy``, ``e_y = -s dx + c dy``, ``e_theta = theta_r - theta`` (only its
    sine and cosine enter), ``v = v_r cos e_theta + k_x e_x``,
    ``omega = omega_r + v_r (k_y e_y + k_theta sin e_theta)``. ``q`` (..., 3), ``row``
    (..., 5) ``[x_r, y_r, theta_r, v_r, omega_r]``; both results (..., 2). The independent
    check that the package's K-law (``kanayama.kanayama_gain_matrix``) is his law.
    """
    q, row = np.asarray(q, float), np.asarray(row, float)
    k_x, k_y, k_th = (float(g) for g in gains)
    dx, dy = row[..., 0] - q[..., 0], row[..., 1] - q[..., 1]
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    e_x, e_y = c * dx + s * dy, -s * dx + c * dy
    e_th = row[..., 2] - q[..., 2]
    v_r, w_r = row[..., 3], row[..., 4]
    v = v_r * np.cos(e_th) + k_x * e_x
    w = w_r + v_r * (k_y * e_y + k_th * np.sin(e_th))
    r, base = robot.wheel_radius, robot.wheel_base
    z = np.stack([(v + 0.5 * base * w) / r, (v - 0.5 * base * w) / r], axis=-1)
    umax = robot.max_wheel_speed
    if saturation == "clip":
        return np.clip(z, -umax, umax), z
    return z / np.maximum(1.0, np.max(np.abs(z), axis=-1, keepdims=True) / umax), z


def kanayama_circle():
    """
    Return ``(scenario, problem, K)``: the suite's circle, 20 s from an offset start.

    Kanayama's problem (its features, the twist feed-forward) and 0.3 times its textbook
    gain: a moderate loop, not a chaotic one, for gradient checks of the plant effects.
    """
    from ddmr_lti_controller.kanayama import (kanayama_gain_matrix, kanayama_problem,
                                              textbook_gains_of)
    from ddmr_lti_controller.rollout import Problem
    from ddmr_lti_controller.scenario import load_scenario

    sc = load_scenario(os.path.join(SUITE, "circle.yaml")).with_changes(
        duration=20.0, initial_pose=(-0.45, -0.5, 0.2))
    pb = kanayama_problem(Problem.from_scenario(sc))
    return sc, pb, 0.3 * kanayama_gain_matrix(textbook_gains_of(pb), pb.robot)


def central_differences(pb, K, plant=None):
    """``dJ/dK`` of the compiled loop by central differences, entry by entry."""
    from ddmr_lti_controller import kernel

    fd = np.zeros_like(K)
    for i in range(2):
        for j in range(K.shape[1]):
            d = 1e-6 * max(1.0, abs(K[i, j]))
            step = np.zeros_like(K)
            step[i, j] = d
            fd[i, j] = (kernel.value_and_grad(pb, K + step, plant=plant)[0][0]
                        - kernel.value_and_grad(pb, K - step, plant=plant)[0][0]) / (2 * d)
    return fd


def relative_gradient_error(pb, K, plant=None):
    """``max |dJ/dK - central differences| / max |dJ/dK|`` of the compiled loop."""
    from ddmr_lti_controller import kernel

    _, G = kernel.value_and_grad(pb, K, plant=plant)
    return np.max(np.abs(central_differences(pb, K, plant) - G[0])) / np.max(np.abs(G[0]))
