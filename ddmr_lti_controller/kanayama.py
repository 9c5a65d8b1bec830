r"""
Kanayama's tracking law (1990), its exact-adjoint tuning, and textbook gains.

The baseline the LTI law is measured against. It runs on the shared model
contract of :mod:`ddmr_lti_controller.model` (wheel speeds held over each control
period ``h``, exact arc step, saturation of the scenario's mode) and is scored by
the same discrete cost J of :func:`rollout.cost`.

Kanayama et al. (1990)
    The nonlinear tracking law in the robot frame. With the pose error
    expressed in the robot frame,

    .. math::

        e_x = \cos\theta (x_r - x) + \sin\theta (y_r - y), \qquad
        e_y = -\sin\theta (x_r - x) + \cos\theta (y_r - y), \qquad
        e_\theta = \mathrm{wrap}(\theta_r - \theta),

    the twist is

    .. math::

        v = v_r \cos e_\theta + k_x e_x, \qquad
        \omega = \omega_r + v_r (k_y e_y + k_\theta \sin e_\theta),

    mapped to wheels by :func:`model.twist_to_wheels` and saturated by
    :func:`model.saturate`: ``u = sat(T^{-1} [v, omega])``. Units: ``k_x``
    [1/s], ``k_y`` [1/m^2], ``k_theta`` [1/m]. Linearised about the reference
    with ``omega_r = 0`` the lateral error obeys
    ``e_y'' + v_r k_theta e_y' + v_r^2 k_y e_y = 0``: natural frequency
    ``a = v_r sqrt(k_y)``, damping ``zeta = k_theta / (2 sqrt(k_y))``.

As one constant gain
    With the twist feed-forward ``u_ff = T^{-1} [v_r, omega_r]`` and the features
    ``tracking_error_kanayama`` (:mod:`ddmr_lti_controller.features`),
    ``phi = [e_x, e_y, e_theta, v_r e_y, v_r sin e_theta, v_r (cos e_theta - 1)]``,
    the law is ``u = T^{-1} [v_r, omega_r] + T^{-1} G phi`` with

    .. math::

        G = \begin{bmatrix} k_x & 0 & 0 & 0 & 0 & 1 \\
                             0 & 0 & 0 & k_y & k_\theta & 0 \end{bmatrix},

    since ``v_r cos e_theta = v_r + v_r (cos e_theta - 1)``: Kanayama's law is the gain
    ``K = T^{-1} G`` of that map (:func:`kanayama_gain_matrix`, and back:
    :func:`kanayama_gains_from_matrix`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import model
from .features import tracking_errors
from .rollout import (Problem, Rollout, closed_loop, cost, final_position_error,
                      position_error_integral, step_jacobians, tracking_error)

GAIN_NAMES = ("k_x", "k_y", "k_theta")
GAIN_UNITS = ("1/s", "1/m^2", "1/m")


# --------------------------------------------------------------------------- Kanayama law

def kanayama_gain_matrix(gains, robot: model.RobotParams) -> np.ndarray:
    """
    Return Kanayama's law as the gain K (2x6) of the features ``tracking_error_kanayama``.

    ``K = T^{-1} G`` of the module docstring; with the ``twist`` feed-forward the LTI law
    ``sat(u_ff + K phi)`` is then Kanayama's law exactly.

    Parameters
    ----------
    gains : array_like (3,)
        ``(k_x [1/s], k_y [1/m^2], k_theta [1/m])``.
    robot : RobotParams
        Wheel radius and base of ``T``.

    """
    k_x, k_y, k_th = (float(g) for g in np.asarray(gains, dtype=float).reshape(3))
    G = np.array([[k_x, 0.0, 0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, k_y, k_th, 0.0]])
    return np.linalg.inv(robot.wheel_to_twist) @ G


def kanayama_gains_from_matrix(K, robot: model.RobotParams, rtol: float = 1e-9) -> np.ndarray:
    """
    Return ``(k_x, k_y, k_theta)`` of a K (2x6) that is Kanayama's law, the inverse map.

    Raises
    ------
    ValueError
        If ``T K`` is not of the form ``G`` of the module docstring (to ``rtol`` of its
        largest entry), i.e. K is no Kanayama law.

    """
    G = robot.wheel_to_twist @ np.asarray(K, dtype=float).reshape(2, 6)
    k_x, k_y, k_th = G[0, 0], G[1, 3], G[1, 4]
    expected = kanayama_gain_matrix([k_x, k_y, k_th], robot)
    scale = max(1.0, float(np.max(np.abs(K))))
    if not np.allclose(K, expected, rtol=0.0, atol=rtol * scale):
        raise ValueError(f"K is not Kanayama's law: T K = {G.round(12).tolist()} is not "
                         "[[k_x, 0, 0, 0, 0, 1], [0, 0, 0, k_y, k_theta, 0]]")
    return np.array([k_x, k_y, k_th])


def linearised_kanayama_matrix(gains, v_r: float, robot: model.RobotParams) -> np.ndarray:
    """
    Return Kanayama's law linearised at speed ``v_r`` as the K (2x3) of ``tracking_error``.

    ``v - v_r = k_x e_x``, ``omega - omega_r = v_r (k_y e_y + k_theta e_theta)``: the
    start of the synthesis on the plain tracking error.

    Parameters
    ----------
    gains : array_like (3,)
        ``(k_x, k_y, k_theta)``.
    v_r : float
        Reference speed [m/s] of the linearisation.
    robot : RobotParams
        Wheel radius and axle length (``K = T^-1 G``, ``T`` wheels to twist).

    """
    k_x, k_y, k_th = (float(g) for g in np.asarray(gains, dtype=float).reshape(3))
    G = np.array([[k_x, 0.0, 0.0], [0.0, v_r * k_y, v_r * k_th]])
    return np.linalg.inv(robot.wheel_to_twist) @ G


def kanayama_errors(q, q_ref):
    """
    Return the pose error in the robot frame, ``(e_x, e_y, e_theta)`` [m, m, rad].

    The one definition is :func:`features.tracking_errors`: ``e_x = cos th dx + sin th dy``,
    ``e_y = -sin th dx + cos th dy`` with ``dx = x_r - x``, ``dy = y_r - y``, and
    ``e_theta = wrap(th_r - th)`` in (-pi, pi].
    """
    return tracking_errors(q, q_ref)


def _split_gains(gains):
    gains = np.asarray(gains, dtype=float)
    if gains.shape[-1:] != (3,):
        raise ValueError(f"gains must have shape (..., 3) = (k_x, k_y, k_theta), "
                         f"got {gains.shape}")
    return gains[..., 0], gains[..., 1], gains[..., 2]


def kanayama_twist(q, q_ref, v_r, w_r, gains):
    r"""
    Kanayama et al. (1990) tracking twist, vectorised over leading dimensions.

    .. math::

        v = v_r \cos e_\theta + k_x e_x, \qquad
        \omega = \omega_r + v_r (k_y e_y + k_\theta \sin e_\theta)

    with the robot-frame errors of :func:`kanayama_errors`.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Robot pose ``[x, y, theta]`` [m, m, rad] (heading continuous or wrapped).
    q_ref : array_like, shape (..., 3)
        Reference pose ``q^d(t)``.
    v_r, w_r : array_like, shape (...)
        Feed-forward twist of the reference [m/s], [rad/s] (:meth:`Trajectory.twist`).
    gains : array_like, shape (..., 3)
        ``(k_x [1/s], k_y [1/m^2], k_theta [1/m])``; all broadcast together.

    Returns
    -------
    v, omega : ndarray, shape (...)
        Commanded linear [m/s] and angular [rad/s] velocity (before saturation).

    """
    e_x, e_y, e_th = kanayama_errors(q, q_ref)
    k_x, k_y, k_th = _split_gains(gains)
    v_r = np.asarray(v_r, dtype=float)
    w_r = np.asarray(w_r, dtype=float)
    v = v_r * np.cos(e_th) + k_x * e_x  # [m/s]
    w = w_r + v_r * (k_y * e_y + k_th * np.sin(e_th))  # [rad/s]
    return v, w


def kanayama_wheels(q, q_ref, v_r, w_r, gains, robot: model.RobotParams, saturation: str = "clip"):
    """
    Saturated wheel speeds of the Kanayama law, ``u = sat(T^{-1} [v, omega])``.

    This is the function the ROS controller node calls each control period.

    Parameters
    ----------
    q, q_ref, v_r, w_r, gains
        As in :func:`kanayama_twist` (scalars/1-D for a single robot).
    robot : RobotParams
        Wheel geometry and the wheel speed limit ``u_max``.
    saturation : {'clip', 'scale'}
        Mode of :func:`model.saturate`.

    Returns
    -------
    ndarray, shape (..., 2)
        ``[u_R, u_L]`` [rad/s] with ``|u_i| <= u_max``.

    """
    v, w = kanayama_twist(q, q_ref, v_r, w_r, gains)
    return model.saturate(model.twist_to_wheels(v, w, robot), robot.max_wheel_speed, saturation)


def _kanayama_jacobians(q, q_ref, v_r, gains, robot):
    """
    ``dz/dq`` (..., 2, 3) and ``dz/dgains`` (..., 2, 3) of ``z = T^{-1}[v, omega]``.

    From ``de_x/dq = [-c, -s, e_y]``, ``de_y/dq = [s, -c, -e_x]``,
    ``de_theta/dq = [0, 0, -1]``:
    ``dv/dq = k_x de_x/dq + v_r sin(e_th) [0, 0, 1]``,
    ``domega/dq = v_r (k_y de_y/dq - k_th cos(e_th) [0, 0, 1])``,
    ``dv/dk = [e_x, 0, 0]``, ``domega/dk = [0, v_r e_y, v_r sin e_th]``.
    """
    e_x, e_y, e_th = kanayama_errors(q, q_ref)
    k_x, k_y, k_th = _split_gains(gains)
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    shape = np.broadcast_shapes(e_x.shape, k_x.shape, np.shape(v_r))
    dtw_dq = np.zeros(shape + (2, 3))  # d[v, w]/dq
    dtw_dq[..., 0, 0] = -k_x * c
    dtw_dq[..., 0, 1] = -k_x * s
    dtw_dq[..., 0, 2] = k_x * e_y + v_r * np.sin(e_th)
    dtw_dq[..., 1, 0] = v_r * k_y * s
    dtw_dq[..., 1, 1] = -v_r * k_y * c
    dtw_dq[..., 1, 2] = -v_r * (k_y * e_x + k_th * np.cos(e_th))
    dtw_dk = np.zeros(shape + (2, 3))  # d[v, w]/d(k_x, k_y, k_th)
    dtw_dk[..., 0, 0] = e_x
    dtw_dk[..., 1, 1] = v_r * e_y
    dtw_dk[..., 1, 2] = v_r * np.sin(e_th)
    Tinv = np.linalg.inv(robot.wheel_to_twist)  # d u / d[v, w]
    return Tinv @ dtw_dq, Tinv @ dtw_dk


def reference_twist(problem_or_scenario, trajectory=None):
    """
    Feed-forward twist ``(v_r, omega_r)`` at the sample times ``t_k``, shape (N+1,) each.

    Pass a :class:`~ddmr_lti_controller.scenario.Scenario`, or a :class:`Problem`
    together with its trajectory.
    """
    if trajectory is None:
        trajectory = problem_or_scenario.trajectory
    return trajectory.twist(problem_or_scenario.times)


def kanayama_law(problem: Problem, v_ref, w_ref, gains):
    """
    Return the law ``k, q -> T^-1 [v, omega]`` of :func:`kanayama_twist`.

    The law is taken on the problem's reference, in the form :func:`rollout.closed_loop`
    runs: ``q`` (B, 3) poses, result (B, 2) wheel speeds [rad/s] before saturation;
    ``gains`` broadcast against the batch.
    """
    robot, ref = problem.robot, problem.reference

    def law(k, q):
        v, w = kanayama_twist(q, ref[k], v_ref[k], w_ref[k], gains)
        return model.twist_to_wheels(v, w, robot)
    return law


def simulate_kanayama(problem: Problem, v_ref, w_ref, gains_batch, with_jacobians: bool = False,
                      measurement_noise=None, plant=None) -> Rollout:
    """
    Closed-loop rollout of the Kanayama law for a batch of gain triples.

    Exactly the sampled-data loop of :func:`rollout.simulate` with
    ``u_k = sat(T^{-1} [v, omega](q_k, q^d(t_k), v_r(t_k), omega_r(t_k)))`` held
    over ``[t_k, t_{k+1})`` and ``q_{k+1} = F(q_k, u_k)`` the exact arc; one
    Python loop over k, every array carries the batch dimension B.

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`rollout.Problem.from_scenario`).
    v_ref, w_ref : array_like, shape (N,) or (N+1,)
        Feed-forward twist at ``t_k`` [m/s], [rad/s] (only the first N are used).
    gains_batch : array_like, shape (3,) or (B, 3)
        ``(k_x, k_y, k_theta)`` per rollout.
    with_jacobians : bool
        Also return ``jac`` for :func:`adjoint.backward_pass`: ``a``, ``C``
        as in :func:`rollout.step_jacobians`, ``dphi = dz/dq``
        (B,N,2,3) (use with ``K = I``) and ``dz_dgains`` (B,N,2,3).
    measurement_noise : array_like (N, 3) or (B, N, 3), optional
        Odometry noise ``n_k`` as in :func:`rollout.simulate`: the law sees
        ``q_k + n_k`` while the robot moves from the true ``q_k`` (evaluation only).
    plant : rollout.Plant, optional
        Per-rollout initial poses, robots and noise (evaluation only).

    Returns
    -------
    Rollout
        ``states`` (B,N+1,3), ``inputs`` (B,N,2) saturated, ``raw_inputs`` (B,N,2).

    """
    G = np.asarray(gains_batch, dtype=float)
    if G.ndim == 1:
        G = G[None]
    if G.ndim != 2 or G.shape[1] != 3:
        raise ValueError(f"gains_batch must have shape (B, 3), got {G.shape}")
    B, N = G.shape[0], problem.n_steps
    v_ref = np.asarray(v_ref, dtype=float)
    w_ref = np.asarray(w_ref, dtype=float)
    if v_ref.shape[0] < N or w_ref.shape[0] < N:
        raise ValueError(f"v_ref and w_ref need at least N = {N} samples")
    if (measurement_noise is not None or plant is not None) and with_jacobians:
        raise ValueError("measurement_noise and plant are for evaluation; the Kanayama tuning "
                         "runs on the nominal robot")
    ro = closed_loop(problem, kanayama_law(problem, v_ref, w_ref, G), B, measurement_noise,
                     plant)
    if with_jacobians:
        ro.jac = step_jacobians(problem, ro.states, ro.inputs, ro.raw_inputs,
                                arc_parts=ro.arc_parts)
        qk = ro.states[:, :-1]
        ro.jac["dphi"], ro.jac["dz_dgains"] = _kanayama_jacobians(
            qk, problem.reference[None, :-1], v_ref[None, :N], G[:, None, :], problem.robot)
    return ro


def kanayama_value_and_grad(problem: Problem, v_ref, w_ref, gains_batch):
    """
    J and its exact gradient with respect to ``(k_x, k_y, k_theta)`` by the discrete adjoint.

    The closed loop is ``q_{k+1} = F(q_k, sat(z_k))``, ``z_k = z(q_k, k)``; with
    ``D_k = dz/dq`` the adjoint of :func:`adjoint.backward_pass` (called with
    ``K = I`` and ``dphi = D_k``) gives ``g_k = dJ/dz_k`` and
    ``dJ/dk = sum_k (dz_k/dk)^T g_k``.

    Returns
    -------
    J : ndarray (B,)
    grad : ndarray (B, 3)
    rollout : Rollout

    """
    ro = simulate_kanayama(problem, v_ref, w_ref, gains_batch, with_jacobians=True)
    B = ro.states.shape[0]
    e = tracking_error(problem, ro.states)
    J = cost(problem, ro.states, e)
    from .adjoint import backward_pass  # offline: not loaded by the controller node

    g = backward_pass(problem, ro.jac, e, np.broadcast_to(np.eye(2), (B, 2, 2)))
    grad = np.einsum("bki,bkij->bj", g, ro.jac["dz_dgains"])
    return J, grad, ro


def kanayama_fd_value_and_grad(problem: Problem, v_ref, w_ref, gains_batch, rel_step: float = 1e-6,
                               scale=None):
    """
    J and its gradient by central finite differences, all in ONE batched rollout.

    For B gain triples the batch holds the B nominal gains and the ``2 x 3``
    perturbations ``k +- delta_i e_i`` of each, ``delta_i = rel_step
    max(|k_i|, scale_i)``: ``dJ/dk_i ~ (J(k + delta_i e_i) - J(k - delta_i e_i)) / (2 delta_i)``
    (``7 B`` rollouts in one loop over k).
    """
    G = np.atleast_2d(np.asarray(gains_batch, dtype=float))
    B = G.shape[0]
    scale = np.ones(3) if scale is None else np.asarray(scale, float)
    delta = rel_step * np.maximum(np.abs(G), scale)  # (B, 3)
    pert = delta[:, None, :] * np.eye(3)[None]  # (B, 3, 3)
    batch = np.concatenate([G, (G[:, None] + pert).reshape(-1, 3),
                            (G[:, None] - pert).reshape(-1, 3)])
    ro = simulate_kanayama(problem, v_ref, w_ref, batch)
    Jall = cost(problem, ro.states)
    J = Jall[:B]
    Jp, Jm = Jall[B:4 * B].reshape(B, 3), Jall[4 * B:].reshape(B, 3)
    return J, (Jp - Jm) / (2.0 * delta), ro


def textbook_gains(v_r: float, w_r: float = 0.0, zeta: float = 0.7, a: float = 1.0) -> np.ndarray:
    r"""
    Textbook gains from the linearised tracking error, in Kanayama's parametrisation.

    Linearising the error dynamics about the reference and asking for the
    characteristic polynomial ``(s + 2 zeta a)(s^2 + 2 zeta a s + a^2)`` gives
    the classical linear law ``v_fb = k_1 e_x``, ``omega_fb = k_2 e_y + k_3 e_theta``
    with ``k_1 = k_3 = 2 zeta a``, ``k_2 = (a^2 - omega_r^2) / v_r``. In Kanayama's
    form ``omega_fb = v_r (k_y e_y + k_theta sin e_theta)``, so

    .. math::

        k_x = 2 \zeta a, \qquad k_y = \frac{a^2 - \omega_r^2}{v_r^2}, \qquad
        k_\theta = \frac{2 \zeta a}{v_r}.

    Parameters
    ----------
    v_r : float
        Reference speed [m/s] (> 0).
    w_r : float
        Reference angular rate [rad/s]; ``|w_r| < a`` is required (``k_y > 0``).
    zeta : float
        Damping (0.7: the usual well-damped choice).
    a : float
        Natural frequency [rad/s]. The default 1 rad/s gives ``a h = 0.4`` at the
        paper's 0.4 s period, inside the usual sampled-data rule of thumb
        ``omega_n h ~ 0.1 .. 0.6``.

    Returns
    -------
    ndarray (3,)
        ``(k_x [1/s], k_y [1/m^2], k_theta [1/m])``.

    """
    if not v_r > 0:
        raise ValueError(f"textbook gains need v_r > 0, got {v_r}")
    if not abs(w_r) < a:
        raise ValueError(f"textbook gains need |w_r| < a, got w_r = {w_r}, a = {a}")
    return np.array([2.0 * zeta * a, (a * a - w_r * w_r) / (v_r * v_r), 2.0 * zeta * a / v_r])


def scenario_textbook_gains(scenario, zeta: float = 0.7, a: float = 1.0,
                            standstill: bool = False) -> np.ndarray:
    """
    Return :func:`textbook_gains` at the trajectory's mean ``v_r`` and largest ``|omega_r|``.

    ``a`` is raised to ``1.25 max|omega_r|`` if needed so that ``k_y > 0``. A reference
    that does not move (``v_r = 0``, point stabilisation) has no textbook ``k_y``,
    ``k_theta`` (they multiply ``v_r``): with ``standstill`` the gains are then
    ``(2 zeta a, 0, 0)``, only ``k_x`` acting; without it that raises ValueError.
    """
    v, w = scenario.trajectory.twist(scenario.times)
    v_bar, w_max = float(np.mean(v)), float(np.max(np.abs(w)))
    if standstill and not v_bar > 0:
        return np.array([2.0 * zeta * a, 0.0, 0.0])
    return textbook_gains(v_bar, w_max, zeta, max(a, 1.25 * w_max))


# --------------------------------------------------------------------------- tuning

def default_gain_upper(scenario) -> np.ndarray:
    """
    Upper ends ``(k_x, k_y, k_theta)`` of the tuning box ``[0, upper]``.

    Dimensionless in terms of the sampled loop: ``k_x h <= 4``,
    ``v_r k_theta h <= 4`` and ``v_r^2 k_y h^2 <= 16`` (``v_r`` the mean
    reference speed): four times the deadbeat-like values ``k_x h = 1`` etc.,
    well beyond where the sampled loop is still useful. For the paper's line
    (``h = 0.4 s``, ``v_r = 0.0471 m/s``) this is ``(10 1/s, 45000 1/m^2, 212 1/m)``.
    """
    h = scenario.control_period
    v, _ = scenario.trajectory.twist(scenario.times)
    v_bar = max(float(np.mean(v)), 1e-3)
    return np.array([4.0 / h, 16.0 / (v_bar * h) ** 2, 4.0 / (v_bar * h)])


@dataclass
class KanayamaTuning:
    """
    Result of :func:`tune_kanayama`.

    Attributes
    ----------
    gains : ndarray (3,)
        Tuned ``(k_x [1/s], k_y [1/m^2], k_theta [1/m])``.
    J : float
        Cost of the tuned gains (:func:`rollout.cost`).
    rollouts : int
        Closed-loop simulations run (one per gain triple per evaluation).
    wall_s : float
    textbook_J : float
        Cost of :attr:`textbook_gains`.
    textbook_gains : ndarray (3,)
    gain_upper : ndarray (3,)
        Upper end of the box ``[0, gain_upper]``.
    gradient : str
        ``'adjoint'`` or ``'fd'``.
    iterations : int
    start_costs : list
        Final J of every start.
    E, final_position_error : float
        Tracking error (4) [m s] and ``|p_N - p^d_N|`` [m] of the tuned gains.
    states, inputs : ndarray
        Rollout of the tuned gains ((N+1,3), (N,2)).

    """

    gains: np.ndarray
    J: float
    rollouts: int
    wall_s: float
    textbook_J: float
    textbook_gains: np.ndarray
    gain_upper: np.ndarray
    gradient: str
    iterations: int
    start_costs: list = field(default_factory=list)
    E: float = float("nan")
    final_position_error: float = float("nan")
    states: np.ndarray | None = field(default=None, repr=False)
    inputs: np.ndarray | None = field(default=None, repr=False)


def tune_kanayama(scenario, n_starts: int = 8, seed: int = 0, gain_upper=None,
                  max_iterations: int = 200, gradient: str = "adjoint", gtol: float = 1e-6,
                  textbook=None, problem: Problem | None = None) -> KanayamaTuning:
    """
    Choose ``k_x, k_y, k_theta`` in the box ``[0, gain_upper]`` minimising the same J.

    The gains are mapped affinely to ``x in [-1, 1]^3``, ``k = upper (1 + x) / 2``,
    and all starts run in lockstep through :func:`synthesis.batched_projected_lbfgs`
    (one batched rollout per evaluation). Start 0 is the textbook gain; the others
    are the textbook gains times independent log-uniform factors in
    ``[10^-1.5, 10^1.5]`` (seeded), clipped to the box.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose J is minimised.
    n_starts : int
        Number of starts (start 0: the textbook gain).
    seed : int
        Seed of the random factors of the starts after start 0.
    gain_upper : array_like (3,) or None
        Box upper ends; None: :func:`default_gain_upper`.
    max_iterations : int
        Iteration cap of each start.
    gradient : {'adjoint', 'fd'}
        Exact discrete adjoint (:func:`kanayama_value_and_grad`, default) or
        batched central differences (:func:`kanayama_fd_value_and_grad`).
    gtol : float
        Projected-gradient tolerance (in the scaled variables x).
    textbook : array_like (3,) or None
        Textbook gains; None: :func:`scenario_textbook_gains`.
    problem : Problem, optional
        The scenario compiled, when the caller has it (:func:`synthesis.synthesize`).

    """
    t0 = time.perf_counter()
    problem = Problem.from_scenario(scenario) if problem is None else problem
    v_ref, w_ref = problem.reference_rows[:, 3:5].T  # the twist at t_k, sampled once
    upper = default_gain_upper(scenario) if gain_upper is None else np.asarray(gain_upper, float)
    tb = scenario_textbook_gains(scenario) if textbook is None else np.asarray(textbook, float)
    if gradient == "adjoint":
        vg = lambda G: kanayama_value_and_grad(problem, v_ref, w_ref, G)[:2]  # noqa: E731
        per_eval = 1
    elif gradient == "fd":
        vg = lambda G: kanayama_fd_value_and_grad(  # noqa: E731
            problem, v_ref, w_ref, G, scale=1e-3 * upper)[:2]
        per_eval = 7
    else:
        raise ValueError(f"gradient must be 'adjoint' or 'fd', got {gradient!r}")
    count = [0]

    def fun(X):
        count[0] += per_eval * X.shape[0]
        J, g = vg(upper * (1.0 + X) / 2.0)
        return J, g * (upper / 2.0)

    rng = np.random.default_rng(seed)
    K0 = np.clip(tb * 10.0 ** rng.uniform(-1.5, 1.5, size=(n_starts, 3)), 0.0, upper)
    K0[0] = np.clip(tb, 0.0, upper)
    X0 = 2.0 * K0 / upper - 1.0
    from .optim import batched_projected_lbfgs  # offline: not loaded by the controller node

    opt = batched_projected_lbfgs(fun, X0, 1.0, max_iterations=max_iterations, gtol=gtol,
                                  ftol=1e-12)
    f, iterations = opt.f, opt.iterations
    gains = upper * (1.0 + opt.x[opt.best]) / 2.0
    ro = simulate_kanayama(problem, v_ref, w_ref, np.stack([gains, tb]))
    Js = cost(problem, ro.states)
    count[0] += 2
    E = position_error_integral(problem, ro.states[:1])[0]
    final = final_position_error(problem, ro.states)[0]
    return KanayamaTuning(gains=gains, J=float(Js[0]), rollouts=count[0],
                          wall_s=time.perf_counter() - t0, textbook_J=float(Js[1]),
                          textbook_gains=tb, gain_upper=upper, gradient=gradient,
                          iterations=iterations, start_costs=[float(v) for v in f], E=float(E),
                          final_position_error=float(final), states=ro.states[0],
                          inputs=ro.inputs[0])
