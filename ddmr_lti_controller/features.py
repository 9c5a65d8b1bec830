"""
Feedback features: the vector ``phi`` that the constant gain ``K`` multiplies.

The control law is ``u = sat(K phi(q))``. The paper's law (6) is ``u = K q``
(``features: pose``, K is 2x3); its Sec. IV prints the initial K as 2x4, which
is ``phi = [q, 1]`` (``features: pose_affine``). Partial observation, proposed
in the paper's conclusion, is ``u = K C phi(q)``: ``C`` keeps only the observed
pose components (any subset of x, y, theta), so K has as many columns as
``phi`` has entries. The rollout, the adjoint, the controller and the gains file
use only :attr:`Features.dim`, :meth:`Features.value` and
:meth:`Features.jacobian`; none of them assumes 3 or 4 columns.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POSE_COMPONENTS = ("x", "y", "theta")
FEATURE_KINDS = ("pose", "pose_affine")


def check_observed(observed) -> tuple:
    """
    Validate an ``observed`` list: a non-empty subset of ``x, y, theta`` without repeats.

    The one check of this rule, for scenario files, gains files and node parameters.

    Raises
    ------
    ValueError
        Whose message starts with ``observed`` (``observed[1]: expected one of ...``).

    """
    if isinstance(observed, str) or not isinstance(observed, (list, tuple)) or not observed:
        raise ValueError(f"observed: expected a non-empty list of x, y, theta, got {observed!r}")
    for i, component in enumerate(observed):
        if not isinstance(component, str) or component not in POSE_COMPONENTS:
            raise ValueError(f"observed[{i}]: expected one of x, y, theta, got {component!r}")
    if len(set(observed)) != len(observed):
        raise ValueError(f"observed: repeated component in {list(observed)}")
    return tuple(observed)


@dataclass(frozen=True)
class Features:
    """
    A feature map ``phi(q)`` linear or affine in the (observed) pose.

    Parameters
    ----------
    kind : {'pose', 'pose_affine'}
    observed : tuple of str
        Observed pose components, in pose order; default all three.

    """

    kind: str = "pose"
    observed: tuple = POSE_COMPONENTS

    def __post_init__(self):
        if self.kind not in FEATURE_KINDS:
            raise ValueError(f"features must be one of {', '.join(FEATURE_KINDS)}, "
                             f"got {self.kind!r}")
        observed = check_observed(self.observed)
        # canonical order so that the same set always gives the same K layout
        object.__setattr__(self, "observed", tuple(c for c in POSE_COMPONENTS if c in observed))
        object.__setattr__(self, "_index",
                           np.array([POSE_COMPONENTS.index(c) for c in self.observed]))

    @property
    def selection(self) -> np.ndarray:
        """Observation matrix ``C`` (n_observed x 3)."""
        return np.eye(3)[[POSE_COMPONENTS.index(c) for c in self.observed]]

    @property
    def affine(self) -> bool:
        return self.kind == "pose_affine"

    @property
    def dim(self) -> int:
        """Return the number of features, i.e. of columns of K."""
        return len(self.observed) + (1 if self.affine else 0)

    @property
    def labels(self) -> list:
        return list(self.observed) + (["1"] if self.affine else [])

    def value(self, q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """
        ``phi(q)`` for poses of shape (..., 3), returned with shape (..., dim).

        ``reference`` (the desired pose) is accepted for feature maps that use it;
        these two do not.
        """
        q = np.asarray(q, dtype=float)
        phi = q[..., self._index]
        if self.affine:
            phi = np.concatenate([phi, np.ones(q.shape[:-1] + (1,))], axis=-1)
        return phi

    def jacobian(self, q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """``d phi / d q`` with shape (..., dim, 3); constant for these feature maps."""
        q = np.asarray(q, dtype=float)
        jac = self.selection
        if self.affine:
            jac = np.vstack([jac, np.zeros((1, 3))])
        return np.broadcast_to(jac, q.shape[:-1] + jac.shape)

    def describe(self) -> dict:
        return {"features": self.kind, "observed": list(self.observed)}
