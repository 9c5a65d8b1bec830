r"""
Batched closed-loop rollout of ``u = sat(u_ff + K phi(q, r))`` and the costs J and E.

The closed loop is the sampled-data version of the paper's feedback model (7):

.. math::

    u_k = \mathrm{sat}(u_{ff,k} + K \phi(q_k, r_k)), \qquad q_{k+1} = F(q_k, u_k),
    \qquad k = 0 .. N-1,

where ``F`` is the exact arc of :mod:`ddmr_lti_controller.model` over one control
period ``h``, ``r_k`` the reference row ``[x_d, y_d, theta_d, v_r, omega_r](t_k)`` and
``u_ff`` the feed-forward of :mod:`ddmr_lti_controller.feedforward` (zero for the
paper's law ``u = sat(K q)``). The cost is the discrete form of (12), with trapezoid weights
``w_k`` on ``t_k = k h``,

.. math::

    J = \sum_{k=0}^{N} w_k \tfrac12 e_k^T Q e_k + \tfrac12 e_N^T P e_N,
    \qquad e_k = q_k - q^d(t_k),

the heading component of ``e_k`` being wrapped to (-pi, pi]. The paper's
tracking error (4) is ``E = sum_k w_k ||e_{xy,k}||`` (trapezoid).

All gains are evaluated at once: ``K`` has shape (B, 2, m) and every array in the
loop carries the batch dimension B, so B starts cost one Python loop over k.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import model
from .features import Features
from .feedforward import feedforward
from .model import RobotParams


@dataclass(frozen=True)
class Problem:
    """
    A scenario compiled to arrays: what the rollout and the gradients need.

    Attributes
    ----------
    robot : RobotParams
    h : float
        Control period [s].
    q0 : ndarray (3,)
        Initial pose.
    reference : ndarray (N+1, 3)
        ``q^d(t_k)``.
    weights : ndarray (N+1,)
        Trapezoid weights ``w_k`` [s].
    Q, P : ndarray (3,)
        Diagonals of the running and terminal weights of (12).
    features : Features
    saturation : str
    reference_twist : ndarray (N+1, 2) or None
        ``[v_r, omega_r](t_k)`` [m/s, rad/s] (None: zero).
    feedforward : str
        Feed-forward mode (:data:`feedforward.FEEDFORWARD_MODES`).

    """

    robot: RobotParams
    h: float
    q0: np.ndarray
    reference: np.ndarray
    weights: np.ndarray
    Q: np.ndarray
    P: np.ndarray
    features: Features
    saturation: str = "clip"
    reference_twist: np.ndarray | None = None
    feedforward: str = "none"
    #: Rows ``[x_d, y_d, theta_d, v_r, omega_r]`` at ``t_k``, shape (N+1, 5); derived,
    #: computed once when the Problem is built (also by ``dataclasses.replace``).
    reference_rows: np.ndarray = field(init=False, repr=False, compare=False)
    #: Feed-forward wheel speeds ``u_ff,k`` [rad/s], shape (N, 2); derived, as above.
    u_ff: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        twist = (np.zeros((self.reference.shape[0], 2)) if self.reference_twist is None
                 else self.reference_twist)
        rows = np.hstack([self.reference, twist])
        object.__setattr__(self, "reference_rows", rows)
        object.__setattr__(self, "u_ff", feedforward(self.feedforward, rows, self.h, self.robot))

    @property
    def n_steps(self) -> int:
        return self.reference.shape[0] - 1

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_steps + 1) * self.h

    @classmethod
    def from_scenario(cls, scenario, initial_pose=None) -> "Problem":
        n = scenario.n_steps
        h = scenario.control_period
        v, w = scenario.trajectory.twist(scenario.times)
        return cls(robot=scenario.robot, h=h,
                   q0=np.asarray(scenario.initial_pose if initial_pose is None else initial_pose,
                                 float),
                   reference=scenario.reference(), weights=trapezoid_weights(n, h),
                   Q=np.asarray(scenario.Q, float), P=np.asarray(scenario.P, float),
                   features=scenario.features, saturation=scenario.saturation,
                   reference_twist=np.column_stack([v, w]), feedforward=scenario.feedforward_mode)


def trapezoid_weights(n_steps: int, h: float) -> np.ndarray:
    """``w_k`` of the trapezoid rule on ``k = 0..N``: ``h/2`` at the ends, ``h`` inside."""
    w = np.full(n_steps + 1, float(h))
    w[0] = w[-1] = 0.5 * h
    return w


@dataclass
class Rollout:
    """
    Result of :func:`simulate` for a batch of B gains.

    Attributes
    ----------
    states : ndarray (B, N+1, 3)
        ``q_k`` with a continuous heading.
    inputs : ndarray (B, N, 2)
        Saturated wheel speeds ``u_k`` [rad/s] applied over ``[t_k, t_{k+1})``.
    raw_inputs : ndarray (B, N, 2)
        ``u_ff,k + K phi(q_k, r_k)`` before saturation.
    jac : StepJacobians, dict or None
        Per-step Jacobians for the adjoint (:func:`jacobian_block` reads either form):
        the :class:`StepJacobians` of an LTI rollout, or a dict of whole arrays, ``a``
        and ``C`` of :func:`step_jacobians` (component-major) and ``dphi`` (B,N,m,3),
        from the open-loop and Kanayama rollouts.
    arc_parts : ndarray (3, N, B) or None
        ``sigma(d_k)``, ``cos m_k``, ``sin m_k`` of every step's arc, as
        :func:`model.arc_step_into` computed them (reused by :func:`step_jacobians`).

    """

    states: np.ndarray
    inputs: np.ndarray
    raw_inputs: np.ndarray
    jac: "StepJacobians | dict | None" = None
    arc_parts: np.ndarray | None = None


@dataclass(frozen=True)
class Plant:
    """
    Per-rollout differences of the simulated robot from the nominal scenario.

    The law, its feed-forward and the saturation stay nominal (the controller knows only
    the nominal robot); only the robot that moves differs. Used by the ensemble synthesis
    (:mod:`ddmr_lti_controller.ensemble`).

    Attributes
    ----------
    q0 : ndarray (B, 3) or None
        Initial pose of each rollout (None: ``problem.q0``).
    wheel_to_twist : ndarray (B, 2, 2) or None
        ``[v, omega] = T_b u`` of each rollout's robot
        (:func:`model.mismatched_wheel_to_twist`; None: the nominal robot).
    measurement_noise : ndarray (B, N, 3) or None
        Odometry noise ``n_k`` of each rollout (the law sees ``q_k + n_k``).

    """

    q0: np.ndarray | None = None
    wheel_to_twist: np.ndarray | None = None
    measurement_noise: np.ndarray | None = None

    @property
    def size(self) -> int | None:
        """B when any field is set (they must agree), None for the nominal plant."""
        sizes = {np.shape(a)[0] for a in (self.q0, self.wheel_to_twist, self.measurement_noise)
                 if a is not None}
        if len(sizes) > 1:
            raise ValueError(f"plant fields disagree on the batch size: {sorted(sizes)}")
        return sizes.pop() if sizes else None

    @staticmethod
    def of_batch(plant: "Plant | None", batch: int) -> "Plant":
        """Return ``plant`` (None: the nominal one), checked to hold ``batch`` rollouts."""
        plant = plant or Plant()
        if plant.size not in (None, batch):
            raise ValueError(f"plant has {plant.size} rollouts, the batch {batch}")
        return plant


def as_batch(K, features: Features) -> np.ndarray:
    """Validate gains and return them with shape (B, 2, m)."""
    K = np.asarray(K, dtype=float)
    if K.ndim == 2:
        K = K[None]
    if K.ndim != 3 or K.shape[1:] != (2, features.dim):
        raise ValueError(f"gain must have shape (2, {features.dim}) or (B, 2, {features.dim}) "
                         f"for features {features.kind} {list(features.observed)}, got {K.shape}")
    return K


def closed_loop(problem: Problem, law, batch: int, measurement_noise=None,
                plant: Plant | None = None) -> Rollout:
    """
    Run the sampled-data loop shared by every feedback law.

    ``u_k = sat(z_k)`` with ``z_k = law(k, q_k + n_k)`` held over ``[t_k, t_{k+1})``
    and ``q_{k+1} = F(q_k, u_k)`` the exact arc of :func:`model.arc_step`. The loop
    over k does only what is sequential; the Jacobians of a rollout are formed
    afterwards for all steps at once (:func:`step_jacobians`).

    Memory layout: the loop writes step-major buffers (``(N+1, B, 3)`` and so on), so
    that each step touches one contiguous block whatever B; the :class:`Rollout`
    exposes them as the (B, N+1, 3) views its users index.

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`Problem.from_scenario`).
    law : callable
        ``law(k, q) -> z`` with ``q`` (B, 3) the poses the law sees and ``z`` (B, 2)
        the wheel speeds it asks for [rad/s], before saturation.
    batch : int
        B, the number of rollouts run together.
    measurement_noise : array_like (N, 3) or (B, N, 3), optional
        Odometry noise ``n_k``: the law sees ``q_k + n_k`` while the robot moves
        from the true ``q_k``.
    plant : Plant, optional
        Per-rollout initial poses, robots and noise (its noise adds to
        ``measurement_noise``).

    """
    B, N = batch, problem.n_steps
    robot, h = problem.robot, problem.h
    umax, clip = robot.max_wheel_speed, problem.saturation == "clip"
    plant = Plant.of_batch(plant, B)
    T = plant.wheel_to_twist  # (B, 2, 2) or None
    states = np.empty((N + 1, B, 3))
    inputs = np.empty((N, B, 2))
    raw = np.empty((N, B, 2))
    parts = np.empty((3, N, B))
    states[0] = problem.q0 if plant.q0 is None else plant.q0
    noise = _total_noise(measurement_noise, plant, B, N)
    noise = None if noise is None else np.moveaxis(noise, 1, 0)
    for k in range(N):
        q = states[k]
        z = law(k, q if noise is None else q + noise[k])
        raw[k] = z
        u = inputs[k]
        if clip:  # model.saturate's clip, in place
            np.minimum(np.maximum(z, -umax, out=u), umax, out=u)
        else:
            u[...] = model.saturate(z, umax, "scale")
        if T is None:
            v, omega = model.wheels_to_twist(u, robot)  # elementwise: the same in any batch
        else:
            v, omega = model.wheels_to_twist_by(u, T)
        model.arc_step_into(q, v, omega, h, states[k + 1], (parts[0, k], parts[1, k], parts[2, k]))
    return Rollout(np.moveaxis(states, 0, 1), np.moveaxis(inputs, 0, 1), np.moveaxis(raw, 0, 1),
                   arc_parts=parts)


def _total_noise(measurement_noise, plant: Plant, B: int, N: int):
    """``measurement_noise`` plus the plant's, broadcast to (B, N, 3); None when both are."""
    parts = [np.broadcast_to(np.asarray(n, float), (B, N, 3))
             for n in (measurement_noise, plant.measurement_noise) if n is not None]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else parts[0] + parts[1]


def lti_law(problem: Problem, K):
    """
    Return the law ``k, q -> u_ff,k + K phi(q, r_k)`` in the form :func:`closed_loop` runs.

    ``K`` (B, 2, m), ``q`` (B, 3); the result (B, 2) are wheel speeds before saturation.
    """
    K = as_batch(K, problem.features)
    feats, rows = problem.features, problem.reference_rows
    u_ff = problem.u_ff if problem.feedforward != "none" else None
    columns = [np.ascontiguousarray(K[:, :, m]) for m in range(K.shape[2])]  # (B, 2) each
    value, index = feats.map.value, feats.index  # Features.value without its argument checks

    def law(k, q):
        phi = value(q, rows[k], index)
        # K phi as a sum in a fixed order: a gain's rollout is the same in any batch
        z = columns[0] * phi[:, 0:1]
        for m in range(1, len(columns)):
            z += columns[m] * phi[:, m:m + 1]
        return z if u_ff is None else z + u_ff[k]
    return law


def simulate(problem: Problem, K, with_jacobians: bool = False, measurement_noise=None,
             plant: Plant | None = None) -> Rollout:
    """
    Roll the closed loop ``u_k = sat(u_ff,k + K phi(q_k, r_k))`` forward for every gain.

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`Problem.from_scenario`).
    K : array_like (2, m) or (B, 2, m)
        The gain, or a batch of B gains.
    with_jacobians : bool
        Also return the per-step Jacobians needed by :func:`adjoint.value_and_grad`.
    measurement_noise : array_like (N, 3) or (B, N, 3), optional
        Odometry noise ``n_k``: the law sees ``q_k + n_k`` (``u_k = sat(K phi(q_k + n_k))``)
        while the robot moves from the true ``q_k``. With a fixed realisation the loop is
        still a smooth map of K, and the Jacobians are those of that map: ``phi`` and
        ``dphi`` at the measured pose ``q_k + n_k``.
    plant : Plant, optional
        Per-rollout initial poses, robots and noise (:class:`Plant`).

    """
    K = as_batch(K, problem.features)
    B, N = K.shape[0], problem.n_steps
    ro = closed_loop(problem, lti_law(problem, K), B, measurement_noise, plant)
    if with_jacobians:
        seen = ro.states[:, :-1]
        noise = _total_noise(measurement_noise, plant or Plant(), B, N)
        if noise is not None:
            seen = seen + noise
        ro.jac = StepJacobians(problem, ro, None if plant is None else plant.wheel_to_twist,
                               seen)
    return ro


#: Size of a block of :class:`StepJacobians`, in step-rollout pairs: a block holds
#: ``max(1, JACOBIAN_BLOCK_ELEMENTS // B)`` steps, so that its (3, 3, steps, B) arrays stay
#: in cache. Every entry of a block is computed elementwise, step by step, so the block size
#: changes no number: a rollout's J and gradient are the same in any batch.
JACOBIAN_BLOCK_ELEMENTS = 8192


def block_steps(batch: int) -> int:
    """Return the steps per block of :class:`StepJacobians` for ``batch`` rollouts."""
    return max(1, JACOBIAN_BLOCK_ELEMENTS // max(1, batch))


class StepJacobians:
    """
    The per-step Jacobians of one batched LTI rollout, formed a block of steps at a time.

    :func:`adjoint.backward_pass` asks for them block by block (:meth:`block`), last
    block first (:func:`block_steps` steps each), so the ``(3, 2, N, B)`` and
    ``(3, 3, N, B)`` arrays of all steps never exist at once: their memory is that of
    :data:`JACOBIAN_BLOCK_ELEMENTS` step-rollout pairs, and each block is computed from
    arrays that are still in cache. :attr:`phi` (B, N, m), the features
    the law saw, is kept whole for ``dJ/dK = sum_k g_k phi_k^T``.

    Parameters
    ----------
    problem : Problem
    rollout : Rollout
        The rollout (with its :attr:`Rollout.arc_parts`).
    wheel_to_twist : ndarray (B, 2, 2) or None
        Each rollout's robot (:class:`Plant`; None: nominal).
    seen : ndarray (B, N, 3)
        The poses the law saw, ``q_k + n_k``.

    """

    def __init__(self, problem: Problem, rollout: Rollout, wheel_to_twist, seen):
        self.problem, self.rollout, self.wheel_to_twist = problem, rollout, wheel_to_twist
        self.seen = seen
        self.rows = problem.reference_rows[None, :-1]
        self.phi = problem.features.value(seen, self.rows)

    def block(self, start: int, stop: int) -> dict:
        """Return ``a``, ``C`` (:func:`step_jacobians`) and ``dphi`` of steps start .. stop-1."""
        ro, sl = self.rollout, slice(start, stop)
        jac = step_jacobians(self.problem, ro.states[:, start:stop + 1], ro.inputs[:, sl],
                             ro.raw_inputs[:, sl], self.wheel_to_twist, ro.arc_parts[:, sl])
        jac["dphi"] = self.problem.features.jacobian(self.seen[:, sl], self.rows[:, sl])
        return jac


def jacobian_block(jac, start: int, stop: int) -> dict:
    """
    Return steps ``start .. stop-1`` of ``jac``, a :class:`StepJacobians` or a dict of arrays.

    The dict form (``a`` (2, N, B), ``C`` (3, 2, N, B), optionally ``dphi`` (B, N, m, 3))
    is what :func:`step_jacobians` returns for the open-loop and Kanayama rollouts.
    """
    if hasattr(jac, "block"):
        return jac.block(start, stop)
    sl = slice(start, stop)
    out = {"a": jac["a"][:, sl], "C": jac["C"][:, :, sl]}
    if "dphi" in jac:
        out["dphi"] = jac["dphi"][:, sl]
    return out


def step_jacobians(problem: Problem, states, inputs, raw_inputs=None,
                   wheel_to_twist=None, arc_parts=None) -> dict:
    r"""
    Jacobians of the plant and the saturation at every step, vectorised over (N, B).

    With ``A_k = dF/dq``, ``B_k = dF/du`` (wheel speeds) and ``S_k = dsat/dz`` at step k,
    the adjoint needs ``A_k`` and ``C_k = B_k S_k``. Both are stored component-major,
    each entry a contiguous (N, B) block, so that every product below is a handful of
    elementwise operations on N B numbers (no batched small-matrix products):

    - ``A_k = I + a02 e_0 e_2^T + a12 e_1 e_2^T`` (only the chord depends on theta):
      ``a02 = -dy``, ``a12 = dx`` (key ``"a"``, shape (2, N, B));
    - ``C_k`` (key ``"C"``, shape (3, 2, N, B)).

    ``raw_inputs`` None means no saturation (``S = I``, an open-loop input sequence).
    ``wheel_to_twist`` (B, 2, 2): each rollout's robot (:class:`Plant`; None: nominal).
    ``arc_parts`` (3, N, B): :attr:`Rollout.arc_parts` of the same rollout (None: the
    trigonometry is evaluated again). The law's own Jacobian (``dphi``, ``dz/dq``) is
    added by the caller that knows the law.
    """
    robot, h = problem.robot, problem.h
    Q = np.moveaxis(states, 1, 0)[:-1]  # (N, B, 3), a view when states is step-major
    U = np.moveaxis(inputs, 1, 0)
    if wheel_to_twist is None:
        T = robot.wheel_to_twist
        v, omega = model.wheels_to_twist(U, robot)
    else:
        T = np.moveaxis(wheel_to_twist, 0, -1)  # (2, 2, B): broadcasts over (N, B)
        v, omega = model.wheels_to_twist_by(U, wheel_to_twist)
    parts = None if arc_parts is None else tuple(arc_parts)
    a, Btw = model.arc_jacobians(Q[..., 2], v, omega, h, parts)  # (2, N, B), (3, 2, N, B)
    Bu = _times_constant(Btw, T)  # d q_next / d u = (d q_next / d [v, omega]) T
    if raw_inputs is None:
        C = Bu
    elif problem.saturation == "clip":
        Z = np.moveaxis(raw_inputs, 1, 0)
        inside = np.abs(np.moveaxis(Z, -1, 0)) < robot.max_wheel_speed  # (2, N, B)
        C = Bu
        C *= inside[None]
    else:
        _, S = model.saturate_with_jacobian(np.moveaxis(raw_inputs, 1, 0),
                                            robot.max_wheel_speed, "scale")
        C = small_matmul(Bu, np.moveaxis(S, (2, 3), (0, 1)))
    return {"a": a, "C": C}


def _times_constant(X, T):
    """``X @ T`` for X component-major (a, 2, ...) and a 2x2 T (or (2, 2, B) per rollout)."""
    out = np.empty(X.shape)
    for j in range(2):
        np.multiply(X[:, 0], T[0, j], out=out[:, j])
        out[:, j] += X[:, 1] * T[1, j]
    return out


def small_matmul(X, Y):
    """
    Matrix product of component-major arrays: ``X`` (a, b, ...) times ``Y`` (b, c, ...).

    Each entry of the result is ``sum_k X[i, k] * Y[k, j]`` on whole (...) blocks, which
    for the 2x2 and 3x3 matrices of a rollout is far faster than a batched ``@`` over
    N B tiny matrices. The trailing shapes broadcast.
    """
    a, b = X.shape[:2]
    c = Y.shape[1]
    out = np.empty((a, c) + np.broadcast_shapes(X.shape[2:], Y.shape[2:]))
    for i in range(a):
        for j in range(c):
            acc = X[i, 0] * Y[0, j]
            for k in range(1, b):
                acc = acc + X[i, k] * Y[k, j]
            out[i, j] = acc
    return out


def tracking_error(problem: Problem, states: np.ndarray) -> np.ndarray:
    """``e_k = q_k - q^d(t_k)`` with the heading error wrapped to (-pi, pi]; shape (B, N+1, 3)."""
    e = states - problem.reference[None]
    e[..., 2] = model.wrap_angle(e[..., 2])
    return e


def cost(problem: Problem, states: np.ndarray, e: np.ndarray | None = None) -> np.ndarray:
    """
    Return the discrete cost J of (12) for each rollout, shape (B,).

    ``e`` is :func:`tracking_error` of ``states`` when the caller has it already.
    """
    if e is None:
        e = tracking_error(problem, states)
    # e^T Q e component by component (Q is diagonal), then a sum along a C-contiguous
    # last axis: each rollout's J is the same in any batch and any memory layout
    per_step = np.empty(e.shape[:2])  # (B, N+1)
    np.multiply(e[..., 0] * e[..., 0], problem.Q[0], out=per_step)
    for i in (1, 2):
        per_step += (e[..., i] * e[..., i]) * problem.Q[i]
    per_step *= problem.weights
    running = 0.5 * np.sum(per_step, axis=-1)
    terminal = 0.5 * np.sum(e[:, -1] * e[:, -1] * problem.P, axis=-1)
    return running + terminal


def sum_of_outer_products(g: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """
    ``sum_k g_k phi_k^T`` for ``g`` (B, N, a) and ``phi`` (B, N, m): shape (B, a, m).

    Each entry is one product of two (B, N) arrays summed along its C-contiguous last
    axis, the steps, so that NumPy's pairwise summation runs in the same order whatever
    B and the layout of the inputs; the (B, N, a, m) array of all products is never formed.
    """
    g_t = np.ascontiguousarray(np.moveaxis(g, -1, 0))  # (a, B, N)
    phi_t = np.ascontiguousarray(np.moveaxis(phi, -1, 0))  # (m, B, N)
    out = np.empty((g.shape[0], g.shape[2], phi.shape[2]))
    for i in range(g_t.shape[0]):
        for j in range(phi_t.shape[0]):
            out[:, i, j] = np.sum(g_t[i] * phi_t[j], axis=-1)
    return out


def position_error_integral(problem: Problem, states: np.ndarray) -> np.ndarray:
    """
    Return the paper's tracking error (4).

    ``E = int ||p - p^d|| dt`` by the trapezoid rule [m s].
    """
    e = states[..., :2] - problem.reference[None, :, :2]
    return np.einsum("k,bk->b", problem.weights, np.linalg.norm(e, axis=-1))


def final_position_error(problem: Problem, states: np.ndarray) -> np.ndarray:
    """Distance [m] of each rollout's last position from the reference's, shape (B,)."""
    return np.linalg.norm(states[:, -1, :2] - problem.reference[-1, :2], axis=-1)


def metrics(problem: Problem, K) -> dict:
    """J, E, final position error and peak wheel speed of one gain (plain floats)."""
    K = as_batch(K, problem.features)
    if K.shape[0] != 1:
        raise ValueError("metrics() takes a single gain")
    ro = simulate(problem, K)
    final = final_position_error(problem, ro.states)[0]
    return {"J": float(cost(problem, ro.states)[0]),
            "E": float(position_error_integral(problem, ro.states)[0]),
            "final_position_error": float(final),
            "max_wheel_speed": float(np.max(np.abs(ro.inputs))) if ro.inputs.size else 0.0,
            "states": ro.states[0], "inputs": ro.inputs[0]}
