r"""
The compiled loops of the synthesis: closed-loop rollouts, the cost J and its exact adjoint.

Every per-step rule is a function of :mod:`ddmr_lti_controller.step_model`; this module
only registers those functions with numba (``numba.extending.register_jitable``) and calls
them from three loops, one rollout at a time:

- :func:`value_and_grad`: ``J`` and ``dJ/dK`` of the closed loop (and, on request, its
  states and inputs: :func:`simulate`);
- :func:`open_loop_value_and_grad`: ``J`` and ``dJ/dU`` of an open-loop input sequence,
  for the lower bound J*;
- :func:`wrap_array`: the heading wrap over an array.

For rollout b, with the pose the law sees ``s_k = q_k + n_k``:

.. math::

    z_k = u_{ff,k} + K \phi(s_k, r_k), \quad u_k = \mathrm{sat}(z_k), \quad
    [v_k, \omega_k] = T u_k, \quad q_{k+1} = F(q_k, v_k, \omega_k),

``F`` the exact arc, ``J`` the trapezoid cost (12) of :func:`rollout.cost`, and backwards
(the discrete costate, counterpart of the paper's (16))

.. math::

    \lambda_N = (w_N Q + P) e_N, \quad g_k = S_k^T B_k^T \lambda_{k+1}, \quad
    \lambda_k = w_k Q e_k + A_k^T \lambda_{k+1} + D_k^T K^T g_k, \quad
    \frac{\partial J}{\partial K} = \sum_k g_k \phi_k^T

(the discrete counterpart of (18)), ``A_k = dF/dq``, ``B_k = dF/du`` with ``T``,
``S_k = dsat/dz`` and ``D_k = dphi/dq`` at ``s_k``. A rollout's numbers do not depend on
the batch it is computed in. The vectorised NumPy adjoint of the test suite
(``test/numpy_oracle.py``, a second derivation) is held to these to round-off.

Each loop is compiled once per feature map on first use (a few seconds) and cached beside
this file. numba's cache checks only this file's time stamp, not the model's, so the key
of every loop also holds :data:`MODEL_VERSION`, the hash of the model's source: a changed
model is compiled again, never loaded stale.
"""
from __future__ import annotations

import hashlib
import inspect

import numba
import numpy as np
from numba.extending import register_jitable

from . import step_model as sm
from .features import MAPS


def trajectory_cost(states, rows, w, Q, P, e):
    r"""
    Return the cost (12) of one trajectory and write its errors ``e`` (N+1, 3).

    ``J = sum_k w_k 1/2 e_k^T Q e_k + 1/2 e_N^T P e_N`` with ``e_k = q_k - q^d(t_k)``, the
    heading error wrapped (:func:`step_model.wrap`), ``w_k`` the trapezoid weights and
    ``Q``, ``P`` diagonals. The one definition: every loop here, and
    :func:`rollout.cost`, run it.
    """
    N = rows.shape[0] - 1
    cost = 0.0
    for k in range(N + 1):
        for i in range(3):
            e[k, i] = states[k, i] - rows[k, i]
        e[k, 2] = sm.wrap(e[k, 2])
        cost += 0.5 * w[k] * ((e[k, 0] * e[k, 0]) * Q[0] + (e[k, 1] * e[k, 1]) * Q[1]
                              + (e[k, 2] * e[k, 2]) * Q[2])
    return cost + 0.5 * (e[N, 0] * e[N, 0] * P[0] + e[N, 1] * e[N, 1] * P[1]
                         + e[N, 2] * e[N, 2] * P[2])


for _function in (sm.wrap, sm.sinc_half, sm.sinc_half_derivative, sm.arc_step, sm.arc_jacobian,
                  sm.predict_pose, sm.lag_panels, sm.lag_decay, sm.lag_motor, sm.lag_angle,
                  sm.lag_step, sm.lag_vjp, sm.encoder_counts, sm.saturate, sm.wheels_to_twist,
                  sm.wheels_to_twist_by, sm.law_input, sm.schedule_node, trajectory_cost,
                  *(m.function for m in MAPS.values())):
    register_jitable(_function)


def model_source(maps=MAPS) -> str:
    """Return the source the loops compile: step_model, the cost and every map's function."""
    return (inspect.getsource(sm) + inspect.getsource(trajectory_cost)
            + "".join(inspect.getsource(m.function) for m in maps.values()))


#: Hash of :func:`model_source`, part of every compiled loop's cache key; a map's loop adds
#: its own function's source (:func:`loop_version`).
MODEL_VERSION = hashlib.sha256(model_source().encode()).hexdigest()


def loop_version(feature) -> str:
    """Return the cache-key part of a map's loop: the model's hash and its function's source."""
    return hashlib.sha256((MODEL_VERSION + inspect.getsource(feature)).encode()).hexdigest()


def plant_twist(u0, u1, nominal, r, base, T, b):
    """``[v, omega]`` of wheel speeds on rollout ``b``'s robot: model (1), or its ``T_b``."""
    if nominal:
        return sm.wheels_to_twist(u0, u1, r, base)
    return sm.wheels_to_twist_by(u0, u1, T[b, 0, 0], T[b, 0, 1], T[b, 1, 0], T[b, 1, 1])


register_jitable(plant_twist)


def _closed_loop_kernel(feature):
    """Compile the closed loop of one feature map ``feature`` (a :mod:`step_model` function)."""
    version = loop_version(feature)  # the map's function may live outside step_model

    def closed_loop(K, index, q0, T, nominal, r, base, noisy, noise, delayed, tau, slippy, slip,
                    any_lag, tmc, any_encoder, resolution, phase, comp, rows, law_rows, u_ff, w,
                    Q, P, h, umax, scale, gradient, store, J, G, states_out, inputs_out, raw_out,
                    seen_out):
        if len(version) == 0:  # the model's hash, in the cache key
            return
        B, m = K.shape[0], K.shape[2]
        N = rows.shape[0] - 1
        compensated = comp > 0.0
        for b in numba.prange(B):  # the rollouts are independent: both cores
            # scratch of this rollout (each thread its own)
            states = np.empty((N + 1, 3))
            phis = np.empty((N, m))
            Ds = np.empty((N, m, 3))
            Ss = np.empty((N, 4))
            vw = np.empty((N, 2))
            arcs = np.empty((N, 3))  # sigma, cos m, sin m
            before = np.empty((N, 3))  # delayed: the parts of the arc of the previous command
            vwp = np.empty((N, 2))  # delayed: the twist of the previous command in period k
            prev = np.zeros(2)  # the previous saturated command [rad/s]
            us = np.empty((N, 2))  # the saturated commands [rad/s]
            predicted = np.empty((N, 3))  # compensated: the prediction arc (sigma, cos, sin m)
            motor = np.empty((N + 1, 2))  # lagged: the wheel speeds at t_k [rad/s]
            mid_motor = np.empty((N, 2))  # lagged and delayed: the wheel speeds at t_k + tau
            mid_heading = np.empty(N)  # lagged and delayed: the heading at t_k + tau [rad]
            odo = np.empty(3)  # quantised: the odometry's pose
            angle = np.empty(2)  # quantised: the wheel angles [rad]
            counts = np.empty(2)  # quantised: the encoders' counts
            e = np.empty((N + 1, 3))
            tick = 1.0  # quantised: one count [rad]
            tb = tau[b] if delayed else 0.0  # actuation latency [s]
            lagged = any_lag and tmc[b] > 0.0  # this member's wheels lag ...
            tm = tmc[b] if lagged else 1.0  # ... with this time constant [s]
            quantised = any_encoder and resolution[b] > 0.0  # it sees its encoders' odometry
            prev[0] = prev[1] = 0.0  # no command before the first
            for i in range(3):
                states[0, i] = q0[b, i]
                odo[i] = q0[b, i]
            motor[0, 0] = motor[0, 1] = 0.0  # the robot starts at rest
            if quantised:
                tick = 2.0 * np.pi / resolution[b]  # one count [rad]
                for i in range(2):
                    angle[i] = phase[b, i] * tick
                    counts[i] = sm.encoder_counts(angle[i], tick)
            for k in range(N):
                if quantised:  # the odometry of the encoders, s_k = o_k + n_k
                    s0, s1, s2 = odo[0], odo[1], odo[2]
                else:  # the pose the law sees, s_k = q_k + n_k
                    s0, s1, s2 = states[k, 0], states[k, 1], states[k, 2]
                if noisy:
                    s0, s1, s2 = s0 + noise[b, k, 0], s1 + noise[b, k, 1], s2 + noise[b, k, 2]
                if compensated:  # the law at the pose comp ahead, by the command in force
                    p0, p1, p2, predicted[k, 0], predicted[k, 1], predicted[k, 2] = (
                        sm.predict_pose(s0, s1, s2, prev[0], prev[1], r, base, comp))
                    feature(p0, p1, p2, law_rows[k], index, phis[k], Ds[k])
                else:
                    feature(s0, s1, s2, rows[k], index, phis[k], Ds[k])
                z0, z1 = sm.law_input(K[b], phis[k], u_ff[k, 0], u_ff[k, 1])
                u0, u1, Ss[k, 0], Ss[k, 1], Ss[k, 2], Ss[k, 3] = sm.saturate(z0, z1, umax, scale)
                f0, f1 = (slip[b, k, 0], slip[b, k, 1]) if slippy else (1.0, 1.0)
                e0, e1 = (f0 * u0, f1 * u1) if slippy else (u0, u1)  # the wheels' effective
                v, omega = plant_twist(e0, e1, nominal, r, base, T, b)
                vw[k, 0], vw[k, 1] = v, omega
                us[k, 0], us[k, 1] = u0, u1
                if lagged:  # the wheel speeds relax to the command in force (two segments)
                    x0, x1, x2 = states[k, 0], states[k, 1], states[k, 2]
                    m0, m1 = motor[k, 0], motor[k, 1]
                    if delayed:  # towards the previous command for tau
                        va, wa = plant_twist(f0 * m0, f1 * m1, nominal, r, base, T, b)
                        vp, wp = plant_twist(f0 * prev[0], f1 * prev[1], nominal, r, base, T, b)
                        x0, x1, x2 = sm.lag_step(x0, x1, x2, va, wa, vp, wp, tm, tb)
                        decay = sm.lag_decay(tm, tb)
                        if quantised:
                            angle[0] += f0 * sm.lag_angle(m0, prev[0], tm, tb, decay)
                            angle[1] += f1 * sm.lag_angle(m1, prev[1], tm, tb, decay)
                        m0 = sm.lag_motor(m0, prev[0], decay)
                        m1 = sm.lag_motor(m1, prev[1], decay)
                        mid_motor[k, 0], mid_motor[k, 1], mid_heading[k] = m0, m1, x2
                    va, wa = plant_twist(f0 * m0, f1 * m1, nominal, r, base, T, b)
                    states[k + 1, 0], states[k + 1, 1], states[k + 1, 2] = sm.lag_step(
                        x0, x1, x2, va, wa, v, omega, tm, h - tb)
                    decay = sm.lag_decay(tm, h - tb)
                    if quantised:
                        angle[0] += f0 * sm.lag_angle(m0, u0, tm, h - tb, decay)
                        angle[1] += f1 * sm.lag_angle(m1, u1, tm, h - tb, decay)
                    motor[k + 1, 0] = sm.lag_motor(m0, u0, decay)
                    motor[k + 1, 1] = sm.lag_motor(m1, u1, decay)
                elif delayed:  # the previous command for tau (none before the first)
                    if k == 0:
                        vp, wp = 0.0, 0.0
                    elif slippy:  # the previous command, slipping as the wheels do now
                        pu0, pu1 = f0 * prev[0], f1 * prev[1]
                        vp, wp = plant_twist(pu0, pu1, nominal, r, base, T, b)
                    else:
                        vp, wp = vw[k - 1, 0], vw[k - 1, 1]
                    vwp[k, 0], vwp[k, 1] = vp, wp
                    p0, p1, p2, before[k, 0], before[k, 1], before[k, 2] = sm.arc_step(
                        states[k, 0], states[k, 1], states[k, 2], vp, wp, tb)
                    (states[k + 1, 0], states[k + 1, 1], states[k + 1, 2], arcs[k, 0],
                     arcs[k, 1], arcs[k, 2]) = sm.arc_step(p0, p1, p2, v, omega, h - tb)
                    if quantised:
                        angle[0] += f0 * (prev[0] * tb + u0 * (h - tb))
                        angle[1] += f1 * (prev[1] * tb + u1 * (h - tb))
                else:
                    (states[k + 1, 0], states[k + 1, 1], states[k + 1, 2], arcs[k, 0],
                     arcs[k, 1], arcs[k, 2]) = sm.arc_step(states[k, 0], states[k, 1],
                                                           states[k, 2], v, omega, h)
                    if quantised:
                        angle[0] += e0 * h
                        angle[1] += e1 * h
                if quantised:  # the odometry: the counts by the exact arc, the robot's geometry
                    n_r = sm.encoder_counts(angle[0], tick)
                    n_l = sm.encoder_counts(angle[1], tick)
                    d_r, d_l = (n_r - counts[0]) * tick / h, (n_l - counts[1]) * tick / h
                    ov, ow = plant_twist(d_r, d_l, nominal, r, base, T, b)
                    counts[0], counts[1] = n_r, n_l
                    odo[0], odo[1], odo[2], _, _, _ = sm.arc_step(odo[0], odo[1], odo[2], ov,
                                                                  ow, h)
                prev[0], prev[1] = u0, u1
                if store:
                    inputs_out[b, k, 0], inputs_out[b, k, 1] = u0, u1
                    raw_out[b, k, 0], raw_out[b, k, 1] = z0, z1
                    seen_out[b, k, 0], seen_out[b, k, 1], seen_out[b, k, 2] = s0, s1, s2
            if store:
                for k in range(N + 1):
                    for i in range(3):
                        states_out[b, k, i] = states[k, i]
            J[b] = trajectory_cost(states, rows, w, Q, P, e)
            if not gradient:
                continue
            lam0 = w[N] * Q[0] * e[N, 0] + P[0] * e[N, 0]  # lambda_N = (w_N Q + P) e_N
            lam1 = w[N] * Q[1] * e[N, 1] + P[1] * e[N, 1]
            lam2 = w[N] * Q[2] * e[N, 2] + P[2] * e[N, 2]
            mu0 = mu1 = 0.0  # lagged: the costate of the wheel speeds (no cost on them)
            for i in range(2):
                for j in range(m):
                    G[b, i, j] = 0.0
            c0 = c1 = 0.0  # delayed: dJ/du_k through the next period's first arc
            pc0 = pc1 = 0.0  # compensated: dJ/du_k through the next period's prediction
            hk = h - tb  # the duration of this command's arc within its own period
            for k in range(N - 1, -1, -1):
                f0, f1 = (slip[b, k, 0], slip[b, k, 1]) if slippy else (1.0, 1.0)
                if lagged:  # back through the segment of this command, then the previous one
                    if delayed:  # this command's segment starts at t_k + tau
                        m0, m1 = mid_motor[k, 0], mid_motor[k, 1]
                    else:
                        m0, m1 = motor[k, 0], motor[k, 1]
                    heading = mid_heading[k] if delayed else states[k, 2]
                    va, wa = plant_twist(f0 * m0, f1 * m1, nominal, r, base, T, b)
                    a, gv0, gw0, gvu, gwu = sm.lag_vjp(heading, va, wa, vw[k, 0], vw[k, 1], tm,
                                                       hk, lam0, lam1, lam2)
                    decay = sm.lag_decay(tm, hk)
                    t0 = (gvu * T[b, 0, 0] + gwu * T[b, 1, 0]) * f0 + (1.0 - decay) * mu0
                    t1 = (gvu * T[b, 0, 1] + gwu * T[b, 1, 1]) * f1 + (1.0 - decay) * mu1
                    mu0 = (gv0 * T[b, 0, 0] + gw0 * T[b, 1, 0]) * f0 + decay * mu0
                    mu1 = (gv0 * T[b, 0, 1] + gw0 * T[b, 1, 1]) * f1 + decay * mu1
                    lam2 += a
                    if delayed:
                        t0 += c0
                        t1 += c1
                        p0, p1 = (us[k - 1, 0], us[k - 1, 1]) if k > 0 else (0.0, 0.0)
                        va, wa = plant_twist(f0 * motor[k, 0], f1 * motor[k, 1], nominal, r,
                                             base, T, b)
                        vp, wp = plant_twist(f0 * p0, f1 * p1, nominal, r, base, T, b)
                        a, gv0, gw0, gvu, gwu = sm.lag_vjp(states[k, 2], va, wa, vp, wp, tm, tb,
                                                           lam0, lam1, lam2)
                        decay = sm.lag_decay(tm, tb)
                        c0 = (gvu * T[b, 0, 0] + gwu * T[b, 1, 0]) * f0 + (1.0 - decay) * mu0
                        c1 = (gvu * T[b, 0, 1] + gwu * T[b, 1, 1]) * f1 + (1.0 - decay) * mu1
                        mu0 = (gv0 * T[b, 0, 0] + gw0 * T[b, 1, 0]) * f0 + decay * mu0
                        mu1 = (gv0 * T[b, 0, 1] + gw0 * T[b, 1, 1]) * f1 + decay * mu1
                        lam2 += a
                    n0 = w[k] * Q[0] * e[k, 0] + lam0
                    n1 = w[k] * Q[1] * e[k, 1] + lam1
                    n2 = w[k] * Q[2] * e[k, 2] + lam2
                else:
                    a02, a12, bv0, bv1, bw0, bw1 = sm.arc_jacobian(
                        vw[k, 0], vw[k, 1], hk, arcs[k, 0], arcs[k, 1], arcs[k, 2])
                    # B_k^T lambda_{k+1} in wheel speeds: (d q'/d [v, omega] T)^T lambda
                    pv = bv0 * lam0 + bv1 * lam1
                    pw = bw0 * lam0 + bw1 * lam1 + hk * lam2
                    t0 = pv * T[b, 0, 0] + pw * T[b, 1, 0]
                    t1 = pv * T[b, 0, 1] + pw * T[b, 1, 1]
                    if slippy:  # d u_eff / d u = diag(f_k)
                        t0 *= f0
                        t1 *= f1
                    if delayed:
                        t0 += c0
                        t1 += c1
                    n0 = w[k] * Q[0] * e[k, 0] + lam0  # A_k^T lambda: only row theta mixes
                    n1 = w[k] * Q[1] * e[k, 1] + lam1
                    n2 = w[k] * Q[2] * e[k, 2] + lam2 + a02 * lam0 + a12 * lam1
                    if delayed:  # back through the previous command's arc over tau
                        m0, m1, m2 = lam0, lam1, lam2 + a02 * lam0 + a12 * lam1  # A_2^T lambda
                        a02p, a12p, bv0p, bv1p, bw0p, bw1p = sm.arc_jacobian(
                            vwp[k, 0], vwp[k, 1], tb, before[k, 0], before[k, 1], before[k, 2])
                        pvp = bv0p * m0 + bv1p * m1
                        pwp = bw0p * m0 + bw1p * m1 + tb * m2
                        c0 = pvp * T[b, 0, 0] + pwp * T[b, 1, 0]  # dJ/du_{k-1} through period k
                        c1 = pvp * T[b, 0, 1] + pwp * T[b, 1, 1]
                        if slippy:
                            c0 *= f0
                            c1 *= f1
                        n0 = w[k] * Q[0] * e[k, 0] + m0  # (A_2 A_1)^T lambda
                        n1 = w[k] * Q[1] * e[k, 1] + m1
                        n2 = w[k] * Q[2] * e[k, 2] + m2 + a02p * m0 + a12p * m1
                if compensated:
                    t0 += pc0
                    t1 += pc1
                g0 = Ss[k, 0] * t0 + Ss[k, 2] * t1  # g_k = S_k^T B_k^T lambda_{k+1}
                g1 = Ss[k, 1] * t0 + Ss[k, 3] * t1
                d0 = d1 = d2 = 0.0  # D_k^T K^T g_k: dJ/d(the pose the law saw)
                for j in range(m):
                    G[b, 0, j] += g0 * phis[k, j]  # dJ/dK = sum_k g_k phi_k^T
                    G[b, 1, j] += g1 * phis[k, j]
                    c = K[b, 0, j] * g0 + K[b, 1, j] * g1  # (K^T g_k)_j, then D_k^T
                    d0 += Ds[k, j, 0] * c
                    d1 += Ds[k, j, 1] * c
                    d2 += Ds[k, j, 2] * c
                if compensated:  # back through the prediction's arc, to s_k and u_{k-1}
                    p0, p1 = (us[k - 1, 0], us[k - 1, 1]) if k > 0 else (0.0, 0.0)
                    pv, pw = sm.wheels_to_twist(p0, p1, r, base)
                    a02, a12, bv0, bv1, bw0, bw1 = sm.arc_jacobian(
                        pv, pw, comp, predicted[k, 0], predicted[k, 1], predicted[k, 2])
                    x0 = bv0 * d0 + bv1 * d1
                    x1 = bw0 * d0 + bw1 * d1 + comp * d2
                    pc0 = (0.5 * r) * x0 + (r / base) * x1  # T_nominal^T
                    pc1 = (0.5 * r) * x0 - (r / base) * x1
                    d2 += a02 * d0 + a12 * d1
                lam0, lam1, lam2 = n0 + d0, n1 + d1, n2 + d2

    return numba.njit(cache=True, error_model="numpy", parallel=True)(closed_loop)


def _open_loop_kernel():
    """Compile J and ``dJ/dU`` of open-loop input sequences (no feedback, no saturation)."""
    version = MODEL_VERSION

    def open_loop(U, q0, T, r, base, rows, w, Q, P, h, J, G, states_out):
        if len(version) == 0:  # the model's hash, in the cache key
            return
        B, N = U.shape[0], U.shape[1]
        states = np.empty((N + 1, 3))
        vw = np.empty((N, 2))
        arcs = np.empty((N, 3))
        e = np.empty((N + 1, 3))
        for b in range(B):
            for i in range(3):
                states[0, i] = q0[i]
            for k in range(N):
                v, omega = sm.wheels_to_twist(U[b, k, 0], U[b, k, 1], r, base)
                vw[k, 0], vw[k, 1] = v, omega
                (states[k + 1, 0], states[k + 1, 1], states[k + 1, 2], arcs[k, 0], arcs[k, 1],
                 arcs[k, 2]) = sm.arc_step(states[k, 0], states[k, 1], states[k, 2], v, omega, h)
            for k in range(N + 1):
                for i in range(3):
                    states_out[b, k, i] = states[k, i]
            J[b] = trajectory_cost(states, rows, w, Q, P, e)
            lam0 = w[N] * Q[0] * e[N, 0] + P[0] * e[N, 0]
            lam1 = w[N] * Q[1] * e[N, 1] + P[1] * e[N, 1]
            lam2 = w[N] * Q[2] * e[N, 2] + P[2] * e[N, 2]
            for k in range(N - 1, -1, -1):
                a02, a12, bv0, bv1, bw0, bw1 = sm.arc_jacobian(vw[k, 0], vw[k, 1], h, arcs[k, 0],
                                                               arcs[k, 1], arcs[k, 2])
                pv = bv0 * lam0 + bv1 * lam1
                pw = bw0 * lam0 + bw1 * lam1 + h * lam2
                G[b, k, 0] = pv * T[0, 0] + pw * T[1, 0]  # dJ/du_k = B_k^T lambda_{k+1}
                G[b, k, 1] = pv * T[0, 1] + pw * T[1, 1]
                n2 = w[k] * Q[2] * e[k, 2] + lam2 + a02 * lam0 + a12 * lam1
                lam0 = w[k] * Q[0] * e[k, 0] + lam0
                lam1 = w[k] * Q[1] * e[k, 1] + lam1
                lam2 = n2

    return numba.njit(cache=True, error_model="numpy")(open_loop)


def _cost_kernel():
    """Compile :func:`trajectory_cost` over a batch of trajectories (B, N+1, 3)."""
    version = MODEL_VERSION

    def costs(states, rows, w, Q, P, J):
        if len(version) == 0:  # the model's hash, in the cache key
            return
        e = np.empty((rows.shape[0], 3))
        for b in range(states.shape[0]):
            J[b] = trajectory_cost(states[b], rows, w, Q, P, e)

    return numba.njit(cache=True, error_model="numpy")(costs)


def _wrap_kernel():
    """Compile :func:`step_model.wrap` over a flat array."""
    version = MODEL_VERSION

    def wrap_flat(a, out):
        if len(version) == 0:  # the model's hash, in the cache key
            return
        for i in range(a.shape[0]):
            out[i] = sm.wrap(a[i])

    return numba.njit(cache=True, error_model="numpy")(wrap_flat)


#: Most encoder counts per wheel revolution a plant may have (a count of at least 6e-9 rad).
MAX_ENCODER_RESOLUTION = 1e9

_CLOSED_LOOPS = {}
_OPEN_LOOP = []
_WRAP = []
_COST = []


def cost_of_states(problem, states) -> np.ndarray:
    """Return the cost (12) of trajectories ``states`` (B, N+1, 3), (B,): trajectory_cost."""
    if not _COST:
        _COST.append(_cost_kernel())
    states = _array(states)
    J = np.empty(states.shape[0])
    _COST[0](states, _array(problem.reference_rows), _array(problem.weights), _array(problem.Q),
             _array(problem.P), J)
    return J


def closed_loop_kernel(kind: str):
    """Return the compiled closed loop of the feature map ``kind`` (compiled on first use)."""
    if kind not in _CLOSED_LOOPS:
        _CLOSED_LOOPS[kind] = _closed_loop_kernel(MAPS[kind].function)
    return _CLOSED_LOOPS[kind]


def wrap_array(angle) -> np.ndarray:
    """:func:`step_model.wrap` of every entry of an array [rad], same shape."""
    a = np.asarray(angle, dtype=float)
    out = np.empty(a.size)
    if not _WRAP:
        _WRAP.append(_wrap_kernel())
    _WRAP[0](np.ascontiguousarray(a).reshape(-1), out)
    return out.reshape(a.shape)


def run_closed_loop(problem, K, plant=None, gradient: bool = True, store: bool = False):
    """
    Run the compiled closed loop for a batch of gains.

    ``K`` (2, m) or (B, 2, m), an optional :class:`rollout.Plant`. Returns ``J`` (B,),
    ``dJ/dK`` (B, 2, m) (None without ``gradient``) and, with ``store``, the states
    (B, N+1, 3), inputs (B, N, 2), raw inputs (B, N, 2) and the poses the law saw
    (B, N, 3) (else None).
    """
    from .model import SATURATION_MODES  # noqa: PLC0415
    from .rollout import Plant, as_batch, total_noise  # noqa: PLC0415

    feats = problem.features
    if problem.saturation not in SATURATION_MODES:
        raise ValueError(f"saturation must be one of {SATURATION_MODES}, got "
                         f"{problem.saturation!r}")
    K = _array(as_batch(K, feats))
    B, N, m = K.shape[0], problem.n_steps, K.shape[2]
    plant = Plant.of_batch(plant, B)
    robot = problem.robot
    nominal = plant.wheel_to_twist is None
    # the adjoint's B_k uses T; the forward step of the nominal robot is model (1) itself
    T = np.broadcast_to(robot.wheel_to_twist, (B, 2, 2)) if nominal else plant.wheel_to_twist
    noise = total_noise(None, plant, B, N)
    noisy = noise is not None
    delayed = plant.actuation_latency is not None
    tau = (np.broadcast_to(np.asarray(plant.actuation_latency, float), (B,)) if delayed
           else np.zeros(1))
    inside = (tau >= 0.0) & (tau <= problem.h)
    if delayed and not inside.all():
        raise ValueError(f"actuation_latency must be in [0, h = {problem.h}] s, got "
                         f"{tau[~inside].tolist()[:5]}")
    slippy = plant.wheel_slip is not None
    slip = (np.broadcast_to(np.asarray(plant.wheel_slip, float), (B, N, 2)) if slippy
            else np.ones((1, 1, 2)))
    if slippy and not np.all((slip > 0.0) & (slip <= 1.0)):
        raise ValueError("wheel_slip factors must be in (0, 1] (the effective share of each "
                         "wheel's speed)")
    lagged = plant.motor_time_constant is not None
    tmc = (np.broadcast_to(np.asarray(plant.motor_time_constant, float), (B,)) if lagged
           else np.zeros(1))
    valid = (tmc == 0.0) | (tmc >= sm.MIN_TIME_CONSTANT)
    if not valid.all():
        raise ValueError(f"motor_time_constant must be 0 (no lag) or at least "
                         f"{sm.MIN_TIME_CONSTANT} s, got {tmc[~valid].tolist()[:5]}")
    quantised = plant.encoder_resolution is not None
    resolution = (np.broadcast_to(np.asarray(plant.encoder_resolution, float), (B,))
                  if quantised else np.zeros(1))
    if not np.all((resolution >= 0.0) & (resolution <= MAX_ENCODER_RESOLUTION)
                  & (resolution == np.round(resolution))):
        raise ValueError(f"encoder_resolution must be a whole number of counts per revolution "
                         f"in [0, {MAX_ENCODER_RESOLUTION:g}] (0: none)")
    phase = (np.zeros((B, 2)) if plant.encoder_phase is None
             else np.broadcast_to(np.asarray(plant.encoder_phase, float), (B, 2)))
    if not np.all((phase >= 0.0) & (phase < 1.0)):
        raise ValueError("encoder_phase must be in [0, 1) (a share of one count)")
    J = np.empty(B)
    G = np.empty(K.shape) if gradient else np.empty((1, 2, m))
    shapes = (((B, N + 1, 3), (B, N, 2), (B, N, 2), (B, N, 3)) if store
              else ((1, 1, 3), (1, 1, 2), (1, 1, 2), (1, 1, 3)))
    states, inputs, raw, seen = (np.empty(s) for s in shapes)
    closed_loop_kernel(feats.kind)(
        K, np.asarray(feats.observed_index, dtype=np.int64),
        _array(np.broadcast_to(problem.q0 if plant.q0 is None else plant.q0, (B, 3))),
        _array(T), nominal, float(robot.wheel_radius), float(robot.wheel_base), noisy,
        _array(noise) if noisy else np.zeros((1, 1, 3)), delayed, _array(tau), slippy,
        _array(slip), lagged, _array(tmc), quantised, _array(resolution), _array(phase),
        float(problem.latency_compensation), _array(problem.reference_rows),
        _array(problem.law_rows), _array(problem.u_ff), _array(problem.weights),
        _array(problem.Q), _array(problem.P), float(problem.h),
        float(robot.max_wheel_speed), problem.saturation == "scale", gradient, store,
        J, G, states, inputs, raw, seen)
    return J, (G if gradient else None), *((states, inputs, raw, seen) if store
                                           else (None,) * 4)


def value_and_grad(problem, K, plant=None):
    """
    J and its exact gradient for a batch of gains, compiled (module docstring).

    ``K`` (2, m) or (B, 2, m), an optional :class:`rollout.Plant`; returns ``J`` (B,) and
    ``dJ/dK`` (B, 2, m).
    """
    J, G, *_ = run_closed_loop(problem, K, plant)
    return J, G


def open_loop_value_and_grad(problem, U):
    """
    J, ``dJ/dU`` and the states of open-loop wheel-speed sequences ``U`` (B, N, 2).

    ``q_{k+1} = F(q_k, T u_k)`` from ``problem.q0``; ``U`` is applied as given (no
    saturation). The adjoint with ``K = 0``: ``dJ/du_k = B_k^T lambda_{k+1}``.
    """
    if not _OPEN_LOOP:
        _OPEN_LOOP.append(_open_loop_kernel())
    U = _array(U)
    B, N = U.shape[0], U.shape[1]
    J, G, states = np.empty(B), np.empty((B, N, 2)), np.empty((B, N + 1, 3))
    robot = problem.robot
    _OPEN_LOOP[0](U, _array(problem.q0), _array(robot.wheel_to_twist), float(robot.wheel_radius),
                  float(robot.wheel_base),
                  _array(problem.reference_rows), _array(problem.weights), _array(problem.Q),
                  _array(problem.P), float(problem.h), J, G, states)
    return J, G, states


def _array(a) -> np.ndarray:
    """
    Return ``a`` as the C-contiguous, writeable float64 array the loops are compiled for.

    numba types a read-only array (e.g. a ``np.broadcast_to`` view) apart from a writeable
    one, and would compile the loop once more for it; a copy is made only then.
    """
    return np.require(a, dtype=np.float64, requirements=["C", "W"])
