r"""
Feed-forward: the wheel speeds ``u_ff`` of the reference, added before saturation.

The law is ``u_k = sat(u_ff,k + K phi(q_k, r_k))``; ``u_ff`` depends on the reference
only, never on the robot, so it changes nothing in the gradient of J with respect to K.

``none``
    ``u_ff = 0``: the paper's law (the default of the maps on the absolute pose).
``twist``
    The reference's own twist at ``t_k``, ``u_ff = T^{-1} [v_r(t_k), omega_r(t_k)]``
    (what Kanayama's law feeds forward).
``arc`` (the default of the tracking-error maps)
    The wheel speeds of the exact arc that takes ``q_d(t_k)`` to ``q_d(t_{k+1})`` in one
    period ``h``: with ``Delta theta = theta_d(t_{k+1}) - theta_d(t_k)`` (continuous
    heading),

    .. math::

        \omega = \frac{\Delta\theta}{h}, \qquad
        v = \frac{\Delta p \cdot [\cos m, \sin m]}{h\,\sigma(\omega h)}, \qquad
        m = \theta_d(t_k) + \frac{\omega h}{2},

    the arc of :func:`model.arc_step`, whose chord points along ``m``. Where the reference
    is an arc over each period (a line, a circle, a point) a robot that starts on it stays
    on it exactly; elsewhere ``v`` is the least-squares fit of the chord to ``Delta p``.
"""
from __future__ import annotations

import numpy as np

from . import model

FEEDFORWARD_MODES = ("none", "twist", "arc")
#: Below this ``|sigma(omega h)|`` (a turn of about 2 pi per period) the arc has no chord
#: to fit and ``v = 0``.
_MIN_SIGMA = 1e-6


def arc_twist(pose0, pose1, h: float):
    """
    Return ``(v [m/s], omega [rad/s])`` of the arc from ``pose0`` to ``pose1`` in ``h`` [s].

    Parameters
    ----------
    pose0, pose1 : array_like (..., 3)
        Poses ``[x, y, theta]`` with a continuous heading (``pose1`` after ``pose0``).
    h : float
        Duration [s].

    """
    pose0, pose1 = np.asarray(pose0, dtype=float), np.asarray(pose1, dtype=float)
    omega = (pose1[..., 2] - pose0[..., 2]) / h
    sigma, _ = model._sinc_half(omega * h)
    mid = pose0[..., 2] + 0.5 * omega * h
    along = ((pose1[..., 0] - pose0[..., 0]) * np.cos(mid)
             + (pose1[..., 1] - pose0[..., 1]) * np.sin(mid))
    ok = np.abs(sigma) > _MIN_SIGMA
    v = np.where(ok, along / (h * np.where(ok, sigma, 1.0)), 0.0)
    return v, omega


def feedforward(mode: str, reference: np.ndarray, h: float, robot) -> np.ndarray:
    """
    Return the feed-forward wheel speeds ``u_ff,k`` [rad/s], ``k = 0..N-1``, shape (N, 2).

    Parameters
    ----------
    mode : {'none', 'twist', 'arc'}
        ``none``: zero; ``twist``: the reference's own ``(v_r, omega_r)`` at ``t_k``;
        ``arc``: the constant twist whose arc joins ``q_d(t_k)`` to ``q_d(t_k+1)``.
    reference : ndarray (N+1, 5)
        Reference rows ``[x_d, y_d, theta_d, v_r, omega_r]`` at ``t_k = k h``.
    h : float
        Control period [s].
    robot : RobotParams
        Wheel radius and axle length that turn a twist into wheel speeds.

    """
    reference = np.asarray(reference, dtype=float)
    n = reference.shape[0] - 1
    if mode == "none":
        return np.zeros((n, 2))
    if mode == "twist":
        v, omega = reference[:-1, 3], reference[:-1, 4]
    elif mode == "arc":
        v, omega = arc_twist(reference[:-1, :3], reference[1:, :3], h)
    else:
        raise ValueError(f"feedforward must be one of {', '.join(FEEDFORWARD_MODES)}, got "
                         f"{mode!r}")
    return model.twist_to_wheels(v, omega, robot)
