"""
Closed-form checks of the per-step model (no ROS).

The rules of one period are the scalar functions of
:mod:`ddmr_lti_controller.step_model`; here they are held to closed forms written in the
tests, to finite differences and to the vectorised copies of ``numpy_oracle``.
"""
import math

import numpy as np
import pytest

import numpy_oracle as oracle
from ddmr_lti_controller import model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.model import RobotParams

EPUCK = RobotParams()


def arc(q, v, w, h) -> np.ndarray:
    """Pose after :func:`step_model.arc_step` as an array."""
    return np.array(sm.arc_step(float(q[0]), float(q[1]), float(q[2]), v, w, h)[:3])


def arc_matrices(q, v, w, h):
    """Return :func:`step_model.arc_step` and its Jacobians as ``(q', A (3, 3), B (3, 2))``."""
    x, y, th, sigma, cm, smid = sm.arc_step(float(q[0]), float(q[1]), float(q[2]), v, w, h)
    a02, a12, bv0, bv1, bw0, bw1 = sm.arc_jacobian(v, w, h, sigma, cm, smid)
    A = np.eye(3)
    A[0, 2], A[1, 2] = a02, a12
    B = np.array([[bv0, bw0], [bv1, bw1], [0.0, h]])
    return np.array([x, y, th]), A, B


def step(q, u, robot, h) -> np.ndarray:
    """One period with the wheel speeds ``u`` held: the twist of (1), then the arc."""
    v, w = sm.wheels_to_twist(u[0], u[1], robot.wheel_radius, robot.wheel_base)
    return arc(q, v, w, h)


def saturate(z, umax, mode):
    """:func:`step_model.saturate` of one command: ``(u (2,), dsat/dz (2, 2))``."""
    u0, u1, s00, s01, s10, s11 = sm.saturate(float(z[0]), float(z[1]), umax, mode == "scale")
    return np.array([u0, u1]), np.array([[s00, s01], [s10, s11]])


def test_wheels_twist_round_trip_and_paper_G():
    u = np.array([[3.0, -1.5], [7.0, 7.0], [-2.0, 4.0]])
    T = EPUCK.wheel_to_twist
    for uR, uL in u:
        v, w = sm.wheels_to_twist(uR, uL, EPUCK.wheel_radius, EPUCK.wheel_base)
        # the nominal matrix T gives the same twist (to round-off): the mismatched robot's map
        by = sm.wheels_to_twist_by(uR, uL, T[0, 0], T[0, 1], T[1, 0], T[1, 1])
        np.testing.assert_allclose(by, (v, w), rtol=1e-15, atol=0)
        # paper (1): q_dot = r/2 G u with G rows [cos, cos], [sin, sin], [2/l, -2/l]
        assert v == pytest.approx(0.0205 / 2 * (uR + uL), rel=1e-15)
        assert w == pytest.approx(0.0205 / 2 * 2 / 0.052 * (uR - uL), rel=1e-15)
        back = sm.twist_to_wheels(v, w, EPUCK.wheel_radius, EPUCK.wheel_base)
        np.testing.assert_allclose(back, [uR, uL], rtol=0, atol=1e-12)


def test_straight_line_step():
    q = np.array([1.0, -2.0, np.pi / 6])
    q1 = step(q, np.array([5.0, 5.0]), EPUCK, 0.4)
    dist = 0.0205 * 5.0 * 0.4
    np.testing.assert_allclose(q1, [1.0 + dist * np.cos(np.pi / 6),
                                    -2.0 + dist * np.sin(np.pi / 6), np.pi / 6],
                               atol=1e-15)


@pytest.mark.parametrize("v,w,h", [(0.1, 0.5, 0.4), (0.05, -3.0, 0.4), (0.0, 2.0, 1.0),
                                   (0.12, 1e-3, 0.4)])
def test_constant_turn_arc_matches_circle(v, w, h):
    q = np.array([0.3, -0.2, 0.7])
    q1 = arc(q, v, w, h)
    R = v / w  # turning radius [m]; centre to the left of the heading
    cx, cy = q[0] - R * np.sin(q[2]), q[1] + R * np.cos(q[2])
    expected = [cx + R * np.sin(q[2] + w * h), cy - R * np.cos(q[2] + w * h), q[2] + w * h]
    np.testing.assert_allclose(q1, expected, atol=1e-14)


def test_arc_matches_fine_euler_integration():
    q = np.array([0.0, 0.0, -2.5])
    v, w, h = 0.08, 1.7, 0.4
    n = 200_000
    th = q[2] + w * h * (np.arange(n) + 0.5) / n  # midpoint rule in time
    qe = np.array([q[0] + np.sum(v * np.cos(th)) * h / n,
                   q[1] + np.sum(v * np.sin(th)) * h / n,
                   q[2] + w * h])
    np.testing.assert_allclose(arc(q, v, w, h), qe, atol=1e-10)


def test_heading_is_not_wrapped():
    q = np.array([0.0, 0.0, 3.0])
    q1 = arc(q, 0.0, 1.0, 0.4)
    assert q1[2] == pytest.approx(3.4)


@pytest.mark.parametrize("d", [0.0, 1e-12, -1e-7, 3e-3, 1.9e-2, 2.1e-2, 0.5, -2.0, 3.1])
def test_arc_functions_small_angle_accuracy(d):
    x = d / 2
    sigma = sm.sinc_half(x)
    dsigma = sm.sinc_half_derivative(x, sigma)  # d sigma / d d
    # independent references: long Taylor series for small x, closed form otherwise
    if abs(x) < 0.05:
        terms = [(-1) ** k * x ** (2 * k) / np.prod(np.arange(1, 2 * k + 2, dtype=float))
                 for k in range(8)]
        ref = sum(terms)
        dref = 0.5 * sum((-1) ** k * 2 * k * x ** (2 * k - 1)
                         / np.prod(np.arange(1, 2 * k + 2, dtype=float))
                         for k in range(1, 8))
    else:
        ref = np.sin(x) / x
        dref = 0.5 * (x * np.cos(x) - np.sin(x)) / x ** 2
    assert sigma == pytest.approx(ref, rel=1e-15, abs=1e-16)
    assert dsigma == pytest.approx(dref, rel=1e-9, abs=1e-15)


def _fd_jacobians(q, v, w, h, eps=1e-7):
    A = np.zeros((3, 3))
    B = np.zeros((3, 2))
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = eps
        A[:, j] = (arc(q + dq, v, w, h) - arc(q - dq, v, w, h)) / (2 * eps)
    B[:, 0] = (arc(q, v + eps, w, h) - arc(q, v - eps, w, h)) / (2 * eps)
    B[:, 1] = (arc(q, v, w + eps, h) - arc(q, v, w - eps, h)) / (2 * eps)
    return A, B


@pytest.mark.parametrize("w", [0.0, 1e-9, 0.02, 1.3, -4.0])
def test_arc_jacobians_match_finite_differences(w):
    q = np.array([0.4, 1.1, -0.9])
    v, h = 0.11, 0.4
    q1, A, B = arc_matrices(q, v, w, h)
    np.testing.assert_array_equal(q1, arc(q, v, w, h))
    A_fd, B_fd = _fd_jacobians(q, v, w, h)
    np.testing.assert_allclose(A, A_fd, atol=1e-8)
    np.testing.assert_allclose(B, B_fd, atol=1e-8)


@pytest.mark.parametrize("w", [0.0, 1e-9, 0.02, -3.0])
def test_scalar_arc_and_jacobians_match_the_vectorised_oracle(w):
    """The scalar arc, and its Jacobians from the arc's parts, equal the oracle's, per row."""
    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 3))
    v = rng.uniform(-0.1, 0.1, 50)
    omega = np.full(50, w) + rng.normal(0.0, 1e-3 if w else 0.0, 50)
    q1, A, B = oracle.arc_step_with_jacobians(q, v, omega, 0.4)
    for i in range(50):
        qi, Ai, Bi = arc_matrices(q[i], float(v[i]), float(omega[i]), 0.4)
        np.testing.assert_allclose(qi, q1[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(Ai, A[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(Bi, B[i], rtol=0, atol=1e-15)


@pytest.mark.parametrize("v,w", [(0.1, 0.5), (-0.05, -3.0), (0.08, 0.0), (0.0, 2.0),
                                 (0.12, 1e-9)])
def test_arc_twist_inverts_the_arc(v, w):
    """The arc feed-forward's twist of ``(q, arc_step(q, v, w, h))`` is ``(v, w)``."""
    q = np.array([0.3, -0.2, 2.9])
    q1 = arc(q, v, w, 0.4)
    v_back, w_back = sm.arc_twist(*q, *q1, 0.4)
    assert v_back == pytest.approx(v, abs=1e-14)
    assert w_back == pytest.approx(w, abs=1e-13)


def test_saturation_modes():
    u = np.array([[10.0, 5.0], [-14.0, 3.5], [2.0, -3.0]])
    clipped = np.array([saturate(z, 7.0, "clip")[0] for z in u])
    np.testing.assert_allclose(clipped, [[7, 5], [-7, 3.5], [2, -3]])
    scaled = np.array([saturate(z, 7.0, "scale")[0] for z in u])
    np.testing.assert_allclose(scaled, [[7, 3.5], [-7, 1.75], [2, -3]])
    # scale keeps the curvature omega / v
    v0, w0 = EPUCK.wheel_to_twist @ u.T
    v1, w1 = EPUCK.wheel_to_twist @ scaled.T
    np.testing.assert_allclose(w1 * v0, w0 * v1, atol=1e-15)


@pytest.mark.parametrize("mode", model.SATURATION_MODES)
def test_saturation_never_exceeds_the_limit_by_round_off(mode):
    """
    |u_i| <= u_max exactly, also when scaling by u_max / |u_j| rounds up.

    (5.000000000000001 for u_max = 5 was seen: the controller would refuse such a
    command as out of range.)
    """
    rng = np.random.default_rng(5)
    for umax in (5.0, 7.0, 6.28, 7.53, 1e-3, 1e4):
        u = rng.normal(scale=10.0 * umax, size=(20000, 2))
        out = np.array([saturate(z, umax, mode)[0] for z in u])
        assert np.max(np.abs(out)) <= umax
    out, _ = saturate(np.array([13.658536585365853, 13.658536585365853]), 5.0, mode)
    assert np.all(np.abs(out) <= 5.0)


@pytest.mark.parametrize("mode", model.SATURATION_MODES)
def test_saturation_jacobian_matches_finite_differences(mode):
    rng = np.random.default_rng(3)
    for _ in range(20):
        u = rng.uniform(-12, 12, 2)
        out, J = saturate(u, 7.0, mode)
        eps = 1e-7
        fd = np.column_stack([(saturate(u + eps * e, 7.0, mode)[0]
                               - saturate(u - eps * e, 7.0, mode)[0])
                              / (2 * eps) for e in np.eye(2)])
        np.testing.assert_allclose(J, fd, atol=1e-7)
        out_oracle, J_oracle = oracle.saturate_with_jacobian(u, 7.0, mode)
        np.testing.assert_allclose(out, out_oracle, rtol=0, atol=1e-15)
        np.testing.assert_allclose(J, J_oracle, rtol=0, atol=1e-15)


def test_angles_and_quaternions():
    assert sm.wrap(math.pi) == pytest.approx(math.pi)
    assert sm.wrap(-math.pi) == pytest.approx(math.pi)
    assert sm.wrap(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        assert model.yaw_from_quaternion(*model.quaternion_from_yaw(yaw)) == pytest.approx(yaw)
    # a continuous heading through +-pi
    assert model.unwrap_heading(3.1, -3.1) == pytest.approx(2 * np.pi - 3.1)
    assert model.unwrap_heading(10.0, sm.wrap(10.2)) == pytest.approx(10.2)


def test_robot_params_reject_bad_values():
    with pytest.raises(ValueError, match="wheel_radius"):
        RobotParams(wheel_radius=0.0)
    with pytest.raises(ValueError, match="max_wheel_speed"):
        RobotParams(max_wheel_speed=float("nan"))


def test_wrap_keeps_angles_inside_bit_for_bit():
    inside = [1e-20, -1e-300, 3e-17, math.pi, -math.pi + 1e-15, 2.5, -0.1]
    assert [sm.wrap(a) for a in inside] == inside
    outside = [-math.pi, 3 * math.pi, -3 * math.pi, 7.0, -7.0, 2 * math.pi]
    out = np.array([sm.wrap(a) for a in outside])
    np.testing.assert_allclose(out, [np.pi, np.pi, np.pi, 7.0 - 2 * np.pi, 2 * np.pi - 7.0, 0.0],
                               atol=1e-15)
    assert np.all((out > -np.pi) & (out <= np.pi))
    assert sm.wrap(-math.pi) == math.pi and sm.wrap(1e-20) == 1e-20
    np.testing.assert_array_equal(out, oracle.wrap_angle(outside))
