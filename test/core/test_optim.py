"""The batched projected L-BFGS on problems with known answers."""
import numpy as np
import pytest

from ddmr_lti_controller.optim import NonFiniteError, batched_projected_lbfgs


def test_batched_lbfgs_solves_box_constrained_quadratics():
    """
    f(x) = 1/2 (x - c)^T H (x - c) with a diagonal ill-conditioned H.

    The box solution is clip(c) componentwise; all starts must find it.
    """
    rng = np.random.default_rng(0)
    B, n, bound = 8, 6, 1.0
    a = np.logspace(-1, 2, n)  # condition number 1000
    c = np.array([0.3, -2.0, 0.9, 1.7, -0.4, 3.0])  # three optima outside the box

    def fun(X):
        r = X - c
        return 0.5 * np.sum(a * r * r, axis=1), a * r

    x0 = rng.uniform(-bound, bound, (B, n))
    res = batched_projected_lbfgs(fun, x0, bound=bound, gtol=1e-12, ftol=0.0, prune_ratio=np.inf)
    np.testing.assert_allclose(res.x, np.broadcast_to(np.clip(c, -bound, bound), res.x.shape),
                               atol=1e-8)
    assert res.converged.all()
    assert res.evaluations < B * 100
    assert res.history[-1] == pytest.approx(np.min(res.f)) and res.history[0] >= res.history[-1]


def rosenbrock(X):
    """Rosenbrock's curved valley, batched: value (B,) and gradient (B, 2); optimum (1, 1)."""
    x, y = X[:, 0], X[:, 1]
    f = (1 - x) ** 2 + 100 * (y - x * x) ** 2
    g = np.column_stack([-2 * (1 - x) - 400 * x * (y - x * x), 200 * (y - x * x)])
    return f, g


def test_batched_lbfgs_rosenbrock_with_a_box():
    """A non-convex curved valley; the box [-1.5, 1.5]^2 contains the optimum (1, 1)."""
    x0 = np.array([[-1.2, 1.0], [0.5, -1.0], [1.4, 1.4]])
    res = batched_projected_lbfgs(rosenbrock, x0, bound=1.5, gtol=1e-10, ftol=0.0,
                                  prune_ratio=np.inf, max_iterations=500)
    np.testing.assert_allclose(res.x, 1.0, atol=1e-6)


def test_batched_lbfgs_respects_the_box():
    def f(X):
        return np.sum((X - 5.0) ** 2, axis=1), 2 * (X - 5.0)
    res = batched_projected_lbfgs(f, np.zeros((3, 4)), bound=1.5)
    np.testing.assert_allclose(res.x, 1.5)


def test_non_finite_cost_raises():
    def f(X):
        return np.full(len(X), np.nan), np.zeros_like(X)
    with pytest.raises(NonFiniteError, match="non-finite"):
        batched_projected_lbfgs(f, np.zeros((2, 3)), bound=1.0)


def test_starts_that_meet_are_merged_and_the_best_finishes():
    """Starts on one path through a curved valley stop once they meet; one finishes."""
    x0 = np.array([[-1.2, 1.0], [-1.2001, 1.0001], [-1.1999, 0.9999], [0.5, -1.0]])
    kw = dict(bound=1.5, gtol=1e-10, ftol=0.0, prune_ratio=np.inf, max_iterations=500)
    plain = batched_projected_lbfgs(rosenbrock, x0, **kw)
    merged = batched_projected_lbfgs(rosenbrock, x0, merge_tol=1e-3, **kw)
    assert plain.converged.all()
    assert merged.evaluations < plain.evaluations
    np.testing.assert_allclose(merged.x[np.argmin(merged.f)], 1.0, atol=1e-6)
    assert merged.converged[3] and merged.converged.sum() < 4  # the twins stopped early


def _merged_by_definition(x, f, idx, tol, into=None):
    """Apply the rule of ``optim._merged`` to every (i, j) pair, one by one."""
    out = []
    for i in idx:
        for j in (range(len(x)) if into is None else into):
            if j != i and np.max(np.abs(x[i] - x[j])) <= tol * (1.0 + np.max(np.abs(x[j]))) \
                    and (f[i] > f[j] or (f[i] == f[j] and i > j)):
                out.append(i)
                break
    return np.array(sorted(out), dtype=int)


@pytest.mark.parametrize("seed", range(4))
def test_merge_rule_of_the_tree_equals_its_definition(seed):
    """Clusters of near-equal starts, exact duplicates and equal costs among scattered ones."""
    from ddmr_lti_controller.optim import _merged
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-30, 30, (6, 5))
    x = np.concatenate([centres[rng.integers(0, 6, 120)] + rng.normal(0, 0.02, (120, 5)),
                        rng.uniform(-30, 30, (60, 5))])
    x[10] = x[11]  # an exact duplicate
    x[12] = 1e4  # far out: a tolerance of 10, many octaves above the others
    x[13] = x[12] + 5.0
    f = np.round(rng.uniform(0, 3, len(x)), 1)  # many ties
    others = rng.choice(np.arange(14, len(x)), 86, replace=False)
    idx = np.sort(np.concatenate([[10, 11, 12, 13], others]))
    into = np.sort(rng.choice(len(x), 120, replace=False))
    for tol in (1e-3, 1e-2):
        expected = _merged_by_definition(x, f, idx, tol)
        assert expected.size > 10  # the case merges
        np.testing.assert_array_equal(np.sort(_merged(x, f, idx, tol)), expected)
        np.testing.assert_array_equal(np.sort(_merged(x, f, idx, tol, into)),
                                      _merged_by_definition(x, f, idx, tol, into))
    assert _merged(x, f, idx, 0.0).size == 0
    assert _merged(x, f, idx, 1e-2, np.array([], int)).size == 0  # nothing to merge into
