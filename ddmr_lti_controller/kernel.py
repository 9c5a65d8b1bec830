r"""
Compiled kernel of the LTI closed loop, its cost J and its exact adjoint gradient.

The same mathematics as :func:`adjoint.numpy_value_and_grad` (the vectorised NumPy
reference, whose docstrings carry the derivation), evaluated rollout by rollout in one
function compiled by numba. The NumPy version makes about fifty array calls per
step, and each call has a fixed cost of 0.4-2.5 us here, so 256 gains at N = 150 cannot go
below about 15 ms with it. Here every step of every rollout is a few dozen scalar
operations. A rollout's J and gradient do not depend on the batch it is computed in (each
rollout is its own loop), and they agree with the NumPy reference to round-off (the
sine and cosine of libm and of NumPy may differ in the last bit); a test holds them to it
for every feature map, both saturations, feed-forward and perturbed plants.

For rollout b, with the pose the law sees ``s_k = q_k + n_k``:

.. math::

    z_k = u_{ff,k} + K \phi(s_k, r_k), \quad u_k = \mathrm{sat}(z_k), \quad
    [v_k, \omega_k] = T u_k, \quad q_{k+1} = F(q_k, v_k, \omega_k),

``F`` the exact arc of :func:`model.arc_step`, ``J`` the trapezoid cost (12) of
:func:`rollout.cost`, and backwards (the discrete costate, counterpart of (16))

.. math::

    \lambda_N = (w_N Q + P) e_N, \quad g_k = S_k^T B_k^T \lambda_{k+1}, \quad
    \lambda_k = w_k Q e_k + A_k^T \lambda_{k+1} + D_k^T K^T g_k, \quad
    \frac{\partial J}{\partial K} = \sum_k g_k \phi_k^T

(the discrete counterpart of (18)), ``A_k = dF/dq``, ``B_k = dF/du`` with ``T``,
``S_k = dsat/dz`` and ``D_k = dphi/dq`` at ``s_k``.

The function is compiled on first use (a few seconds) and cached beside this file, so
later processes load it in a fraction of a second.
"""
from __future__ import annotations

import math

import numba
import numpy as np

# |x| below which d sigma / d d uses its series: the model's own threshold
from .model import _SERIES_THRESHOLD

#: Feature-map codes of the kernel, by :data:`features.FEATURE_KINDS` name.
KIND_CODES = {"pose": 0, "pose_affine": 1, "tracking_error": 2, "tracking_error_kanayama": 3}


@numba.njit(cache=True, error_model="numpy")
def _wrap(angle):
    """:func:`model.wrap_angle` of one angle [rad]: in (-pi, pi], unchanged when inside."""
    if angle > -math.pi and angle <= math.pi:
        return angle
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


@numba.njit(cache=True, error_model="numpy")
def _features(kind, index, s0, s1, s2, rows, k, phi, D):
    """
    Write ``phi[k] = phi(s, r_k)`` (m,) and ``D[k] = dphi/dq`` (m, 3) (:mod:`features`).

    Arrays are indexed in place, with no views (a view costs a reference count here).
    The pose maps leave ``D`` alone: it is the constant selection ``C`` (, 0), which the
    backward pass applies through ``index``.
    """
    if kind <= 1:  # pose, pose_affine: phi = C s (, 1)
        for j in range(index.shape[0]):
            c = index[j]
            phi[k, j] = s0 if c == 0 else (s1 if c == 1 else s2)
        if kind == 1:
            phi[k, index.shape[0]] = 1.0
        return
    for j in range(phi.shape[1]):
        for i in range(3):
            D[k, j, i] = 0.0
    dx = rows[k, 0] - s0
    dy = rows[k, 1] - s1
    c = math.cos(s2)
    sn = math.sin(s2)
    e_x = c * dx + sn * dy
    e_y = -sn * dx + c * dy
    e_th = _wrap(rows[k, 2] - s2)
    phi[k, 0], phi[k, 1], phi[k, 2] = e_x, e_y, e_th
    D[k, 0, 0], D[k, 0, 1], D[k, 0, 2] = -c, -sn, e_y
    D[k, 1, 0], D[k, 1, 1], D[k, 1, 2] = sn, -c, -e_x
    D[k, 2, 2] = -1.0
    if kind == 3:  # Kanayama's terms
        v_r = rows[k, 3]
        phi[k, 3] = v_r * e_y
        phi[k, 4] = v_r * math.sin(e_th)
        phi[k, 5] = v_r * (math.cos(e_th) - 1.0)
        for i in range(3):
            D[k, 3, i] = v_r * D[k, 1, i]
        D[k, 4, 2] = -v_r * math.cos(e_th)
        D[k, 5, 2] = v_r * math.sin(e_th)


@numba.njit(cache=True, error_model="numpy")
def _saturate(z0, z1, umax, scale, U, S, k):
    """Write ``U[k] = sat(z)`` and ``S[k] = dsat/dz`` (:func:`model.saturate_with_jacobian`)."""
    if not scale:
        U[k, 0] = min(max(z0, -umax), umax)
        U[k, 1] = min(max(z1, -umax), umax)
        S[k, 0, 0] = 1.0 if abs(z0) < umax else 0.0
        S[k, 1, 1] = 1.0 if abs(z1) < umax else 0.0
        S[k, 0, 1] = S[k, 1, 0] = 0.0
        return
    peak = max(abs(z0), abs(z1))
    if not peak > umax:
        U[k, 0], U[k, 1] = min(max(z0, -umax), umax), min(max(z1, -umax), umax)
        S[k, 0, 0], S[k, 0, 1], S[k, 1, 0], S[k, 1, 1] = 1.0, 0.0, 0.0, 1.0
        return
    factor = umax / peak
    U[k, 0] = min(max(z0 * factor, -umax), umax)
    U[k, 1] = min(max(z1 * factor, -umax), umax)
    # (umax / |z_j|) (I - z e_j^T / z_j), j the larger wheel (the first on a tie, as argmax)
    if abs(z0) >= abs(z1):
        S[k, 0, 0], S[k, 0, 1] = 0.0, 0.0
        S[k, 1, 0], S[k, 1, 1] = factor * -(z1 / z0), factor
    else:
        S[k, 0, 0], S[k, 0, 1] = factor, factor * -(z0 / z1)
        S[k, 1, 0], S[k, 1, 1] = 0.0, 0.0


@numba.njit(cache=True, error_model="numpy")
def _value_and_grad(K, kind, index, q0, T, nominal, noisy, noise, rows, u_ff, w, Q, P, h, umax,
                    scale, J, G):
    """Fill ``J`` (B,) and ``G`` (B, 2, m) for the gains ``K`` (B, 2, m); see the module doc."""
    B, m = K.shape[0], K.shape[2]
    N = rows.shape[0] - 1
    states = np.empty((N + 1, 3))
    phis = np.empty((N, m))
    Ds = np.empty((N, m, 3))
    Ss = np.empty((N, 2, 2))
    U = np.empty((N, 2))
    vw = np.empty((N, 2))
    arcs = np.empty((N, 3))  # sigma, cos m, sin m
    e = np.empty((N + 1, 3))
    for b in range(B):
        for i in range(3):
            states[0, i] = q0[b, i]
        for k in range(N):  # forward: the loop of rollout.closed_loop
            if noisy:  # the pose the law sees, s_k = q_k + n_k
                _features(kind, index, states[k, 0] + noise[b, k, 0],
                          states[k, 1] + noise[b, k, 1], states[k, 2] + noise[b, k, 2],
                          rows, k, phis, Ds)
            else:
                _features(kind, index, states[k, 0], states[k, 1], states[k, 2], rows, k, phis,
                          Ds)
            z0 = K[b, 0, 0] * phis[k, 0]  # K phi in the feature order of lti_law
            z1 = K[b, 1, 0] * phis[k, 0]
            for j in range(1, m):
                z0 += K[b, 0, j] * phis[k, j]
                z1 += K[b, 1, j] * phis[k, j]
            _saturate(z0 + u_ff[k, 0], z1 + u_ff[k, 1], umax, scale, U, Ss, k)
            u0, u1 = U[k, 0], U[k, 1]
            if nominal:  # model.wheels_to_twist
                v = T[b, 0, 0] * (u0 + u1)
                omega = T[b, 1, 0] * (u0 - u1)
            else:  # model.wheels_to_twist_by
                v = T[b, 0, 0] * u0 + T[b, 0, 1] * u1
                omega = T[b, 1, 0] * u0 + T[b, 1, 1] * u1
            vw[k, 0], vw[k, 1] = v, omega
            d = omega * h  # model.arc_step_into
            x = 0.5 * d
            sigma = 1.0 if x == 0.0 else math.sin(x) / x
            mid = states[k, 2] + x
            cm, sm = math.cos(mid), math.sin(mid)
            arcs[k, 0], arcs[k, 1], arcs[k, 2] = sigma, cm, sm
            chord = v * h * sigma
            states[k + 1, 0] = states[k, 0] + chord * cm
            states[k + 1, 1] = states[k, 1] + chord * sm
            states[k + 1, 2] = states[k, 2] + d
        cost = 0.0  # rollout.cost
        for k in range(N + 1):
            for i in range(3):
                e[k, i] = states[k, i] - rows[k, i]
            e[k, 2] = _wrap(e[k, 2])
            cost += 0.5 * w[k] * ((e[k, 0] * e[k, 0]) * Q[0] + (e[k, 1] * e[k, 1]) * Q[1]
                                  + (e[k, 2] * e[k, 2]) * Q[2])
        J[b] = cost + 0.5 * (e[N, 0] * e[N, 0] * P[0] + e[N, 1] * e[N, 1] * P[1]
                             + e[N, 2] * e[N, 2] * P[2])
        lam0 = w[N] * Q[0] * e[N, 0] + P[0] * e[N, 0]  # lambda_N = (w_N Q + P) e_N
        lam1 = w[N] * Q[1] * e[N, 1] + P[1] * e[N, 1]
        lam2 = w[N] * Q[2] * e[N, 2] + P[2] * e[N, 2]
        G[b, :, :] = 0.0
        for k in range(N - 1, -1, -1):  # backward: adjoint.backward_pass
            v, omega = vw[k, 0], vw[k, 1]
            sigma, cm, sm = arcs[k, 0], arcs[k, 1], arcs[k, 2]
            d = omega * h  # model.arc_jacobians
            x = 0.5 * d
            if abs(x) < _SERIES_THRESHOLD:
                x2 = x * x
                series = -1.0 / 3.0 + x2 * (1.0 / 30.0 - x2 * (1.0 / 840.0 - x2 / 45360.0))
                dsigma = 0.5 * (x * series)
            else:
                dsigma = 0.5 * ((math.cos(x) - sigma) / x)
            chord = v * h * sigma
            dx, dy = chord * cm, chord * sm  # A_k = I + (-dy) e0 e2^T + dx e1 e2^T
            hs = h * sigma
            dchord = v * h * h * dsigma
            bv0, bv1 = hs * cm, hs * sm  # d q' / d v
            bw0 = dchord * cm - (0.5 * h) * dy  # d q' / d omega
            bw1 = dchord * sm + (0.5 * h) * dx
            # B_k^T lambda_{k+1} in wheel speeds: (d q'/d [v, omega] T)^T lambda
            pv = bv0 * lam0 + bv1 * lam1
            pw = bw0 * lam0 + bw1 * lam1 + h * lam2
            t0 = pv * T[b, 0, 0] + pw * T[b, 1, 0]
            t1 = pv * T[b, 0, 1] + pw * T[b, 1, 1]
            g0 = Ss[k, 0, 0] * t0 + Ss[k, 1, 0] * t1  # g_k = S_k^T B_k^T lambda_{k+1}
            g1 = Ss[k, 0, 1] * t0 + Ss[k, 1, 1] * t1
            n0 = w[k] * Q[0] * e[k, 0] + lam0
            n1 = w[k] * Q[1] * e[k, 1] + lam1
            n2 = w[k] * Q[2] * e[k, 2] + lam2 - dy * lam0 + dx * lam1
            for j in range(m):
                G[b, 0, j] += g0 * phis[k, j]  # dJ/dK = sum_k g_k phi_k^T
                G[b, 1, j] += g1 * phis[k, j]
                c = K[b, 0, j] * g0 + K[b, 1, j] * g1  # (K^T g_k)_j, then D_k^T
                if kind <= 1:  # D = C (, 0): feature j is pose component index[j]
                    if j < index.shape[0]:
                        col = index[j]
                        if col == 0:
                            n0 += c
                        elif col == 1:
                            n1 += c
                        else:
                            n2 += c
                else:
                    n0 += Ds[k, j, 0] * c
                    n1 += Ds[k, j, 1] * c
                    n2 += Ds[k, j, 2] * c
            lam0, lam1, lam2 = n0, n1, n2


def value_and_grad(problem, K, plant=None):
    """
    J and its exact gradient for a batch of gains, compiled (module docstring).

    The same arguments and results as :func:`adjoint.numpy_value_and_grad`: ``K``
    (2, m) or (B, 2, m), an optional :class:`rollout.Plant`; returns ``J`` (B,) and
    ``dJ/dK`` (B, 2, m).
    """
    from .model import SATURATION_MODES  # noqa: PLC0415
    from .rollout import Plant, _total_noise, as_batch  # noqa: PLC0415

    feats = problem.features
    if feats.kind not in KIND_CODES:
        raise ValueError(f"features {feats.kind} have no compiled kernel (kernel.KIND_CODES)")
    if problem.saturation not in SATURATION_MODES:
        raise ValueError(f"saturation must be one of {SATURATION_MODES}, got "
                         f"{problem.saturation!r}")
    K = _array(as_batch(K, feats))
    B, N = K.shape[0], problem.n_steps
    plant = Plant.of_batch(plant, B)
    robot = problem.robot
    nominal = plant.wheel_to_twist is None
    # nominal: v = (r/2)(u_R + u_L), omega = (r/l)(u_R - u_L), as model.wheels_to_twist
    T = np.broadcast_to(robot.wheel_to_twist, (B, 2, 2)) if nominal else plant.wheel_to_twist
    noise = _total_noise(None, plant, B, N)
    noisy = noise is not None
    u_ff = problem.u_ff if problem.feedforward != "none" else np.zeros((N, 2))
    J = np.empty(B)
    G = np.empty(K.shape)
    _value_and_grad(K, KIND_CODES[feats.kind], np.arange(3)[feats.index].astype(np.int64),
                    _array(np.broadcast_to(problem.q0 if plant.q0 is None else plant.q0, (B, 3))),
                    _array(T), nominal, noisy, _array(noise) if noisy else np.zeros((1, 1, 3)),
                    _array(problem.reference_rows), _array(u_ff), _array(problem.weights),
                    _array(problem.Q), _array(problem.P), float(problem.h),
                    float(robot.max_wheel_speed), problem.saturation == "scale", J, G)
    return J, G


def _array(a) -> np.ndarray:
    """
    Return ``a`` as the C-contiguous, writeable float64 array the kernel is compiled for.

    numba types a read-only array (e.g. a ``np.broadcast_to`` view) apart from a writeable
    one, and would compile the kernel once more for it; a copy is made only then.
    """
    return np.require(a, dtype=np.float64, requirements=["C", "W"])
