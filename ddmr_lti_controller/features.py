r"""
Feedback features: the vector ``phi`` that the constant gain ``K`` multiplies.

The control law is ``u = sat(u_ff + K phi(q, r))`` (:mod:`ddmr_lti_controller.feedforward`
gives ``u_ff``; it is zero for the paper's law). ``r`` is the reference row at the same
time, ``[x_d, y_d, theta_d, v_r, omega_r]`` ([m], [m], [rad], [m/s], [rad/s]).

Maps on the absolute pose (the paper's)
    ``pose``: ``phi = C q``, the law (6) ``u = K q`` (K is 2x3); ``pose_affine``:
    ``phi = [C q, 1]`` (K is 2x4, the shape of the paper's printed initial K). ``C``
    keeps the observed pose components (any subset of x, y, theta), the partial
    observation the paper's conclusion proposes.
Maps on the tracking error in the robot's frame (REP 103: x forward, y left)
    With ``dx = x_d - x``, ``dy = y_d - y``:

    .. math::

        e_x = \cos\theta\,dx + \sin\theta\,dy, \quad
        e_y = -\sin\theta\,dx + \cos\theta\,dy, \quad
        e_\theta = \mathrm{wrap}(\theta_d - \theta).

    ``tracking_error``: ``phi = [e_x, e_y, e_theta]``; ``tracking_error_kanayama``:
    ``phi = [e_x, e_y, e_theta, v_r e_y, v_r sin e_theta, v_r (cos e_theta - 1)]``, in
    which Kanayama's law with constant gains is one particular K
    (:func:`ddmr_lti_controller.kanayama.kanayama_gain_matrix`). Both need the whole
    pose (every error component depends on theta), so they refuse partial observation.

A map is one small class (:class:`FeatureMap`): its value, its Jacobian ``dphi/dq``
(for the adjoint) and its labels; :data:`MAPS` registers it under its name, and the
rollout, the adjoint, the controller and the gains file use only :attr:`Features.dim`,
:meth:`Features.value` and :meth:`Features.jacobian`, so none of them assumes a number
of columns. The one other place a map is written is its branch of the compiled
evaluation (:func:`kernel._features`), which a test holds to :meth:`FeatureMap.value`
and :meth:`FeatureMap.jacobian` for every map in :data:`MAPS`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import wrap_angle

POSE_COMPONENTS = ("x", "y", "theta")
#: Columns of a reference row: pose and feed-forward twist.
REFERENCE_COLUMNS = ("x_d", "y_d", "theta_d", "v_r", "omega_r")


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


def tracking_errors(q, reference):
    """
    Return the tracking error ``(e_x, e_y, e_theta)`` in the robot's frame.

    Parameters
    ----------
    q : array_like (..., 3)
        Pose ``[x, y, theta]``.
    reference : array_like (..., >= 3)
        Reference rows; the first three columns are the desired pose.

    """
    q = np.asarray(q, dtype=float)
    reference = np.asarray(reference, dtype=float)
    dx = reference[..., 0] - q[..., 0]  # [m]
    dy = reference[..., 1] - q[..., 1]  # [m]
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(reference[..., 2] - q[..., 2])


class FeatureMap:
    """
    One feature map ``phi(q, r)``; subclasses implement :meth:`value` and :meth:`jacobian`.

    Attributes
    ----------
    name : str
        The name in scenario files, gains files and the ``features`` parameter.
    uses_reference : bool
        True if ``phi`` depends on the reference (then the controller needs one).
    partial : bool
        True if the map accepts partial observation (``observed`` a subset of the pose).
    feedforward : str
        The default feed-forward mode for this map.

    """

    name = "abstract"
    uses_reference = False
    partial = False
    feedforward = "none"

    def labels(self, observed: tuple) -> list:
        """Name of each feature, i.e. of each column of K."""
        raise NotImplementedError

    def value(self, q: np.ndarray, reference: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Return ``phi`` with shape (..., dim) for poses (..., 3) and references (..., 5)."""
        raise NotImplementedError

    def jacobian(self, q: np.ndarray, reference: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Return ``d phi / d q`` with shape (..., dim, 3)."""
        raise NotImplementedError


class PoseMap(FeatureMap):
    """``phi = C q`` (``affine``: ``[C q, 1]``): the paper's law on the observed pose."""

    partial = True

    def __init__(self, affine: bool):
        self.affine = affine
        self.name = "pose_affine" if affine else "pose"

    def labels(self, observed):
        return list(observed) + (["1"] if self.affine else [])

    def value(self, q, reference, index):
        phi = q[..., index]
        if self.affine:
            phi = np.concatenate([phi, np.ones(q.shape[:-1] + (1,))], axis=-1)
        return phi

    def jacobian(self, q, reference, index):
        jac = np.eye(3)[index]
        if self.affine:
            jac = np.vstack([jac, np.zeros((1, 3))])
        return np.broadcast_to(jac, q.shape[:-1] + jac.shape)


class TrackingErrorMap(FeatureMap):
    r"""
    The tracking error in the robot's frame, optionally with Kanayama's terms.

    The Jacobian follows from ``de_x/dq = [-cos th, -sin th, e_y]``,
    ``de_y/dq = [sin th, -cos th, -e_x]``, ``de_theta/dq = [0, 0, -1]`` (almost everywhere:
    the wrap of ``e_theta`` jumps at ``+-pi``); Kanayama's terms add
    ``d(v_r sin e_th)/dtheta = -v_r cos e_th`` and ``d(v_r (cos e_th - 1))/dtheta = v_r sin e_th``.
    """

    uses_reference = True
    feedforward = "arc"

    def __init__(self, kanayama: bool):
        self.kanayama = kanayama
        self.name = "tracking_error_kanayama" if kanayama else "tracking_error"

    def labels(self, observed):
        base = ["e_x", "e_y", "e_theta"]
        return base + (["v_r e_y", "v_r sin e_theta", "v_r (cos e_theta - 1)"]
                       if self.kanayama else [])

    def value(self, q, reference, index):
        e_x, e_y, e_th = tracking_errors(q, reference)
        phi = np.empty(e_x.shape + (6 if self.kanayama else 3,))
        phi[..., 0], phi[..., 1], phi[..., 2] = e_x, e_y, e_th
        if self.kanayama:
            v_r = np.asarray(reference, float)[..., 3]
            np.multiply(v_r, e_y, out=phi[..., 3])
            np.multiply(v_r, np.sin(e_th), out=phi[..., 4])
            np.multiply(v_r, np.cos(e_th) - 1.0, out=phi[..., 5])
        return phi

    def jacobian(self, q, reference, index):
        q = np.asarray(q, dtype=float)
        e_x, e_y, e_th = tracking_errors(q, reference)
        c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
        shape = np.broadcast_shapes(e_x.shape, q.shape[:-1])
        jac = np.zeros(shape + (6 if self.kanayama else 3, 3))
        jac[..., 0, 0], jac[..., 0, 1], jac[..., 0, 2] = -c, -s, e_y
        jac[..., 1, 0], jac[..., 1, 1], jac[..., 1, 2] = s, -c, -e_x
        jac[..., 2, 2] = -1.0
        if self.kanayama:
            v_r = np.asarray(reference, float)[..., 3]
            jac[..., 3, :] = v_r[..., None] * jac[..., 1, :]
            jac[..., 4, 2] = -v_r * np.cos(e_th)
            jac[..., 5, 2] = v_r * np.sin(e_th)
        return jac


#: Every feature map, by name. A new map: a :class:`FeatureMap` subclass, an entry here, and
#: its branch in :func:`kernel._features` (the compiled evaluation the synthesis runs on).
MAPS = {m.name: m for m in (PoseMap(False), PoseMap(True), TrackingErrorMap(False),
                            TrackingErrorMap(True))}
FEATURE_KINDS = tuple(MAPS)


@dataclass(frozen=True)
class Features:
    """
    A feature map with its observation: what ``K`` multiplies.

    Parameters
    ----------
    kind : str
        One of :data:`FEATURE_KINDS`.
    observed : sequence of str
        Observed pose components (default all three); kept in pose order.

    Raises
    ------
    ValueError
        For an unknown map, an invalid ``observed``, or partial observation with a map
        that needs the whole pose.

    """

    kind: str = "pose"
    observed: tuple = POSE_COMPONENTS

    def __post_init__(self):
        if self.kind not in MAPS:
            raise ValueError(f"features must be one of {', '.join(FEATURE_KINDS)}, got "
                             f"{self.kind!r}")
        observed = check_observed(self.observed)
        if not MAPS[self.kind].partial and set(observed) != set(POSE_COMPONENTS):
            raise ValueError(f"observed: features {self.kind} need the whole pose (x, y, theta): "
                             f"every tracking-error component depends on theta, got "
                             f"{list(observed)}")
        # canonical order so that the same set always gives the same K layout
        object.__setattr__(self, "observed", tuple(c for c in POSE_COMPONENTS if c in observed))
        positions = [POSE_COMPONENTS.index(c) for c in self.observed]
        contiguous = positions == list(range(positions[0], positions[-1] + 1))
        # a slice when it can be one: q[..., index] is then a view, not a copy
        object.__setattr__(self, "_index", slice(positions[0], positions[-1] + 1) if contiguous
                           else np.array(positions))

    @property
    def map(self) -> FeatureMap:
        return MAPS[self.kind]

    @property
    def index(self):
        """Observed pose components as an index of the last axis (a slice when contiguous)."""
        return self._index

    @property
    def uses_reference(self) -> bool:
        """Tell whether ``phi`` depends on the reference (the controller needs one)."""
        return self.map.uses_reference

    @property
    def default_feedforward(self) -> str:
        """Name the feed-forward mode these features are meant with (``none`` for the paper's)."""
        return self.map.feedforward

    @property
    def selection(self) -> np.ndarray:
        """Observation matrix ``C`` (n_observed x 3)."""
        return np.eye(3)[self._index]

    @property
    def affine(self) -> bool:
        return self.kind == "pose_affine"

    @property
    def labels(self) -> list:
        return self.map.labels(self.observed)

    @property
    def dim(self) -> int:
        """Count the features, i.e. the columns of K."""
        return len(self.labels)

    def value(self, q, reference=None) -> np.ndarray:
        """
        Return ``phi(q, r)`` for poses (..., 3), shape (..., dim).

        ``reference`` (..., 5) rows ``[x_d, y_d, theta_d, v_r, omega_r]`` broadcast
        against ``q``; maps on the absolute pose ignore it (it may be None for them).
        """
        q = np.asarray(q, dtype=float)
        return self.map.value(q, self._reference(q, reference), self._index)

    def jacobian(self, q, reference=None) -> np.ndarray:
        """Return ``d phi / d q`` with shape (..., dim, 3)."""
        q = np.asarray(q, dtype=float)
        return self.map.jacobian(q, self._reference(q, reference), self._index)

    def _reference(self, q, reference):
        if not self.uses_reference:
            return reference
        if reference is None:
            raise ValueError(f"features {self.kind} need the reference (x_d, y_d, theta_d, v_r, "
                             "omega_r)")
        return np.asarray(reference, dtype=float)

    def describe(self) -> dict:
        return {"features": self.kind, "observed": list(self.observed)}
