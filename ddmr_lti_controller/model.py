r"""
Differential-drive kinematics shared by the synthesis, the controller and the simulator.

This module is the single definition of the robot model (Sec. II of the paper):

.. math::

    \dot q = \frac{r}{2} G(q) u, \qquad
    G(q) = \begin{bmatrix} \cos\theta & \cos\theta \\
                            \sin\theta & \sin\theta \\
                            2/l & -2/l \end{bmatrix}   \qquad (1)

with the state ``q = [x, y, theta]`` ([m], [m], [rad]) and the input
``u = [u_R, u_L]`` (right and left wheel angular velocity [rad/s]). Equivalently
the body twist is

.. math::  v = \tfrac{r}{2}(u_R + u_L), \qquad \omega = \tfrac{r}{l}(u_R - u_L).

The input is held constant over each control period ``h`` (zero-order hold),
and the state is advanced by the *exact* unicycle arc for constant ``(v, omega)``,
not by an Euler step. This module holds the robot's parameters and their ranges; the
rules of one period (arc, saturation, wheel maps, features, feed-forward) are the
functions of :mod:`ddmr_lti_controller.step_model`. Free of ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .step_model import wrap
from .validation import number_problem

SATURATION_MODES = ("clip", "scale")
#: The accepted range of each robot parameter, whatever gives it (a scenario, a gains
#: file, a node parameter), so that a robot the synthesis accepts is one the nodes
#: accept: wheel radius ``r`` [m], wheel base ``l`` [m], wheel speed limit [rad/s].
ROBOT_RANGES = {"wheel_radius": (1e-4, 1.0), "wheel_base": (1e-4, 10.0),
                "max_wheel_speed": (1e-3, 1e4)}


def robot_problems(values: dict) -> dict:
    """
    Return ``{name: reason}`` for the robot parameters in ``values`` out of range.

    The ranges are :data:`ROBOT_RANGES`; only the names present are checked.
    """
    problems = {}
    for name, (low, high) in ROBOT_RANGES.items():
        if name in values:
            problem = number_problem(values[name], low=low, high=high)
            if problem is not None:
                problems[name] = problem
    return problems


@dataclass(frozen=True)
class RobotParams:
    """
    Geometry and actuator limits of a differential-drive robot.

    Attributes
    ----------
    wheel_radius : float
        Wheel radius ``r`` [m] (e-puck: 0.0205).
    wheel_base : float
        Distance ``l`` between the wheels [m] (e-puck: 0.052).
    max_wheel_speed : float
        Wheel speed limit ``u_max`` [rad/s] of constraint (2) (e-puck: 7.0).

    """

    wheel_radius: float = 0.0205
    wheel_base: float = 0.052
    max_wheel_speed: float = 7.0

    def __post_init__(self):
        for name, problem in robot_problems(self.__dict__).items():
            raise ValueError(f"{name} {problem}")

    @property
    def wheel_to_twist(self) -> np.ndarray:
        """Matrix ``T`` with ``[v, omega] = T @ [u_R, u_L]``."""
        r, base = self.wheel_radius, self.wheel_base
        return np.array([[r / 2.0, r / 2.0], [r / base, -r / base]])


def mismatched_wheel_to_twist(robot: RobotParams, wheel_radius_scale=(1.0, 1.0),
                              wheel_base_scale=1.0) -> np.ndarray:
    r"""
    Matrix ``T`` of a robot whose geometry differs from its nominal ``robot``.

    With right and left wheel radii ``s_R r``, ``s_L r`` and the wheel base ``b l``,

    .. math::

        v = \tfrac{r}{2}(s_R u_R + s_L u_L), \qquad
        \omega = \tfrac{r}{b l}(s_R u_R - s_L u_L).

    The controller and the motor driver know only the nominal geometry (they turn a
    twist into wheel speeds with ``robot``'s); this matrix is
    how the real robot then moves. Scales broadcast: ``wheel_radius_scale`` (..., 2)
    ``[s_R, s_L]`` and ``wheel_base_scale`` (...) give ``T`` (..., 2, 2).
    """
    s = np.asarray(wheel_radius_scale, dtype=float)
    b = np.asarray(wheel_base_scale, dtype=float)
    if np.any(~(s > 0.0)) or np.any(~(b > 0.0)):
        raise ValueError("wheel_radius_scale and wheel_base_scale must be > 0 and finite")
    r, base = robot.wheel_radius, robot.wheel_base
    shape = np.broadcast_shapes(s.shape[:-1], b.shape)
    T = np.empty(shape + (2, 2))
    T[..., 0, 0] = 0.5 * r * s[..., 0]
    T[..., 0, 1] = 0.5 * r * s[..., 1]
    T[..., 1, 0] = r * s[..., 0] / (base * b)
    T[..., 1, 1] = -r * s[..., 1] / (base * b)
    return T


def unwrap_heading(previous: float, measured: float) -> float:
    """
    Continuous heading [rad] nearest to ``previous`` that equals ``measured`` mod 2 pi.

    Used by the controller to turn the yaw of an odometry quaternion, which lives in
    (-pi, pi], into the continuous heading that the feedback features expect.
    """
    return float(previous + wrap(float(measured) - float(previous)))


def yaw_from_quaternion(x, y, z, w):
    """Yaw [rad] (rotation about +z, REP 103) of a unit quaternion (scalars or arrays)."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """Return the unit quaternion ``(x, y, z, w)`` of a rotation by ``yaw`` [rad] about +z."""
    return (0.0, 0.0, float(np.sin(0.5 * yaw)), float(np.cos(0.5 * yaw)))
