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
not by an Euler step. All functions accept arrays with arbitrary leading batch
dimensions (``q[..., 3]``, ``u[..., 2]``) and are free of ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validation import number_problem

SATURATION_MODES = ("clip", "scale")
#: The accepted range of each robot parameter, whatever gives it (a scenario, a gains
#: file, a node parameter), so that a robot the synthesis accepts is one the nodes
#: accept: wheel radius ``r`` [m], wheel base ``l`` [m], wheel speed limit [rad/s].
ROBOT_RANGES = {"wheel_radius": (1e-4, 1.0), "wheel_base": (1e-4, 10.0),
                "max_wheel_speed": (1e-3, 1e4)}

# Below this |omega*h| [rad] the arc functions use their Taylor series, which
# avoids the cancellation in (1 - cos d)/d and its derivative.
_SERIES_THRESHOLD = 1e-2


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


def wheels_to_twist(u: np.ndarray, robot: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Body twist from wheel speeds.

    Parameters
    ----------
    u : array_like, shape (..., 2)
        ``[u_R, u_L]`` [rad/s].
    robot : RobotParams
        Wheel radius ``r`` and wheel base ``l``.

    Returns
    -------
    v, omega : ndarray, shape (...)
        Linear [m/s] and angular [rad/s] body velocity,
        ``v = r/2 (u_R + u_L)``, ``omega = r/l (u_R - u_L)``.

    """
    u = np.asarray(u, dtype=float)
    r, base = robot.wheel_radius, robot.wheel_base
    return 0.5 * r * (u[..., 0] + u[..., 1]), (r / base) * (u[..., 0] - u[..., 1])


def mismatched_wheel_to_twist(robot: RobotParams, wheel_radius_scale=(1.0, 1.0),
                              wheel_base_scale=1.0) -> np.ndarray:
    r"""
    Matrix ``T`` of a robot whose geometry differs from its nominal ``robot``.

    With right and left wheel radii ``s_R r``, ``s_L r`` and the wheel base ``b l``,

    .. math::

        v = \tfrac{r}{2}(s_R u_R + s_L u_L), \qquad
        \omega = \tfrac{r}{b l}(s_R u_R - s_L u_L).

    The controller and the motor driver know only the nominal geometry (they turn a
    twist into wheel speeds with :func:`twist_to_wheels` of ``robot``); this matrix is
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


def wheels_to_twist_by(u: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Body twist ``[v, omega] = T u`` for a plant matrix ``T`` (..., 2, 2).

    ``T`` e.g. from :func:`mismatched_wheel_to_twist`, ``u`` (..., 2) [rad/s]. Elementwise
    (no BLAS), so a rollout gives the same numbers in any batch.
    """
    u = np.asarray(u, dtype=float)
    T = np.asarray(T, dtype=float)
    return (T[..., 0, 0] * u[..., 0] + T[..., 0, 1] * u[..., 1],
            T[..., 1, 0] * u[..., 0] + T[..., 1, 1] * u[..., 1])


def twist_to_wheels(v, omega, robot: RobotParams) -> np.ndarray:
    """
    Wheel speeds ``[u_R, u_L]`` [rad/s] from a body twist (inverse of :func:`wheels_to_twist`).

    ``u_R = (v + omega l/2) / r``, ``u_L = (v - omega l/2) / r``.
    """
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    r, base = robot.wheel_radius, robot.wheel_base
    return np.stack([(v + 0.5 * base * omega) / r, (v - 0.5 * base * omega) / r], axis=-1)


def saturate(u: np.ndarray, max_wheel_speed: float, mode: str = "clip") -> np.ndarray:
    """
    Apply the wheel-speed constraint (2), ``|u_R|, |u_L| <= u_max``.

    Parameters
    ----------
    u : array_like, shape (..., 2)
        Requested wheel speeds [rad/s].
    max_wheel_speed : float
        ``u_max`` [rad/s].
    mode : {'clip', 'scale'}
        ``clip`` clips each wheel independently; ``scale`` divides both wheels by
        ``s = max(1, max_i |u_i| / u_max)``, which keeps the curvature ``omega / v``.

    Returns
    -------
    ndarray, shape (..., 2)

    """
    return saturate_with_jacobian(u, max_wheel_speed, mode, jacobian=False)[0]


def saturate_with_jacobian(u, max_wheel_speed: float, mode: str = "clip", jacobian: bool = True):
    """
    Saturation of :func:`saturate` and its Jacobian ``dsat/du`` of shape (..., 2, 2).

    The Jacobian is the almost-everywhere derivative: for ``clip`` it is
    ``diag(|u_i| < u_max)``; for ``scale`` with ``s = |u_j| / u_max > 1`` (``j`` the
    larger wheel) it is ``(u_max/|u_j|) (I - u e_j^T / u_j)``.
    """
    u = np.asarray(u, dtype=float)
    umax = float(max_wheel_speed)
    if mode == "clip":
        out = np.minimum(np.maximum(u, -umax), umax)
        if not jacobian:
            return out, None
        inside = (np.abs(u) < umax).astype(float)
        jac = np.zeros(u.shape + (2,))
        jac[..., 0, 0] = inside[..., 0]
        jac[..., 1, 1] = inside[..., 1]
        return out, jac
    if mode == "scale":
        mag = np.abs(u)
        j = np.argmax(mag, axis=-1)
        peak = np.take_along_axis(mag, j[..., None], axis=-1)[..., 0]
        over = peak > umax
        factor = np.where(over, umax / np.where(over, peak, 1.0), 1.0)
        # u * (umax / peak) can round to umax (1 + 2^-52): clip the last ulp, so that
        # |u_i| <= u_max holds exactly (the Jacobian is unchanged almost everywhere)
        out = np.clip(u * factor[..., None], -umax, umax)
        if not jacobian:
            return out, None
        eye = np.broadcast_to(np.eye(2), u.shape + (2,)).copy()
        e_j = np.zeros(u.shape)
        np.put_along_axis(e_j, j[..., None], 1.0, axis=-1)
        u_j = np.take_along_axis(u, j[..., None], axis=-1)[..., 0]
        safe_uj = np.where(over, u_j, 1.0)
        correction = u[..., :, None] * e_j[..., None, :] / safe_uj[..., None, None]
        jac_over = factor[..., None, None] * (eye - correction)
        jac = np.where(over[..., None, None], jac_over, eye)
        return out, jac
    raise ValueError(f"saturation must be one of {SATURATION_MODES}, got {mode!r}")


def _sinc_half(d: np.ndarray, derivative: bool = False):
    """
    ``sigma(d) = sin(d/2) / (d/2)`` (1 at d = 0) and optionally ``d sigma / d d``.

    ``sigma`` itself is evaluated without a branch and without cancellation.
    """
    x = 0.5 * d
    sx = np.sin(x)
    zero = x == 0.0
    sigma = (sx + zero) / (x + zero)
    if not derivative:
        return sigma, None
    return sigma, _sinc_half_derivative(x, sigma)


def _sinc_half_derivative(x: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """
    ``d sigma / d d`` at ``x = d/2`` given ``sigma``: ``(cos x - sigma) / (2 x)``.

    The closed form cancels for small ``x``; there the Taylor series
    ``-x/3 + x^3/30 - x^5/840 + x^7/45360`` (times 1/2) is used, whose truncation
    error is below 1e-19 for ``|x| < 1e-2``.
    """
    small = np.abs(x) < _SERIES_THRESHOLD
    x2 = x * x
    series = x * (-1.0 / 3.0 + x2 * (1.0 / 30.0 - x2 * (1.0 / 840.0 - x2 / 45360.0)))
    closed = (np.cos(x) - sigma) / np.where(small, 1.0, x)
    return 0.5 * np.where(small, series, closed)


def arc_step(q: np.ndarray, v, omega, h: float) -> np.ndarray:
    r"""
    Exact pose after moving with constant twist ``(v, omega)`` for ``h`` seconds.

    Integrating ``x' = v cos(theta)``, ``y' = v sin(theta)``, ``theta' = omega``
    exactly, the displacement is the chord of the arc: with ``d = omega h``,

    .. math::

        \Delta p = v h \,\sigma(d)\,[\cos(\theta + d/2), \sin(\theta + d/2)],
        \qquad \sigma(d) = \frac{\sin(d/2)}{d/2},
        \qquad \Delta\theta = d,

    which equals ``(v/omega)[sin(theta+d) - sin(theta), cos(theta) - cos(theta+d)]``
    and tends to the straight line ``v h [cos theta, sin theta]`` as ``omega -> 0``
    with no special case. ``theta`` is *not* wrapped, so the heading stays continuous.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Pose ``[x, y, theta]`` ([m], [m], [rad]).
    v, omega : array_like, shape (...)
        Linear [m/s] and angular [rad/s] velocity.
    h : float
        Duration [s].

    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    d = np.asarray(omega, dtype=float) * h
    sigma, _ = _sinc_half(d)
    chord = v * h * sigma  # [m]
    mid = q[..., 2] + 0.5 * d  # heading of the chord [rad]
    batch = q.shape[:-1]
    if not (d.shape == batch and v.shape == batch):
        batch = np.broadcast_shapes(batch, v.shape, d.shape)
    out = np.empty(batch + (3,))
    out[..., 0] = q[..., 0] + chord * np.cos(mid)
    out[..., 1] = q[..., 1] + chord * np.sin(mid)
    out[..., 2] = q[..., 2] + d
    return out


def arc_step_into(q: np.ndarray, v: np.ndarray, omega: np.ndarray, h: float,
                  out: np.ndarray, parts=None) -> np.ndarray:
    """
    :func:`arc_step` for a batch of poses ``q`` (B, 3), written into ``out`` (B, 3).

    The same arithmetic as :func:`arc_step` (bit for bit), with no shape handling:
    the inner step of the rollout loop. ``parts``, three (B,) arrays, receives
    ``sigma(d)``, ``cos m`` and ``sin m`` (``m`` the chord's heading), which
    :func:`arc_jacobians` reuses instead of evaluating them again.
    """
    d = omega * h
    x = 0.5 * d
    zero = x == 0.0
    mid = q[:, 2] + x  # heading of the chord [rad]
    if parts is None:
        sigma, cm, sm = (np.sin(x) + zero) / (x + zero), np.cos(mid), np.sin(mid)
    else:
        sigma, cm, sm = parts
        np.divide(np.sin(x) + zero, x + zero, out=sigma)
        np.cos(mid, out=cm)
        np.sin(mid, out=sm)
    chord = v * h * sigma  # [m]
    out[:, 0] = q[:, 0] + chord * cm
    out[:, 1] = q[:, 1] + chord * sm
    out[:, 2] = q[:, 2] + d
    return out


def arc_jacobians(theta, v, omega, h: float, parts=None):
    """
    Jacobians of :func:`arc_step` at many steps, component-major.

    Parameters
    ----------
    theta, v, omega : ndarray, same shape S
        Heading [rad] at the step and the twist [m/s], [rad/s] held over it.
    h : float
        Duration [s].
    parts : tuple of three ndarrays of shape S, optional
        ``sigma(d)``, ``cos m``, ``sin m`` as :func:`arc_step_into` wrote them during
        the rollout (then ``theta`` is not used); computed here when None.

    Returns
    -------
    a : ndarray (2, *S)
        ``a02 = dx'/dtheta = -L sin m`` and ``a12 = dy'/dtheta = L cos m`` (the rest of
        ``dq'/dq`` is the identity).
    Btw : ndarray (3, 2, *S)
        ``d q' / d [v, omega]`` as in :func:`arc_step_with_jacobians`.

    """
    d = omega * h
    if parts is None:
        sigma, dsigma = _sinc_half(d, derivative=True)
        mid = theta + 0.5 * d
        cm, sm = np.cos(mid), np.sin(mid)
    else:
        sigma, cm, sm = parts
        dsigma = _sinc_half_derivative(0.5 * d, sigma)
    chord = v * h * sigma
    a = np.empty((2,) + np.shape(d))
    dx = np.multiply(chord, cm, out=a[1])
    dy = np.multiply(chord, sm)
    np.negative(dy, out=a[0])
    Btw = np.empty((3, 2) + np.shape(d))
    hs = h * sigma
    np.multiply(hs, cm, out=Btw[0, 0])
    np.multiply(hs, sm, out=Btw[1, 0])
    dchord = v * h * h * dsigma  # d chord / d omega
    np.subtract(dchord * cm, (0.5 * h) * dy, out=Btw[0, 1])
    np.add(dchord * sm, (0.5 * h) * dx, out=Btw[1, 1])
    Btw[2, 0] = 0.0
    Btw[2, 1] = h
    return a, Btw


def arc_step_with_jacobians(q, v, omega, h: float, jacobians: bool = True):
    """
    :func:`arc_step` and its Jacobians with respect to the pose and the twist.

    With ``L = v h sigma(d)`` the chord length and ``m = theta + d/2``:
    ``dx'/dtheta = -L sin m``, ``dy'/dtheta = L cos m``;
    ``d(x', y')/dv = h sigma [cos m, sin m]``;
    ``d(x', y')/domega = v h^2 sigma'(d) [cos m, sin m] + (h/2) L [-sin m, cos m]``,
    ``dtheta'/domega = h``.

    Returns
    -------
    q_next : ndarray, shape (..., 3)
    A : ndarray, shape (..., 3, 3)
        ``d q_next / d q``.
    B : ndarray, shape (..., 3, 2)
        ``d q_next / d [v, omega]``.
    (``A`` and ``B`` are ``None`` when ``jacobians`` is false.)

    """
    if not jacobians:
        return arc_step(q, v, omega, h), None, None
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    d = np.asarray(omega, dtype=float) * h
    sigma, dsigma = _sinc_half(d, derivative=True)
    chord = v * h * sigma
    mid = q[..., 2] + 0.5 * d
    cm, sm = np.cos(mid), np.sin(mid)
    dx, dy = chord * cm, chord * sm
    q_next = np.stack(np.broadcast_arrays(q[..., 0] + dx, q[..., 1] + dy, q[..., 2] + d), axis=-1)
    batch = q_next.shape[:-1]
    A = np.broadcast_to(np.eye(3), batch + (3, 3)).copy()
    A[..., 0, 2] = -dy
    A[..., 1, 2] = dx
    B = np.zeros(batch + (3, 2))
    B[..., 0, 0] = h * sigma * cm
    B[..., 1, 0] = h * sigma * sm
    dchord = v * h * h * dsigma  # d chord / d omega
    B[..., 0, 1] = dchord * cm - 0.5 * h * dy
    B[..., 1, 1] = dchord * sm + 0.5 * h * dx
    B[..., 2, 1] = h
    return q_next, A, B


def step(q, u, robot: RobotParams, h: float, plant: np.ndarray | None = None) -> np.ndarray:
    """
    Advance the pose by one control period with wheel speeds ``u`` held constant.

    ``u`` must already be saturated; this is the plant, shared by the offline
    rollout and the simulator node. ``plant`` (2, 2) is the wheel-to-twist matrix of a
    robot that differs from ``robot`` (:func:`mismatched_wheel_to_twist`); None: ``robot``.
    """
    v, w = wheels_to_twist(u, robot) if plant is None else wheels_to_twist_by(u, plant)
    return arc_step(q, v, w, h)


def wrap_angle(angle):
    """
    Wrap an angle [rad] to the half-open interval (-pi, pi].

    An angle already in it is returned unchanged, bit for bit (shifting it by pi and back
    would round a small angle to a multiple of ulp(pi) ~ 4e-16); only the others are
    shifted by a multiple of 2 pi.
    """
    angle = np.asarray(angle, dtype=float)
    inside = (angle > -np.pi) & (angle <= np.pi)
    if inside.all():
        return angle.copy()
    wrapped = np.mod(angle + np.pi, 2.0 * np.pi) - np.pi
    return np.where(inside, angle, np.where(wrapped == -np.pi, np.pi, wrapped))


def unwrap_heading(previous: float, measured: float) -> float:
    """
    Continuous heading [rad] nearest to ``previous`` that equals ``measured`` mod 2 pi.

    Used by the controller to turn the yaw of an odometry quaternion, which lives in
    (-pi, pi], into the continuous heading that the feedback features expect.
    """
    return float(previous + wrap_angle(measured - previous))


def yaw_from_quaternion(x, y, z, w):
    """Yaw [rad] (rotation about +z, REP 103) of a unit quaternion (scalars or arrays)."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """Return the unit quaternion ``(x, y, z, w)`` of a rotation by ``yaw`` [rad] about +z."""
    return (0.0, 0.0, float(np.sin(0.5 * yaw)), float(np.cos(0.5 * yaw)))
