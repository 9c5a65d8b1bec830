r"""
The per-step model, written once: every rule of one control period, on scalars.

One control period of the loop (Sec. II of the paper, sampled with a zero-order hold):

.. math::

    z_k = u_{ff,k} + K \phi(q_k, r_k), \qquad u_k = \mathrm{sat}(z_k), \qquad
    [v_k, \omega_k] = T u_k, \qquad q_{k+1} = F(q_k, v_k, \omega_k).

Each rule of that line is one function here, with its Jacobian: :func:`wrap`, the exact
arc ``F`` (:func:`arc_step`, :func:`arc_jacobian`), the saturation of constraint (2)
(:func:`saturate`, ``clip`` or ``scale``), the wheel maps of (1)
(:func:`wheels_to_twist`, :func:`twist_to_wheels`; :func:`wheels_to_twist_by` for a robot
whose geometry differs), every feature map ``phi`` with
``dphi/dq`` (:func:`pose_features`, :func:`tracking_error_features`,
:func:`kanayama_features`, :func:`scheduled_features`) and the arc feed-forward
(:func:`arc_twist`).

The functions use the standard library's :mod:`math` on Python floats and write into the
small arrays they are given, so the same source serves twice:

- **uncompiled**, by the controller core and the simulator core (one robot, one step at a
  time; they never import numba);
- **compiled**, by the batched kernel of the synthesis (:mod:`ddmr_lti_controller.kernel`
  registers these very functions with numba and calls them from its loops).

Prediction and loop therefore cannot drift apart: there is no second copy to keep.
"""
from __future__ import annotations

import math

#: Below this ``|omega h / 2|`` [rad] the arc's ``d sigma / d d`` uses its Taylor series,
#: which avoids the cancellation of ``(cos x - sigma) / x``.
SERIES_THRESHOLD = 1e-2
#: Below this ``|sigma(omega h)|`` (a turn of about 2 pi per period) an arc has no chord to
#: fit and :func:`arc_twist` gives ``v = 0``.
MIN_SIGMA = 1e-6
#: The speed schedule of :func:`scheduled_features`: nodes ``v_j = SCHEDULE_FIRST + j
#: SCHEDULE_STEP`` [m/s], ``j = 0 .. SCHEDULE_NODES - 1`` (-0.16 to 0.16 m/s every 0.01 m/s,
#: beyond the e-puck's 0.1435 m/s either way).
SCHEDULE_FIRST = -0.16
SCHEDULE_STEP = 0.01
SCHEDULE_NODES = 33


def wrap(angle):
    """
    Wrap an angle [rad] to the half-open interval (-pi, pi].

    An angle already in it is returned unchanged, bit for bit (shifting it by pi and back
    would round a small angle to a multiple of ulp(pi) ~ 4e-16).
    """
    if angle > -math.pi and angle <= math.pi:
        return angle
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


def sinc_half(x):
    """``sigma = sin(x) / x`` at ``x = omega h / 2`` (1 at 0), with no cancellation."""
    return 1.0 if x == 0.0 else math.sin(x) / x


def sinc_half_derivative(x, sigma):
    """
    ``d sigma / d d`` at ``x = d / 2``, given ``sigma``: ``(cos x - sigma) / (2 x)``.

    Below :data:`SERIES_THRESHOLD` the series ``-x/3 + x^3/30 - x^5/840 + x^7/45360``
    (times 1/2) replaces the closed form; its truncation error is below 1e-19.
    """
    if abs(x) < SERIES_THRESHOLD:
        x2 = x * x
        return 0.5 * (x * (-1.0 / 3.0 + x2 * (1.0 / 30.0 - x2 * (1.0 / 840.0 - x2 / 45360.0))))
    return 0.5 * ((math.cos(x) - sigma) / x)


def arc_step(x, y, theta, v, omega, h):
    r"""
    Exact pose after moving with the constant twist ``(v, omega)`` for ``h`` seconds.

    Integrating ``x' = v cos theta``, ``y' = v sin theta``, ``theta' = omega`` exactly, with
    ``d = omega h`` the displacement is the chord of the arc,

    .. math::

        \Delta p = v h \sigma [\cos m, \sin m], \quad
        \sigma = \frac{\sin(d/2)}{d/2}, \quad m = \theta + \frac d2, \quad
        \Delta\theta = d,

    which tends to the straight line as ``omega -> 0`` with no special case. ``theta`` is
    not wrapped, so the heading stays continuous.

    Returns
    -------
    x, y, theta : float
        The pose after ``h`` ([m], [m], [rad]).
    sigma, cos_m, sin_m : float
        The arc's parts, which :func:`arc_jacobian` takes instead of evaluating them again.

    """
    d = omega * h  # the turn [rad]
    half = 0.5 * d
    sigma = sinc_half(half)
    mid = theta + half  # heading of the chord [rad]
    cm = math.cos(mid)
    sm = math.sin(mid)
    chord = v * h * sigma  # [m]
    return x + chord * cm, y + chord * sm, theta + d, sigma, cm, sm


def arc_jacobian(v, omega, h, sigma, cm, sm):
    """
    Jacobians of :func:`arc_step` from its parts.

    With ``L = v h sigma`` the chord and ``m`` its heading,
    ``dq'/dq = I + [-L sin m, L cos m, 0] e_theta^T`` and

    ``d(x', y')/dv = h sigma [cos m, sin m]``,
    ``d(x', y')/domega = v h^2 sigma'(d) [cos m, sin m] + (h/2) L [-sin m, cos m]``,
    ``dtheta'/dv = 0``, ``dtheta'/domega = h``.

    Returns
    -------
    a02, a12 : float
        ``dx'/dtheta`` and ``dy'/dtheta`` (the rest of ``dq'/dq`` is the identity).
    bv0, bv1, bw0, bw1 : float
        ``dx'/dv``, ``dy'/dv``, ``dx'/domega``, ``dy'/domega`` (``dtheta'/domega = h``).

    """
    dsigma = sinc_half_derivative(0.5 * (omega * h), sigma)
    chord = v * h * sigma
    dx = chord * cm
    dy = chord * sm
    hs = h * sigma
    dchord = v * h * h * dsigma  # d chord / d omega
    return -dy, dx, hs * cm, hs * sm, dchord * cm - (0.5 * h) * dy, dchord * sm + (0.5 * h) * dx


#: Nodes and weights of the 5-point Gauss-Legendre rule on [-1, 1] (exact for degree 9).
GAUSS_NODES = (-0.9061798459386640, -0.5384693101056831, 0.0, 0.5384693101056831,
               0.9061798459386640)
GAUSS_WEIGHTS = (0.2369268850561891, 0.4786286704993665, 0.5688888888888889,
                 0.4786286704993665, 0.2369268850561891)
#: Shortest wheel-speed time constant T_m [s] of the lag model (:func:`lag_step`).
MIN_TIME_CONSTANT = 0.005
#: A lag segment is integrated in panels no longer than this many time constants ...
LAG_PANEL_TIME_CONSTANTS = 1.5
#: ... and no longer than this [s]; over the e-puck's speeds (|v| <= 0.13 m/s,
#: |omega| <= 5 rad/s) and T_m >= 5 ms the pose is then within 1e-9 m of the exact one.
LAG_PANEL_MAX = 0.1


def lag_panels(tm, dt):
    """Panels of one lag segment of ``dt`` [s] with time constant ``tm`` [s] (at least 1)."""
    panel = min(LAG_PANEL_TIME_CONSTANTS * tm, LAG_PANEL_MAX)
    return max(1, int(math.ceil(dt / panel - 1e-9)))


def lag_decay(tm, dt):
    """``E = exp(-dt / T_m)``: the share of the initial wheel speed left after ``dt``."""
    return math.exp(-dt / tm)


def lag_motor(m0, target, decay):
    """Wheel speed [rad/s] after a segment of first-order lag: ``u + (m_0 - u) E``."""
    return target + (m0 - target) * decay


def lag_angle(m0, target, tm, dt, decay):
    """Wheel angle turned [rad] over the segment: ``u dt + (m_0 - u) T_m (1 - E)``."""
    return target * dt + (m0 - target) * (tm * (1.0 - decay))


def lag_step(x, y, theta, v0, w0, vu, wu, tm, dt):
    r"""
    Pose after ``dt`` [s] while the twist relaxes from ``(v0, w0)`` to ``(vu, wu)``.

    A first-order wheel-speed lag ``T_m m' = u - m`` with ``u`` held gives, by the
    linearity of (1), the twist ``v(t) = v_u + (v_0 - v_u) E(t)``, ``omega(t)`` alike,
    ``E(t) = exp(-t / T_m)``. The heading is exact,
    ``Theta(t) = omega_u t + (omega_0 - omega_u) T_m (1 - E(t))``, and in the frame of the
    start

    .. math::

        C = \int_0^{dt} v \cos\Theta\, dt, \quad S = \int_0^{dt} v \sin\Theta\, dt,
        \quad [x', y'] = [x, y] + R(\theta) [C, S], \quad \theta' = \theta + \Theta(dt),

    by 5-point Gauss-Legendre on :func:`lag_panels` panels (within 1e-9 m). As
    ``T_m -> 0`` it tends to :func:`arc_step`.
    """
    n = lag_panels(tm, dt)
    width = dt / n
    C = 0.0
    S = 0.0
    for j in range(n):
        for i in range(5):
            t = width * (j + 0.5 + 0.5 * GAUSS_NODES[i])
            decay = math.exp(-t / tm)
            v = vu + (v0 - vu) * decay
            turn = wu * t + (w0 - wu) * (tm * (1.0 - decay))
            weight = 0.5 * width * GAUSS_WEIGHTS[i]
            C += weight * v * math.cos(turn)
            S += weight * v * math.sin(turn)
    turn = wu * dt + (w0 - wu) * (tm * (1.0 - math.exp(-dt / tm)))
    c = math.cos(theta)
    s = math.sin(theta)
    return x + c * C - s * S, y + s * C + c * S, theta + turn


def lag_vjp(theta, v0, w0, vu, wu, tm, dt, l0, l1, l2):
    r"""
    Pull the costate ``lambda = (l0, l1, l2)`` of :func:`lag_step`'s pose back (exact).

    With ``Lambda_C = [cos th, sin th] . l``, ``Lambda_S = [-sin th, cos th] . l``,
    ``G_0(t) = T_m (1 - E)`` and ``G_u(t) = t - G_0(t)`` (``dTheta/domega_0`` and
    ``dTheta/domega_u``), by the same quadrature as the step:

    ``dJ/dv_0 = int E (Lambda_C cos Theta + Lambda_S sin Theta)``, ``dJ/dv_u`` with
    ``1 - E``, ``dJ/domega_0 = int v (Lambda_S cos Theta - Lambda_C sin Theta) G_0 +
    l2 G_0(dt)``, ``dJ/domega_u`` with ``G_u``.

    Returns
    -------
    a : float
        ``(dq'/dtheta)^T lambda - l2 = -S_y l0 + S_x l1`` with ``S = R(theta) [C, S]``.
    gv0, gw0, gvu, gwu : float
        ``dJ/dv_0``, ``dJ/domega_0``, ``dJ/dv_u``, ``dJ/domega_u``.

    """
    c = math.cos(theta)
    s = math.sin(theta)
    lc = c * l0 + s * l1
    ls = -s * l0 + c * l1
    n = lag_panels(tm, dt)
    width = dt / n
    C = 0.0
    S = 0.0
    gv0 = 0.0
    gw0 = 0.0
    gvu = 0.0
    gwu = 0.0
    for j in range(n):
        for i in range(5):
            t = width * (j + 0.5 + 0.5 * GAUSS_NODES[i])
            decay = math.exp(-t / tm)
            v = vu + (v0 - vu) * decay
            g0 = tm * (1.0 - decay)
            turn = wu * t + (w0 - wu) * g0
            weight = 0.5 * width * GAUSS_WEIGHTS[i]
            ct = math.cos(turn)
            st = math.sin(turn)
            C += weight * v * ct
            S += weight * v * st
            along = weight * (lc * ct + ls * st)
            gv0 += along * decay
            gvu += along * (1.0 - decay)
            across = weight * v * (ls * ct - lc * st)
            gw0 += across * g0
            gwu += across * (t - g0)
    g0 = tm * (1.0 - math.exp(-dt / tm))
    gw0 += l2 * g0
    gwu += l2 * (dt - g0)
    return -(s * C + c * S) * l0 + (c * C - s * S) * l1, gv0, gw0, gvu, gwu


def encoder_counts(angle, step):
    """Whole encoder counts of a wheel angle [rad] with ``step = 2 pi / N`` [rad]: floor."""
    return float(math.floor(angle / step))


def saturate(z0, z1, umax, scale):
    """
    Apply the wheel-speed constraint (2), ``|u_R|, |u_L| <= u_max``; give its Jacobian.

    ``clip`` (``scale`` false) clips each wheel, ``dsat/dz = diag(|z_i| < u_max)``;
    ``scale`` divides both wheels by ``max(1, max_i |z_i| / u_max)``, which keeps the
    curvature, with ``dsat/dz = (u_max/|z_j|) (I - z e_j^T / z_j)`` when the larger wheel
    ``j`` (the first on a tie) is over the limit. Almost-everywhere derivatives.

    Returns
    -------
    u0, u1 : float
        Saturated wheel speeds [rad/s].
    s00, s01, s10, s11 : float
        ``dsat/dz`` row by row.

    """
    if not scale:
        return (min(max(z0, -umax), umax), min(max(z1, -umax), umax),
                1.0 if abs(z0) < umax else 0.0, 0.0, 0.0, 1.0 if abs(z1) < umax else 0.0)
    peak = max(abs(z0), abs(z1))
    if not peak > umax:
        return min(max(z0, -umax), umax), min(max(z1, -umax), umax), 1.0, 0.0, 0.0, 1.0
    factor = umax / peak
    # z * (umax / peak) can round to umax (1 + 2^-52): clip the last ulp
    u0 = min(max(z0 * factor, -umax), umax)
    u1 = min(max(z1 * factor, -umax), umax)
    if abs(z0) >= abs(z1):
        return u0, u1, 0.0, 0.0, factor * -(z1 / z0), factor
    return u0, u1, factor, factor * -(z0 / z1), 0.0, 0.0


def wheels_to_twist(u0, u1, r, base):
    """Body twist of the model (1): ``v = r/2 (u_R + u_L)`` [m/s], ``omega = r/l (u_R - u_L)``."""
    return 0.5 * r * (u0 + u1), (r / base) * (u0 - u1)


def wheels_to_twist_by(u0, u1, t00, t01, t10, t11):
    """
    Body twist ``[v, omega] = T [u_R, u_L]`` of a robot whose geometry differs from the model.

    ``T`` (row by row) from ``model.mismatched_wheel_to_twist``: wheel radii and base that
    are not the nominal ones the controller assumes.
    """
    return t00 * u0 + t01 * u1, t10 * u0 + t11 * u1


def twist_to_wheels(v, omega, r, base):
    """Wheel speeds ``u_R = (v + omega l/2) / r``, ``u_L = (v - omega l/2) / r`` [rad/s]."""
    return (v + 0.5 * base * omega) / r, (v - 0.5 * base * omega) / r


def arc_twist(x0, y0, theta0, x1, y1, theta1, h):
    r"""
    Return the twist ``(v [m/s], omega [rad/s])`` of the arc from one pose to the next.

    With ``omega = (theta_1 - theta_0) / h`` (continuous heading) and the chord's heading
    ``m = theta_0 + omega h / 2``,

    .. math::  v = \frac{\Delta p \cdot [\cos m, \sin m]}{h \sigma(\omega h)},

    the arc of :func:`arc_step`: where the poses lie on one arc it joins them exactly,
    elsewhere ``v`` is the least-squares fit of the chord. ``v`` is signed (negative when
    the reference backs up). This is the feed-forward of the tracking-error maps, and the
    ``v_r, omega_r`` of every reference row.
    """
    omega = (theta1 - theta0) / h
    half = 0.5 * omega * h
    sigma = sinc_half(half)
    mid = theta0 + half
    along = (x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)
    if not abs(sigma) > MIN_SIGMA:
        return 0.0, omega
    return along / (h * sigma), omega


def predict_pose(s0, s1, s2, u0, u1, r, base, tau):
    r"""
    Latency compensation: the pose ``tau`` [s] ahead under the command in force ``u``.

    The controller knows only the nominal robot: ``[v, omega]`` of ``u`` by (1), then the
    exact arc (:func:`arc_step`) from the measured pose ``s``. Returns the pose and the
    arc's parts (for :func:`arc_jacobian` with ``h = tau``).
    """
    v, omega = wheels_to_twist(u0, u1, r, base)
    return arc_step(s0, s1, s2, v, omega, tau)


def row_ahead(row, tau, out):
    """
    Write the reference row ``tau`` [s] after ``row`` into ``out`` (5,).

    The pose moves along the row's own arc (its twist ``v_r, omega_r`` for ``tau``), the
    twist is kept: the row the latency-compensated law compares the predicted pose with.
    """
    x, y, theta, *_ = arc_step(row[0], row[1], row[2], row[3], row[4], tau)
    out[0], out[1], out[2], out[3], out[4] = x, y, theta, row[3], row[4]


# ----------------------------------------------------------------------------- feature maps
#
# Every map has the one signature
#     fn(s0, s1, s2, row, index, phi, D)
# for the pose (s0, s1, s2) the law sees, the reference row [x_d, y_d, theta_d, v_r,
# omega_r] (an indexable of 5 floats) and the observed components ``index`` (pose maps):
# it writes phi (m,) and D = dphi/dq (m, 3) in place. ``features.MAPS`` registers each one.

def pose_features(s0, s1, s2, row, index, phi, D):
    """``phi = C q``: the paper's law (6) on the observed pose; ``D = C``."""
    for j in range(index.shape[0]):
        c = index[j]
        phi[j] = s0 if c == 0 else (s1 if c == 1 else s2)
        D[j, 0] = 1.0 if c == 0 else 0.0
        D[j, 1] = 1.0 if c == 1 else 0.0
        D[j, 2] = 1.0 if c == 2 else 0.0


def pose_affine_features(s0, s1, s2, row, index, phi, D):
    """``phi = [C q, 1]``: the shape of the paper's printed initial K; ``D = [C; 0]``."""
    pose_features(s0, s1, s2, row, index, phi, D)
    m = index.shape[0]
    phi[m] = 1.0
    D[m, 0] = 0.0
    D[m, 1] = 0.0
    D[m, 2] = 0.0


def tracking_error_features(s0, s1, s2, row, index, phi, D):
    r"""
    Write the tracking error in the robot's frame (REP 103: x forward, y left), its Jacobian.

    With ``dx = x_d - x``, ``dy = y_d - y``:
    ``e_x = cos th dx + sin th dy``, ``e_y = -sin th dx + cos th dy``,
    ``e_theta = wrap(theta_d - theta)``;
    ``de_x/dq = [-cos th, -sin th, e_y]``, ``de_y/dq = [sin th, -cos th, -e_x]``,
    ``de_theta/dq = [0, 0, -1]`` (almost everywhere: the wrap jumps at +-pi).
    """
    dx = row[0] - s0
    dy = row[1] - s1
    c = math.cos(s2)
    sn = math.sin(s2)
    e_x = c * dx + sn * dy
    e_y = -sn * dx + c * dy
    phi[0] = e_x
    phi[1] = e_y
    phi[2] = wrap(row[2] - s2)
    D[0, 0], D[0, 1], D[0, 2] = -c, -sn, e_y
    D[1, 0], D[1, 1], D[1, 2] = sn, -c, -e_x
    D[2, 0], D[2, 1], D[2, 2] = 0.0, 0.0, -1.0


def kanayama_features(s0, s1, s2, row, index, phi, D):
    r"""
    Write the tracking error with Kanayama's terms, in which his law is one constant K.

    ``phi = [e_x, e_y, e_theta, v_r e_y, v_r sin e_theta, v_r (cos e_theta - 1)]``; the
    added rows of ``D`` are ``v_r de_y/dq``, ``[0, 0, -v_r cos e_theta]`` and
    ``[0, 0, v_r sin e_theta]``.
    """
    tracking_error_features(s0, s1, s2, row, index, phi, D)
    v_r = row[3]
    e_th = phi[2]
    phi[3] = v_r * phi[1]
    phi[4] = v_r * math.sin(e_th)
    phi[5] = v_r * (math.cos(e_th) - 1.0)
    for i in range(3):
        D[3, i] = v_r * D[1, i]
    D[4, 0], D[4, 1], D[4, 2] = 0.0, 0.0, -v_r * math.cos(e_th)
    D[5, 0], D[5, 1], D[5, 2] = 0.0, 0.0, v_r * math.sin(e_th)


def schedule_node(v_r):
    """
    Return ``(j, w)``: ``v_r`` [m/s] lies between the schedule's nodes ``j`` and ``j + 1``.

    The hat functions of :func:`scheduled_features` are ``1 - w`` on node ``j`` and ``w`` on
    node ``j + 1``, ``w in [0, 1]``; beyond the first and last node the end node's weight
    is 1 (the schedule is held, not extrapolated).
    """
    s = (v_r - SCHEDULE_FIRST) / SCHEDULE_STEP
    if not s > 0.0:  # also a NaN speed: the first node
        return 0, 0.0
    if s >= SCHEDULE_NODES - 1:
        return SCHEDULE_NODES - 2, 1.0
    j = int(math.floor(s))
    return j, s - j


def scheduled_features(s0, s1, s2, row, index, phi, D):
    r"""
    Write the tracking error gain-scheduled on the reference speed, and its Jacobian.

    With the hat functions ``lambda_j(v_r)`` of the nodes ``v_j`` (:func:`schedule_node`:
    piecewise linear, ``sum_j lambda_j = 1``),

    .. math::

        \phi = [\lambda_0 e, \lambda_1 e, \dots, \lambda_{n-1} e], \qquad
        K \phi = \sum_j \lambda_j(v_r) K_j e,

    so one constant K (2 x 3n, blocks ``K_j``) is a gain ``K(v_r)`` interpolated linearly
    between the nodes: the law of a gain table over the reference speed, e.g. WPILib's
    ``LTVUnicycleController`` (:mod:`ddmr_lti_controller.ltv`). ``e`` is
    :func:`tracking_error_features`; ``D`` is ``lambda_j de/dq`` by block (``v_r`` is the
    reference's, so the weights do not depend on the pose).
    """
    tracking_error_features(s0, s1, s2, row, index, phi, D)
    e0, e1, e2 = phi[0], phi[1], phi[2]
    d00, d01, d02 = D[0, 0], D[0, 1], D[0, 2]
    d10, d11, d12 = D[1, 0], D[1, 1], D[1, 2]
    j, w = schedule_node(row[3])
    for i in range(phi.shape[0]):
        phi[i] = 0.0
        D[i, 0], D[i, 1], D[i, 2] = 0.0, 0.0, 0.0
    for node, lam in ((j, 1.0 - w), (j + 1, w)):
        c = 3 * node
        phi[c], phi[c + 1], phi[c + 2] = lam * e0, lam * e1, lam * e2
        D[c, 0], D[c, 1], D[c, 2] = lam * d00, lam * d01, lam * d02
        D[c + 1, 0], D[c + 1, 1], D[c + 1, 2] = lam * d10, lam * d11, lam * d12
        D[c + 2, 2] = -lam


def law_input(K, phi, ff0, ff1):
    """
    Return the wheel speeds the law asks for before saturation, ``z = K phi + u_ff``.

    ``K`` (2, m) and ``phi`` (m,); the sum runs over the features in their order, so a
    command is the same number wherever it is computed.
    """
    z0 = K[0, 0] * phi[0]
    z1 = K[1, 0] * phi[0]
    for j in range(1, phi.shape[0]):
        z0 += K[0, j] * phi[j]
        z1 += K[1, j] * phi[j]
    return z0 + ff0, z1 + ff1
