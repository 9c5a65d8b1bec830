"""Closed-form checks of the shared kinematic model (no ROS)."""
import numpy as np
import pytest

from ddmr_lti_controller import model
from ddmr_lti_controller.model import RobotParams

EPUCK = RobotParams()


def test_wheels_twist_round_trip_and_paper_G():
    u = np.array([[3.0, -1.5], [7.0, 7.0], [-2.0, 4.0]])
    v, w = model.wheels_to_twist(u, EPUCK)
    # paper (1): q_dot = r/2 G u with G rows [cos, cos], [sin, sin], [2/l, -2/l]
    np.testing.assert_allclose(v, 0.0205 / 2 * (u[:, 0] + u[:, 1]))
    np.testing.assert_allclose(w, 0.0205 / 2 * 2 / 0.052 * (u[:, 0] - u[:, 1]))
    np.testing.assert_allclose(model.twist_to_wheels(v, w, EPUCK), u, atol=1e-12)


def test_straight_line_step():
    q = np.array([1.0, -2.0, np.pi / 6])
    q1 = model.step(q, np.array([5.0, 5.0]), EPUCK, 0.4)
    dist = 0.0205 * 5.0 * 0.4
    np.testing.assert_allclose(q1, [1.0 + dist * np.cos(np.pi / 6),
                                    -2.0 + dist * np.sin(np.pi / 6), np.pi / 6],
                               atol=1e-15)


@pytest.mark.parametrize("v,w,h", [(0.1, 0.5, 0.4), (0.05, -3.0, 0.4), (0.0, 2.0, 1.0),
                                   (0.12, 1e-3, 0.4)])
def test_constant_turn_arc_matches_circle(v, w, h):
    q = np.array([0.3, -0.2, 0.7])
    q1 = model.arc_step(q, v, w, h)
    R = v / w  # turning radius [m]; centre to the left of the heading
    cx, cy = q[0] - R * np.sin(q[2]), q[1] + R * np.cos(q[2])
    expected = [cx + R * np.sin(q[2] + w * h), cy - R * np.cos(q[2] + w * h), q[2] + w * h]
    np.testing.assert_allclose(q1, expected, atol=1e-14)


def test_arc_matches_fine_euler_integration():
    q = np.array([0.0, 0.0, -2.5])
    v, w, h = 0.08, 1.7, 0.4
    n = 200_000
    qe = q.copy()
    for _ in range(1):
        th = qe[2] + w * h * (np.arange(n) + 0.5) / n  # midpoint rule in time
        qe = np.array([qe[0] + np.sum(v * np.cos(th)) * h / n,
                       qe[1] + np.sum(v * np.sin(th)) * h / n,
                       qe[2] + w * h])
    np.testing.assert_allclose(model.arc_step(q, v, w, h), qe, atol=1e-10)


def test_heading_is_not_wrapped():
    q = np.array([0.0, 0.0, 3.0])
    q1 = model.arc_step(q, 0.0, 1.0, 0.4)
    assert q1[2] == pytest.approx(3.4)


@pytest.mark.parametrize("d", [0.0, 1e-12, -1e-7, 3e-3, 1.9e-2, 2.1e-2, 0.5, -2.0, 3.1])
def test_arc_functions_small_angle_accuracy(d):
    sigma, dsigma = model._sinc_half(np.array(d), derivative=True)
    x = d / 2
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
        A[:, j] = (model.arc_step(q + dq, v, w, h) - model.arc_step(q - dq, v, w, h)) / (2 * eps)
    B[:, 0] = (model.arc_step(q, v + eps, w, h) - model.arc_step(q, v - eps, w, h)) / (2 * eps)
    B[:, 1] = (model.arc_step(q, v, w + eps, h) - model.arc_step(q, v, w - eps, h)) / (2 * eps)
    return A, B


@pytest.mark.parametrize("w", [0.0, 1e-9, 0.02, 1.3, -4.0])
def test_arc_jacobians_match_finite_differences(w):
    q = np.array([0.4, 1.1, -0.9])
    v, h = 0.11, 0.4
    q1, A, B = model.arc_step_with_jacobians(q, v, w, h)
    np.testing.assert_allclose(q1, model.arc_step(q, v, w, h), atol=0)
    A_fd, B_fd = _fd_jacobians(q, v, w, h)
    np.testing.assert_allclose(A, A_fd, atol=1e-8)
    np.testing.assert_allclose(B, B_fd, atol=1e-8)


def test_saturation_modes():
    u = np.array([[10.0, 5.0], [-14.0, 3.5], [2.0, -3.0]])
    np.testing.assert_allclose(model.saturate(u, 7.0, "clip"), [[7, 5], [-7, 3.5], [2, -3]])
    scaled = model.saturate(u, 7.0, "scale")
    np.testing.assert_allclose(scaled, [[7, 3.5], [-7, 1.75], [2, -3]])
    # scale keeps the curvature omega / v
    v0, w0 = model.wheels_to_twist(u, EPUCK)
    v1, w1 = model.wheels_to_twist(scaled, EPUCK)
    np.testing.assert_allclose(w1 * v0, w0 * v1, atol=1e-15)
    with pytest.raises(ValueError, match="saturation"):
        model.saturate(u, 7.0, "squash")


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
        out = model.saturate(u, umax, mode)
        assert np.max(np.abs(out)) <= umax
    out = model.saturate(np.array([13.658536585365853, 13.658536585365853]), 5.0, mode)
    assert np.all(np.abs(out) <= 5.0)


@pytest.mark.parametrize("mode", ["clip", "scale"])
def test_saturation_jacobian_matches_finite_differences(mode):
    rng = np.random.default_rng(3)
    for _ in range(20):
        u = rng.uniform(-12, 12, 2)
        _, J = model.saturate_with_jacobian(u, 7.0, mode)
        eps = 1e-7
        fd = np.column_stack([(model.saturate(u + eps * e, 7.0, mode)
                               - model.saturate(u - eps * e, 7.0, mode))
                              / (2 * eps) for e in np.eye(2)])
        np.testing.assert_allclose(J, fd, atol=1e-7)


def test_angles_and_quaternions():
    assert model.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert model.wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert model.wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        assert model.yaw_from_quaternion(*model.quaternion_from_yaw(yaw)) == pytest.approx(yaw)
    # a continuous heading through +-pi
    assert model.unwrap_heading(3.1, -3.1) == pytest.approx(2 * np.pi - 3.1)
    assert model.unwrap_heading(10.0, model.wrap_angle(10.2)) == pytest.approx(10.2)


def test_robot_params_reject_bad_values():
    with pytest.raises(ValueError, match="wheel_radius"):
        RobotParams(wheel_radius=0.0)
    with pytest.raises(ValueError, match="max_wheel_speed"):
        RobotParams(max_wheel_speed=float("nan"))


def test_arc_step_broadcasts_every_argument():
    q = np.zeros(3)
    v = np.array([0.0, 0.05, 0.1, 0.2])
    out = model.arc_step(q, v, 0.1, 0.4)
    assert out.shape == (4, 3)
    for i, vi in enumerate(v):
        np.testing.assert_array_equal(out[i], model.arc_step(q, vi, 0.1, 0.4))
    q1, A, B = model.arc_step_with_jacobians(q, v, 0.1, 0.4)
    np.testing.assert_array_equal(q1, out)
    assert A.shape == (4, 3, 3) and B.shape == (4, 3, 2)


def test_wrap_angle_keeps_angles_inside_bit_for_bit():
    inside = np.array([1e-20, -1e-300, 3e-17, np.pi, -np.pi + 1e-15, 2.5, -0.1])
    np.testing.assert_array_equal(model.wrap_angle(inside), inside)
    out = model.wrap_angle(np.array([-np.pi, 3 * np.pi, -3 * np.pi, 7.0, -7.0, 2 * np.pi]))
    np.testing.assert_allclose(out, [np.pi, np.pi, np.pi, 7.0 - 2 * np.pi, 2 * np.pi - 7.0, 0.0],
                               atol=1e-15)
    assert np.all((out > -np.pi) & (out <= np.pi))
    assert model.wrap_angle(-np.pi) == np.pi and model.wrap_angle(1e-20) == 1e-20


@pytest.mark.parametrize("w", [0.0, 1e-9, 0.02, -3.0])
def test_arc_parts_of_the_rollout_step_give_the_same_step_and_jacobians(w):
    rng = np.random.default_rng(4)
    q = rng.normal(size=(5, 3))
    v = rng.uniform(-0.1, 0.1, 5)
    omega = np.full(5, w) + rng.normal(0.0, 1e-3 if w else 0.0, 5)
    parts = (np.empty(5), np.empty(5), np.empty(5))
    out = model.arc_step_into(q, v, omega, 0.4, np.empty((5, 3)), parts)
    np.testing.assert_array_equal(out, model.arc_step(q, v, omega, 0.4))
    np.testing.assert_array_equal(out, model.arc_step_into(q, v, omega, 0.4, np.empty((5, 3))))
    a, Btw = model.arc_jacobians(q[:, 2], v, omega, 0.4)
    a_p, Btw_p = model.arc_jacobians(q[:, 2], v, omega, 0.4, parts)
    np.testing.assert_array_equal(a_p, a)
    np.testing.assert_array_equal(Btw_p, Btw)
