r"""
The vectorised NumPy adjoint: the test oracle of the compiled kernel.

A second derivation of the loop, its cost and its exact gradient, written independently
of :mod:`ddmr_lti_controller.step_model`: whole-batch NumPy arrays, the arc's Jacobians
in matrix form and the backward pass of the discrete costate (the paper's (16) and (18)),

.. math::

    \lambda_N = (w_N Q + P) e_N, \quad g_k = S_k^T B_k^T \lambda_{k+1}, \quad
    \lambda_k = w_k Q e_k + A_k^T \lambda_{k+1} + D_k^T K^T g_k, \quad
    \frac{\partial J}{\partial K} = \sum_k g_k \phi_k^T.

The package runs the kernel; the tests (and ``bench/bench_scale.py``) hold it to this.
"""
from __future__ import annotations

import numpy as np

from ddmr_lti_controller.model import SATURATION_MODES
from ddmr_lti_controller.rollout import Plant, as_batch, total_noise

_SERIES_THRESHOLD = 1e-2


# --------------------------------------------------------------------------- the model

def wrap_angle(angle):
    """Wrap angles [rad] to (-pi, pi], leaving those inside unchanged."""
    angle = np.asarray(angle, dtype=float)
    wrapped = np.mod(angle + np.pi, 2.0 * np.pi) - np.pi
    inside = (angle > -np.pi) & (angle <= np.pi)
    return np.where(inside, angle, np.where(wrapped == -np.pi, np.pi, wrapped))


def saturate_with_jacobian(u, max_wheel_speed: float, mode: str = "clip", jacobian: bool = True):
    """
    Apply the constraint (2), ``clip`` or ``scale``; give its Jacobian (..., 2, 2).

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


# --------------------------------------------------------------------------- feature maps

#: The nodes [m/s] of the speed schedule of ``tracking_error_scheduled``: -0.16 m/s and
#: on every 0.01 m/s.
SCHEDULE_FIRST, SCHEDULE_STEP = -0.16, 0.01
SCHEDULE = SCHEDULE_FIRST + SCHEDULE_STEP * np.arange(33)


def tracking_errors(q, reference):
    """Return ``(e_x, e_y, e_theta)`` in the robot's frame for poses and reference rows."""
    q = np.asarray(q, dtype=float)
    reference = np.asarray(reference, dtype=float)
    dx = reference[..., 0] - q[..., 0]
    dy = reference[..., 1] - q[..., 1]
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(reference[..., 2] - q[..., 2])


def feature_value_and_jacobian(features, q, reference):
    """``phi`` (..., m) and ``dphi/dq`` (..., m, 3) of a :class:`Features`, vectorised."""
    q = np.asarray(q, dtype=float)
    kind, index = features.kind, features.observed_index
    if kind in ("pose", "pose_affine"):
        phi = q[..., index]
        jac = np.eye(3)[index]
        if kind == "pose_affine":
            phi = np.concatenate([phi, np.ones(q.shape[:-1] + (1,))], axis=-1)
            jac = np.vstack([jac, np.zeros((1, 3))])
        return phi, np.broadcast_to(jac, q.shape[:-1] + jac.shape)
    reference = np.asarray(reference, dtype=float)
    e_x, e_y, e_th = tracking_errors(q, reference)
    kan = kind == "tracking_error_kanayama"
    shape = np.broadcast_shapes(e_x.shape, q.shape[:-1])
    phi = np.empty(shape + (6 if kan else 3,))
    phi[..., 0], phi[..., 1], phi[..., 2] = e_x, e_y, e_th
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    jac = np.zeros(shape + (6 if kan else 3, 3))
    jac[..., 0, 0], jac[..., 0, 1], jac[..., 0, 2] = -c, -s, e_y
    jac[..., 1, 0], jac[..., 1, 1], jac[..., 1, 2] = s, -c, -e_x
    jac[..., 2, 2] = -1.0
    if kan:
        v_r = reference[..., 3]
        phi[..., 3] = v_r * e_y
        phi[..., 4] = v_r * np.sin(e_th)
        phi[..., 5] = v_r * (np.cos(e_th) - 1.0)
        jac[..., 3, :] = v_r[..., None] * jac[..., 1, :]
        jac[..., 4, 2] = -v_r * np.cos(e_th)
        jac[..., 5, 2] = v_r * np.sin(e_th)
    if kind == "tracking_error_scheduled":  # e times each node's hat function of v_r
        n = len(SCHEDULE)
        s_ = np.broadcast_to((reference[..., 3] - SCHEDULE_FIRST) / SCHEDULE_STEP, shape)
        j = np.clip(np.floor(s_), 0, n - 2).astype(int)
        w = np.clip(s_ - j, 0.0, 1.0)
        lam = ((np.arange(n) == j[..., None]) * (1.0 - w)[..., None]
               + (np.arange(n) == j[..., None] + 1) * w[..., None])
        phi = (lam[..., :, None] * phi[..., None, :]).reshape(shape + (3 * len(SCHEDULE),))
        jac = (lam[..., :, None, None] * jac[..., None, :, :]).reshape(
            shape + (3 * len(SCHEDULE), 3))
    return phi, jac


# --------------------------------------------------------------------------- the loop

def cost(problem, states):
    """J of (12) for each trajectory (B, N+1, 3), whole arrays: ``(B,)`` and the errors."""
    e = states - problem.reference[None]
    e[..., 2] = wrap_angle(e[..., 2])
    per_step = np.einsum("bki,i->bk", e * e, problem.Q) * problem.weights
    return 0.5 * per_step.sum(axis=1) + 0.5 * np.einsum("bi,i->b", e[:, -1] ** 2, problem.P), e


def twist(T, u, nominal):
    """``[v, omega] = T u`` (B, 2); for the nominal robot in the form of (1), r/2 (u_R + u_L)."""
    if nominal:
        return np.stack([T[:, 0, 0] * (u[:, 0] + u[:, 1]), T[:, 1, 0] * (u[:, 0] - u[:, 1])], -1)
    return np.stack([T[:, 0, 0] * u[:, 0] + T[:, 0, 1] * u[:, 1],
                     T[:, 1, 0] * u[:, 0] + T[:, 1, 1] * u[:, 1]], -1)


def simulate(problem, K, plant=None):
    """
    Roll ``u_k = sat(u_ff,k + K phi(q_k + n_k, r_k))`` forward for every gain at once.

    Returns the states (B, N+1, 3), saturated inputs (B, N, 2), raw inputs (B, N, 2) and
    the poses the law saw (B, N, 3).
    """
    K = as_batch(K, problem.features)
    B, N = K.shape[0], problem.n_steps
    plant = Plant.of_batch(plant, B)
    robot, h = problem.robot, problem.h
    nominal = plant.wheel_to_twist is None
    T = np.broadcast_to(robot.wheel_to_twist, (B, 2, 2)) if nominal else plant.wheel_to_twist
    noise = total_noise(None, plant, B, N)
    states = np.empty((B, N + 1, 3))
    inputs, raw, seen = np.empty((B, N, 2)), np.empty((B, N, 2)), np.empty((B, N, 3))
    states[:, 0] = problem.q0 if plant.q0 is None else plant.q0
    rows = problem.reference_rows
    tau = (np.zeros(B) if plant.actuation_latency is None
           else np.broadcast_to(np.asarray(plant.actuation_latency, float), (B,)))
    u_before = np.zeros((B, 2))  # the command in force before the first: none
    slip = (np.ones((B, N, 2)) if plant.wheel_slip is None
            else np.broadcast_to(np.asarray(plant.wheel_slip, float), (B, N, 2)))
    for k in range(N):
        s = states[:, k] if noise is None else states[:, k] + noise[:, k]
        seen[:, k] = s
        phi, _ = feature_value_and_jacobian(problem.features, s, rows[k])
        z = K[:, :, 0] * phi[:, 0:1]  # K phi summed over the features in their order
        for j in range(1, K.shape[2]):
            z = z + K[:, :, j] * phi[:, j:j + 1]
        z = z + problem.u_ff[k]
        raw[:, k] = z
        u, _ = saturate_with_jacobian(z, robot.max_wheel_speed, problem.saturation, False)
        inputs[:, k] = u
        vw = twist(T, slip[:, k] * u, nominal)  # the wheels turn at f_k u (slip)
        if plant.actuation_latency is None:
            states[:, k + 1] = arc_step(states[:, k], vw[:, 0], vw[:, 1], h)
        else:  # the previous command for tau, then this one for h - tau
            vw_before = twist(T, slip[:, k] * u_before, nominal)
            mid = arc_step(states[:, k], vw_before[:, 0], vw_before[:, 1], tau)
            states[:, k + 1] = arc_step(mid, vw[:, 0], vw[:, 1], h - tau)
            u_before = u
    return states, inputs, raw, seen


def numpy_value_and_grad(problem, K, plant=None):
    """
    J (B,) and ``dJ/dK`` (B, 2, m) by the vectorised discrete adjoint (module docstring).

    The same arguments and results as :func:`ddmr_lti_controller.kernel.value_and_grad`
    (latency and slip: the rollout only, :func:`simulate`; their gradient is checked by
    finite differences).
    """
    K = as_batch(K, problem.features)
    B, N, m = K.shape[0], problem.n_steps, K.shape[2]
    plant = Plant.of_batch(plant, B)
    if plant.actuation_latency is not None or plant.wheel_slip is not None:
        raise NotImplementedError("the oracle's adjoint has no latency or slip")
    robot, h = problem.robot, problem.h
    T = (np.broadcast_to(robot.wheel_to_twist, (B, 2, 2)) if plant.wheel_to_twist is None
         else plant.wheel_to_twist)
    states, inputs, raw, seen = simulate(problem, K, plant)
    J, e = cost(problem, states)
    rows = problem.reference_rows[None, :-1]
    phi, D = feature_value_and_jacobian(problem.features, seen, rows)  # (B, N, m), (B,N,m,3)
    _, S = saturate_with_jacobian(raw, robot.max_wheel_speed, problem.saturation)  # (B,N,2,2)
    vw = np.einsum("bij,bkj->bki", T, inputs)
    _, A, Btw = arc_step_with_jacobians(states[:, :-1], vw[..., 0], vw[..., 1], h)
    Bu = np.einsum("bkij,bjl->bkil", Btw, T)  # d q_{k+1} / d u_k
    C = np.einsum("bkij,bkjl->bkil", Bu, S)  # d q_{k+1} / d z_k
    Qw = problem.weights[None, :, None] * problem.Q[None, None, :] * e  # dL_k/dq_k
    lam = Qw[:, N] + problem.P * e[:, N]
    grad = np.zeros((B, 2, m))
    for k in range(N - 1, -1, -1):
        g = np.einsum("bij,bi->bj", C[:, k], lam)  # g_k = C_k^T lambda_{k+1}
        grad += g[:, :, None] * phi[:, k, None, :]
        KD = np.einsum("bij,bjl->bil", K, D[:, k])  # dz/dq = K D_k
        lam = (Qw[:, k] + np.einsum("bij,bi->bj", A[:, k], lam)
               + np.einsum("bij,bi->bj", KD, g))
    return J, grad
