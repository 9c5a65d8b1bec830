r"""
Batched closed-loop rollout of ``u = sat(u_ff + K phi(q, r))`` and the costs J and E.

The closed loop is the sampled-data version of the paper's feedback model (7):

.. math::

    u_k = \mathrm{sat}(u_{ff,k} + K \phi(q_k, r_k)), \qquad q_{k+1} = F(q_k, u_k),
    \qquad k = 0 .. N-1,

where ``F`` is the exact arc of :mod:`ddmr_lti_controller.step_model` over one control
period ``h``, ``r_k`` the reference row ``[x_d, y_d, theta_d, v_r, omega_r](t_k)`` and
``u_ff`` the feed-forward of :mod:`ddmr_lti_controller.feedforward` (zero for the
paper's law ``u = sat(K q)``). The cost is the discrete form of (12), with trapezoid weights
``w_k`` on ``t_k = k h``,

.. math::

    J = \sum_{k=0}^{N} w_k \tfrac12 e_k^T Q e_k + \tfrac12 e_N^T P e_N,
    \qquad e_k = q_k - q^d(t_k),

the heading component of ``e_k`` being wrapped to (-pi, pi]. The paper's
tracking error (4) is ``E = sum_k w_k ||e_{xy,k}||`` (trapezoid).

Every step is the one model of :mod:`ddmr_lti_controller.step_model`: a batch of gains
``K`` (B, 2, m) runs in the compiled loops of :mod:`ddmr_lti_controller.kernel` (imported
on first use, so that building a :class:`Problem` loads no compiler), and one step of one
robot in :func:`closed_loop_step`, uncompiled.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from . import step_model as sm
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
    feedforward : str
        Feed-forward mode (:data:`feedforward.FEEDFORWARD_MODES`).
    latency_compensation : float
        ``tau_c`` [s] in ``[0, h]``: the law is evaluated at the pose predicted ``tau_c``
        ahead by the arc of the command in force (:func:`step_model.predict_pose`), against
        the row ``tau_c`` ahead (:func:`step_model.row_ahead`). 0: none.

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
    feedforward: str = "none"
    latency_compensation: float = 0.0
    #: Rows ``[x_d, y_d, theta_d, v_r, omega_r]`` at ``t_k``, shape (N+1, 5): the pose
    #: ``q^d(t_k)`` and the twist of the arc from it to ``q^d(t_{k+1})``
    #: (:func:`step_model.arc_twist`; zero at ``t_N``, where the reference ends), the
    #: controller's definition (:mod:`reference`). Derived, computed once when the Problem is
    #: built (also by ``dataclasses.replace``).
    reference_rows: np.ndarray = field(init=False, repr=False, compare=False)
    #: Feed-forward wheel speeds ``u_ff,k`` [rad/s], shape (N, 2); derived, as above.
    u_ff: np.ndarray = field(init=False, repr=False, compare=False)
    #: The rows the law compares with, ``latency_compensation`` ahead (N+1, 5); derived.
    law_rows: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        ref = np.asarray(self.reference, dtype=float)
        rows = np.zeros((ref.shape[0], 5))
        rows[:, :3] = ref
        for k in range(ref.shape[0] - 1):
            rows[k, 3:] = sm.arc_twist(*(float(x) for x in ref[k]),
                                       *(float(x) for x in ref[k + 1]), self.h)
        object.__setattr__(self, "reference_rows", rows)
        object.__setattr__(self, "u_ff", feedforward(self.feedforward, rows, self.robot))
        tau = float(self.latency_compensation)
        if not 0.0 <= tau <= self.h:
            raise ValueError(f"latency_compensation must be in [0, h = {self.h}] s, got {tau}")
        ahead = rows.copy()
        if tau > 0.0:
            for k in range(rows.shape[0]):
                sm.row_ahead(rows[k], tau, ahead[k])
        object.__setattr__(self, "law_rows", ahead)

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
        return cls(robot=scenario.robot, h=h,
                   q0=np.asarray(scenario.initial_pose if initial_pose is None else initial_pose,
                                 float),
                   reference=scenario.reference(), weights=trapezoid_weights(n, h),
                   Q=np.asarray(scenario.Q, float), P=np.asarray(scenario.P, float),
                   features=scenario.features, saturation=scenario.saturation,
                   feedforward=scenario.feedforward_mode,
                   latency_compensation=scenario.latency_compensation)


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
    J : ndarray (B,)
        The cost (12) of each rollout, as the loop computed it.
    observed : ndarray (B, N, 3) or None
        The pose the law saw at each step (``q_k + n_k``, or the encoders' odometry).

    """

    states: np.ndarray
    inputs: np.ndarray
    raw_inputs: np.ndarray
    J: np.ndarray
    observed: np.ndarray | None = None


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
    actuation_latency : ndarray (B,) or None
        ``tau`` [s] in ``[0, h]`` of each rollout: the command computed from the odometry
        at ``t_k`` acts from ``t_k + tau``, the previous one before that (none before the
        first): two exact arcs per period. None: no latency.
    wheel_slip : ndarray (B, N, 2) or None
        Factors in ``(0, 1]`` of each rollout, step and wheel: over period k each wheel
        turns at ``f_k,i`` times its commanded speed (slip). None: no slip.
    motor_time_constant : ndarray (B,) or None
        ``T_m`` [s] of each rollout's first-order wheel-speed lag, ``T_m m' = u - m``
        (:func:`step_model.lag_step`, the robot starts at rest); 0 or None: the wheels
        take each command at once.
    encoder_resolution : ndarray (B,) or None
        Counts per wheel revolution N of each rollout: the law sees the odometry of the
        wheels' rotation floored to whole counts of ``2 pi / N``, integrated once per
        period (one exact arc of the period's count differences), not the true pose. The
        encoders count the rotation that moves the robot (slip included) and the
        odometry uses the robot's own geometry: its errors are the quantisation and the
        one arc per period where the robot drove two (latency) or a lag's spiral (below
        1 mm over these runs), not a drift by a wrong geometry or by slip, an error no
        feedback on the odometry could see. 0 or None: it sees the true pose.
    encoder_phase : ndarray (B, 2) or None
        Initial wheel angles in counts, in ``[0, 1)`` (None: 0).

    The gradient treats the odometry's error ``o_k - q_k`` of the encoders as a fixed
    realisation, as it does the noise: the floor has derivative 0 almost everywhere, which
    would hide the feedback from the gradient.

    """

    q0: np.ndarray | None = None
    wheel_to_twist: np.ndarray | None = None
    measurement_noise: np.ndarray | None = None
    actuation_latency: np.ndarray | None = None
    wheel_slip: np.ndarray | None = None
    motor_time_constant: np.ndarray | None = None
    encoder_resolution: np.ndarray | None = None
    encoder_phase: np.ndarray | None = None

    @property
    def size(self) -> int | None:
        """B when any field is set (they must agree), None for the nominal plant."""
        sizes = {np.shape(getattr(self, f.name))[0] for f in dataclasses.fields(self)
                 if getattr(self, f.name) is not None}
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


def total_noise(measurement_noise, plant: Plant, B: int, N: int):
    """``measurement_noise`` plus the plant's, broadcast to (B, N, 3); None when both are."""
    parts = [np.broadcast_to(np.asarray(n, float), (B, N, 3))
             for n in (measurement_noise, plant.measurement_noise) if n is not None]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else parts[0] + parts[1]


def simulate(problem: Problem, K, measurement_noise=None, plant: Plant | None = None) -> Rollout:
    """
    Roll the closed loop ``u_k = sat(u_ff,k + K phi(q_k + n_k, r_k))`` forward for every gain.

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`Problem.from_scenario`).
    K : array_like (2, m) or (B, 2, m)
        The gain, or a batch of B gains.
    measurement_noise : array_like (N, 3) or (B, N, 3), optional
        Odometry noise ``n_k``: the law sees ``q_k + n_k`` while the robot moves from the
        true ``q_k``.
    plant : Plant, optional
        Per-rollout initial poses, robots and noise (:class:`Plant`; its noise adds to
        ``measurement_noise``).

    """
    from .kernel import run_closed_loop  # noqa: PLC0415 - the compiler only where it runs

    K = as_batch(K, problem.features)
    B = K.shape[0]
    plant = Plant.of_batch(plant, B)
    if measurement_noise is not None:
        plant = dataclasses.replace(
            plant, measurement_noise=total_noise(measurement_noise, plant, B, problem.n_steps))
    J, _, states, inputs, raw, seen = run_closed_loop(problem, K, plant, gradient=False,
                                                      store=True)
    return Rollout(states, inputs, raw, J, seen)


def closed_loop_step(problem: Problem, K, k: int, q, wheel_to_twist=None) -> tuple:
    """
    One period of the closed loop for one robot, uncompiled: ``q_{k+1}`` and ``u_k``.

    The functions of :mod:`step_model` in the order of the kernel's loop: the features of
    ``q`` and the reference row ``k``, ``z = K phi + u_ff,k``, the saturation, the wheels'
    twist (``wheel_to_twist`` (2, 2), None: the nominal robot) and the exact arc.
    """
    K = np.asarray(K, dtype=float).reshape(2, problem.features.dim)
    feats = problem.features
    phi, D = np.empty(feats.dim), np.empty((feats.dim, 3))
    feats.map.function(float(q[0]), float(q[1]), float(q[2]), problem.reference_rows[k],
                       feats.observed_index, phi, D)
    z0, z1 = sm.law_input(K, phi, problem.u_ff[k, 0], problem.u_ff[k, 1])
    u0, u1, *_ = sm.saturate(z0, z1, problem.robot.max_wheel_speed,
                             problem.saturation == "scale")
    if wheel_to_twist is None:
        v, omega = sm.wheels_to_twist(u0, u1, problem.robot.wheel_radius,
                                      problem.robot.wheel_base)
    else:
        T = wheel_to_twist
        v, omega = sm.wheels_to_twist_by(u0, u1, T[0, 0], T[0, 1], T[1, 0], T[1, 1])
    x, y, theta, *_ = sm.arc_step(float(q[0]), float(q[1]), float(q[2]), v, omega, problem.h)
    return np.array([x, y, theta]), np.array([u0, u1])


def tracking_error(problem: Problem, states: np.ndarray) -> np.ndarray:
    """``e_k = q_k - q^d(t_k)`` with the heading error wrapped to (-pi, pi]; shape (B, N+1, 3)."""
    from .kernel import wrap_array  # noqa: PLC0415 - the compiler only where it runs

    e = states - problem.reference[None]
    e[..., 2] = wrap_array(e[..., 2])
    return e


def cost(problem: Problem, states: np.ndarray) -> np.ndarray:
    """
    Return the discrete cost J of (12) for each rollout, shape (B,).

    :func:`kernel.trajectory_cost`, the sum every compiled loop computes, so a trajectory
    driven over DDS is scored exactly as its offline prediction.
    """
    from .kernel import cost_of_states  # noqa: PLC0415 - the compiler only where it runs

    return cost_of_states(problem, states)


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
    return {"J": float(ro.J[0]),
            "E": float(position_error_integral(problem, ro.states)[0]),
            "final_position_error": float(final),
            "max_wheel_speed": float(np.max(np.abs(ro.inputs))) if ro.inputs.size else 0.0,
            "states": ro.states[0], "inputs": ro.inputs[0]}
