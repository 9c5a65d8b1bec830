r"""
Feed-forward: the wheel speeds ``u_ff`` of the reference, added before saturation.

The law is ``u_k = sat(u_ff,k + K phi(q_k, r_k))``; ``u_ff`` depends on the reference
only, never on the robot, so it changes nothing in the gradient of J with respect to K.

``none``
    ``u_ff = 0``: the paper's law (the default of the maps on the absolute pose).
``twist``
    The reference row's twist at ``t_k``, ``u_ff = T^{-1} [v_r, omega_r]`` (what
    Kanayama's law feeds forward).
``arc`` (the default of the tracking-error maps)
    The wheel speeds of the exact arc that takes ``q_d(t_k)`` to ``q_d(t_{k+1})`` in one
    period ``h``: with ``Delta theta = theta_d(t_{k+1}) - theta_d(t_k)`` (continuous
    heading),

    .. math::

        \omega = \frac{\Delta\theta}{h}, \qquad
        v = \frac{\Delta p \cdot [\cos m, \sin m]}{h\,\sigma(\omega h)}, \qquad
        m = \theta_d(t_k) + \frac{\omega h}{2},

    the arc of :func:`step_model.arc_step`, whose chord points along ``m``. Where the
    reference is an arc over each period (a line, a circle, a point) a robot that starts on
    it stays on it exactly; elsewhere ``v`` is the least-squares fit of the chord to
    ``Delta p``.

The row's ``(v_r, omega_r)`` is *defined* as that arc's twist, for every source of the
reference (:mod:`ddmr_lti_controller.reference`, :class:`rollout.Problem`), so ``twist``
and ``arc`` give the same wheel speeds: the two names are kept because they name two
laws' conventions (Kanayama's and the tracking-error maps'), not two numbers.
"""
from __future__ import annotations

import numpy as np

from . import step_model as sm

FEEDFORWARD_MODES = ("none", "twist", "arc")


def row_feedforward(mode: str, row, robot) -> tuple:
    """
    Return ``u_ff`` ``(u_R, u_L)`` [rad/s] of one reference row: ``T^-1 [v_r, omega_r]``.

    Zero for ``none`` (the map on the absolute pose may then be given no row at all);
    ``twist`` and ``arc`` are the same numbers (module docstring). What the controller
    adds to ``K phi`` each period.
    """
    if mode == "none":
        return 0.0, 0.0
    return sm.twist_to_wheels(float(row[3]), float(row[4]), robot.wheel_radius,
                              robot.wheel_base)


def twists_to_wheels(v, omega, robot) -> np.ndarray:
    """Wheel speeds (..., 2) [rad/s] of twists (:func:`step_model.twist_to_wheels`)."""
    v, omega = np.broadcast_arrays(np.asarray(v, float), np.asarray(omega, float))
    r, base = robot.wheel_radius, robot.wheel_base
    out = [sm.twist_to_wheels(float(a), float(b), r, base)
           for a, b in zip(v.ravel(), omega.ravel())]
    return np.array(out, dtype=float).reshape(v.shape + (2,))


def feedforward(mode: str, reference: np.ndarray, robot) -> np.ndarray:
    """
    Return the feed-forward wheel speeds ``u_ff,k`` [rad/s], ``k = 0..N-1``, shape (N, 2).

    Parameters
    ----------
    mode : {'none', 'twist', 'arc'}
        ``none``: zero; ``twist`` and ``arc``: ``T^-1 [v_r, omega_r]`` of the rows.
    reference : ndarray (N+1, 5)
        Reference rows ``[x_d, y_d, theta_d, v_r, omega_r]`` at ``t_k = k h``, whose twist
        is the arc's from ``q_d(t_k)`` to ``q_d(t_k+1)`` (:class:`rollout.Problem`).
    robot : RobotParams
        Wheel radius and axle length that turn a twist into wheel speeds.

    """
    reference = np.asarray(reference, dtype=float)
    n = reference.shape[0] - 1
    if mode == "none":
        return np.zeros((n, 2))
    if mode not in FEEDFORWARD_MODES:
        raise ValueError(f"feedforward must be one of {', '.join(FEEDFORWARD_MODES)}, got "
                         f"{mode!r}")
    return twists_to_wheels(reference[:-1, 3], reference[:-1, 4], robot)
