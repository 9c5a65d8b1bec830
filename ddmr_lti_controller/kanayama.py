r"""
Kanayama's tracking law (1990) as one constant gain, its tuning, and textbook gains.

The baseline the LTI law is measured against. It is not a second controller: it is the
LTI law ``sat(u_ff + K phi)`` with the gain :func:`kanayama_gain_matrix` of the features
``tracking_error_kanayama`` and the ``twist`` feed-forward (below), so it runs on the one
model (:mod:`ddmr_lti_controller.step_model`) in the controller, the simulator and the
compiled kernel, and is scored by the same J. Tuning its three gains is a synthesis of
that K restricted to the linear map ``k -> K(k)``: the kernel's ``dJ/dK`` and the chain
rule give ``dJ/dk`` (:func:`kanayama_value_and_grad`).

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

    mapped to wheels by :func:`step_model.twist_to_wheels` and saturated by
    :func:`step_model.saturate`: ``u = sat(T^{-1} [v, omega])``. Units: ``k_x``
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

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from . import model
from .features import Features
from .rollout import Problem

GAIN_NAMES = ("k_x", "k_y", "k_theta")
GAIN_UNITS = ("1/s", "1/m^2", "1/m")
#: The features in which Kanayama's law is one constant K.
KANAYAMA_FEATURES = Features("tracking_error_kanayama")


# --------------------------------------------------------------------------- Kanayama's K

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
    k = np.asarray(gains, dtype=float).reshape(3)
    return np.tensordot(k, gain_matrix_basis(robot), axes=1) + _offset(robot)


def gain_matrix_basis(robot: model.RobotParams) -> np.ndarray:
    """
    ``dK/dk`` (3, 2, 6): ``K(k) = sum_i k_i E_i + K(0)`` is affine in the gains.

    ``E_x = T^{-1}`` column 0 in column 0, ``E_y`` and ``E_theta`` its column 1 in columns
    3 and 4; the constant ``K(0)`` (column 5, ``v_r (cos e_theta - 1)`` fed to ``v``) does
    not depend on them. The chain rule of the tuning, ``dJ/dk_i = <dJ/dK, E_i>``.
    """
    Tinv = np.linalg.inv(robot.wheel_to_twist)
    E = np.zeros((3, 2, 6))
    E[0, :, 0] = Tinv[:, 0]
    E[1, :, 3] = Tinv[:, 1]
    E[2, :, 4] = Tinv[:, 1]
    return E


def _offset(robot: model.RobotParams) -> np.ndarray:
    K0 = np.zeros((2, 6))
    K0[:, 5] = np.linalg.inv(robot.wheel_to_twist)[:, 0]
    return K0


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


def kanayama_problem(problem: Problem) -> Problem:
    """Return the problem of Kanayama's law: its features with the ``twist`` feed-forward."""
    return dataclasses.replace(problem, features=KANAYAMA_FEATURES, feedforward="twist")


def kanayama_value_and_grad(problem: Problem, gains_batch):
    """
    J (B,) and its exact gradient (B, 3) with respect to ``(k_x, k_y, k_theta)``.

    The kernel's ``J`` and ``dJ/dK`` of ``K(k)`` (:func:`kanayama_gain_matrix`) on
    :func:`kanayama_problem` (``problem`` itself when it is one already), then the chain
    rule ``dJ/dk_i = <dJ/dK, E_i>`` (:func:`gain_matrix_basis`).
    """
    from .kernel import value_and_grad  # noqa: PLC0415 - offline: the compiler

    pb = problem if _is_kanayama_problem(problem) else kanayama_problem(problem)
    G = np.atleast_2d(np.asarray(gains_batch, dtype=float))
    E = gain_matrix_basis(problem.robot)
    J, dK = value_and_grad(pb, np.tensordot(G, E, axes=1) + _offset(problem.robot))
    return J, np.einsum("bij,kij->bk", dK, E)


def _is_kanayama_problem(problem: Problem) -> bool:
    return problem.features == KANAYAMA_FEATURES and problem.feedforward == "twist"


def kanayama_metrics(problem: Problem, gains) -> dict:
    """J, E, final position error and the rollout of gains (3,) (:func:`rollout.metrics`)."""
    from .rollout import metrics  # noqa: PLC0415

    return metrics(kanayama_problem(problem), kanayama_gain_matrix(gains, problem.robot))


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


def textbook_gains_of(problem: Problem, zeta: float = 0.7, a: float = 1.0,
                      standstill: bool = False) -> np.ndarray:
    """
    Return :func:`textbook_gains` at the reference's mean ``v_r`` and largest ``|omega_r|``.

    The twist is the problem's reference rows at ``t_0 .. t_{N-1}``, the instants a command
    is computed at (the row at ``t_N``, where the reference ends, has none). ``a`` is raised to
    ``1.25 max|omega_r|`` if needed so that ``k_y > 0``. A reference that does not move
    (``v_r = 0``, point stabilisation) has no textbook ``k_y``, ``k_theta`` (they multiply
    ``v_r``): with ``standstill`` the gains are then ``(2 zeta a, 0, 0)``, only ``k_x``
    acting; without it that raises ValueError.
    """
    v, w = problem.reference_rows[:-1, 3], problem.reference_rows[:-1, 4]
    v_bar, w_max = float(np.mean(v)), float(np.max(np.abs(w)))
    if standstill and not v_bar > 0:
        return np.array([2.0 * zeta * a, 0.0, 0.0])
    return textbook_gains(v_bar, w_max, zeta, max(a, 1.25 * w_max))


# --------------------------------------------------------------------------- tuning

def default_gain_upper(problem: Problem) -> np.ndarray:
    """
    Upper ends ``(k_x, k_y, k_theta)`` of the tuning box ``[0, upper]``.

    Dimensionless in terms of the sampled loop: ``k_x h <= 4``,
    ``v_r k_theta h <= 4`` and ``v_r^2 k_y h^2 <= 16`` (``v_r`` the mean
    reference speed): four times the deadbeat-like values ``k_x h = 1`` etc.,
    well beyond where the sampled loop is still useful. For the paper's line
    (``h = 0.4 s``, ``v_r = 0.0471 m/s``) this is ``(10 1/s, 45000 1/m^2, 212 1/m)``.
    """
    h = problem.h
    v_bar = max(float(np.mean(problem.reference_rows[:-1, 3])), 1e-3)  # at t_0 .. t_{N-1}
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
        Cost (12) of the tuned gains, as the kernel's loop computes it.
    rollouts : int
        Closed-loop simulations run (one per gain triple per evaluation).
    wall_s : float
    textbook_J : float
        Cost of :attr:`textbook_gains`.
    textbook_gains : ndarray (3,)
    gain_upper : ndarray (3,)
        Upper end of the box ``[0, gain_upper]``.
    gradient : str
        ``'adjoint'``: the exact gradient of :func:`kanayama_value_and_grad`.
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


def tune_kanayama(problem: Problem, n_starts: int = 8, seed: int = 0, gain_upper=None,
                  max_iterations: int = 200, gtol: float = 1e-6,
                  textbook=None) -> KanayamaTuning:
    """
    Choose ``k_x, k_y, k_theta`` in the box ``[0, gain_upper]`` minimising the same J.

    The gains are mapped affinely to ``x in [-1, 1]^3``, ``k = upper (1 + x) / 2``,
    and all starts run in lockstep through :func:`optim.batched_projected_lbfgs`
    on the exact gradient of :func:`kanayama_value_and_grad` (one batched kernel call per
    evaluation). Start 0 is the textbook gain; the others are the textbook gains times
    independent log-uniform factors in ``[10^-1.5, 10^1.5]`` (seeded), clipped to the box.

    Parameters
    ----------
    problem : Problem
        The scenario compiled (any features: the tuning runs on :func:`kanayama_problem`).
    n_starts : int
        Number of starts (start 0: the textbook gain).
    seed : int
        Seed of the random factors of the starts after start 0.
    gain_upper : array_like (3,) or None
        Box upper ends; None: :func:`default_gain_upper`.
    max_iterations : int
        Iteration cap of each start.
    gtol : float
        Projected-gradient tolerance (in the scaled variables x).
    textbook : array_like (3,) or None
        Textbook gains; None: :func:`textbook_gains_of`.

    """
    from .optim import batched_projected_lbfgs  # noqa: PLC0415 - offline: not in the nodes
    from .rollout import final_position_error, position_error_integral, simulate  # noqa: PLC0415

    t0 = time.perf_counter()
    upper = default_gain_upper(problem) if gain_upper is None else np.asarray(gain_upper, float)
    tb = textbook_gains_of(problem) if textbook is None else np.asarray(textbook, float)
    count = [0]
    pb = kanayama_problem(problem)  # built once: its rows and u_ff are computed once

    def fun(X):
        count[0] += X.shape[0]
        J, g = kanayama_value_and_grad(pb, upper * (1.0 + X) / 2.0)
        return J, g * (upper / 2.0)

    rng = np.random.default_rng(seed)
    K0 = np.clip(tb * 10.0 ** rng.uniform(-1.5, 1.5, size=(n_starts, 3)), 0.0, upper)
    K0[0] = np.clip(tb, 0.0, upper)
    X0 = 2.0 * K0 / upper - 1.0
    opt = batched_projected_lbfgs(fun, X0, 1.0, max_iterations=max_iterations, gtol=gtol,
                                  ftol=1e-12)
    gains = upper * (1.0 + opt.x[opt.best]) / 2.0
    ro = simulate(pb, np.stack([kanayama_gain_matrix(g, problem.robot) for g in (gains, tb)]))
    count[0] += 2
    return KanayamaTuning(gains=gains, J=float(ro.J[0]), rollouts=count[0],
                          wall_s=time.perf_counter() - t0, textbook_J=float(ro.J[1]),
                          textbook_gains=tb, gain_upper=upper, gradient="adjoint",
                          iterations=opt.iterations, start_costs=[float(v) for v in opt.f],
                          E=float(position_error_integral(pb, ro.states[:1])[0]),
                          final_position_error=float(final_position_error(pb, ro.states)[0]),
                          states=ro.states[0], inputs=ro.inputs[0])
