"""Feature maps and desired trajectories."""
import numpy as np
import pytest

import numpy_oracle as oracle
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.trajectory import Circle, FigureEight, Line, Point, Samples


@pytest.mark.parametrize("kind,observed,dim", [("pose", ("x", "y", "theta"), 3),
                                               ("pose_affine", ("x", "y", "theta"), 4),
                                               ("pose", ("x", "y"), 2),
                                               ("pose_affine", ("theta",), 2)])
def test_feature_values_and_jacobians(kind, observed, dim):
    f = Features(kind, observed)
    assert f.dim == dim
    q = np.array([[0.5, -1.0, 2.0], [1.0, 2.0, 3.0]])
    phi = f.value(q)
    assert phi.shape == (2, dim)
    J = f.jacobian(q)
    assert J.shape == (2, dim, 3)
    eps = 1e-6
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = eps
        np.testing.assert_allclose((f.value(q + dq) - f.value(q - dq)) / (2 * eps), J[:, :, j],
                                   atol=1e-9)
    if f.affine:
        np.testing.assert_array_equal(phi[:, -1], 1.0)
    phi_oracle, J_oracle = oracle.feature_value_and_jacobian(f, q, None)
    np.testing.assert_array_equal(phi, phi_oracle)
    np.testing.assert_array_equal(J, J_oracle)


def test_features_reject_bad_observation():
    with pytest.raises(ValueError, match=r"observed\[1\]: expected one of x, y, theta, got 'z'"):
        Features("pose", ("x", "z"))
    with pytest.raises(ValueError, match="observed: expected a non-empty list"):
        Features("pose", ())
    with pytest.raises(ValueError, match="observed: repeated component"):
        Features("pose", ["y", "y"])
    with pytest.raises(ValueError, match="features"):
        Features("polar")
    f = Features("pose", ("theta", "x"))
    assert f.observed == ("x", "theta")
    assert f.observed_index.dtype == np.int64 and f.observed_index.tolist() == [0, 2]
    np.testing.assert_array_equal(f.selection, [[1, 0, 0], [0, 0, 1]])


def test_paper_line():
    line = Line((-1.0, 0.0), (1 / 30, 1 / 30))
    t = np.array([0.0, 30.0, 60.0])
    q = line.pose(t)
    # x^d = t/30 - 1, y^d = x^d + 1 (paper Sec. IV)
    np.testing.assert_allclose(q[:, 0], t / 30 - 1)
    np.testing.assert_allclose(q[:, 1], q[:, 0] + 1)
    np.testing.assert_allclose(q[:, 2], np.pi / 4)
    v, w = line.twist(t)
    np.testing.assert_allclose(v, np.sqrt(2) / 30)
    np.testing.assert_allclose(w, 0.0)


def test_circle_heading_is_continuous_and_tangent():
    c = Circle((0.0, 0.0), 0.5, 0.2, phase=0.3)
    t = np.linspace(0, 100, 2001)
    q = c.pose(t)
    assert np.max(np.abs(np.diff(q[:, 2]))) < 0.02  # no 2 pi jumps
    dp = np.gradient(q[:, :2], t, axis=0)
    np.testing.assert_allclose(np.arctan2(dp[5:-5, 1], dp[5:-5, 0]),
                               np.angle(np.exp(1j * q[5:-5, 2])), atol=1e-3)
    v, w = c.twist(t)
    np.testing.assert_allclose(v, 0.1)
    np.testing.assert_allclose(w, 0.2)


def test_figure_eight_heading_follows_velocity():
    f8 = FigureEight((0.0, 0.0), (0.6, 0.3), 60.0)
    t = np.linspace(0, 120, 4001)
    q = f8.pose(t)
    assert np.max(np.abs(np.diff(q[:, 2]))) < 0.1
    dp = np.gradient(q[:, :2], t, axis=0)
    err = np.angle(np.exp(1j * (np.arctan2(dp[:, 1], dp[:, 0]) - q[:, 2])))
    assert np.max(np.abs(err[5:-5])) < 1e-3


def test_point_and_samples():
    p = Point((1.0, 2.0, 0.5))
    np.testing.assert_allclose(p.pose([0.0, 7.0]), [[1, 2, 0.5], [1, 2, 0.5]])
    assert np.all(p.twist([0.0, 7.0])[0] == 0)
    s = Samples((0.0, 1.0, 2.0), (0.0, 1.0, 1.0), (0.0, 0.0, 1.0))
    q = s.pose([0.5, 1.5, 5.0])
    np.testing.assert_allclose(q[:, :2], [[0.5, 0.0], [1.0, 0.5], [1.0, 1.0]])
    # vertex headings 0, pi/4 (the corner's mean), pi/2, interpolated in time
    np.testing.assert_allclose(q[:, 2], [np.pi / 8, 3 * np.pi / 8, np.pi / 2])
    # the feed-forward turn rate is the slope of that heading
    _, w = s.twist([0.5, 1.5])
    np.testing.assert_allclose(w, [np.pi / 4, np.pi / 4])
    tt = np.linspace(0.0, 2.0, 2001)
    np.testing.assert_allclose(np.trapezoid(s.twist(tt)[1], tt),
                               s.pose([2.0])[0, 2] - s.pose([0.0])[0, 2], atol=2e-3)
