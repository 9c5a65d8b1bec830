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
    (:func:`ddmr_lti_controller.kanayama.kanayama_gain_matrix`);
    ``tracking_error_scheduled``: ``phi = [lambda_0(v_r) e, ..., lambda_32(v_r) e]``, the
    error weighted by the hat functions of the reference speed on the nodes -0.16 to
    0.16 m/s every 0.01 m/s (:func:`step_model.scheduled_features`), in which a gain table
    ``K(v_r)`` interpolated linearly (WPILib's LTV unicycle law,
    :mod:`ddmr_lti_controller.ltv`) is one constant K (2 x 99). They need the whole pose
    (every error component depends on theta), so they refuse partial observation.

A map is one registry entry (:class:`FeatureMap` in :data:`MAPS`): its labels, its
flags, and one scalar function of :mod:`ddmr_lti_controller.step_model` that writes
``phi`` and ``dphi/dq``. The controller core calls that function on each pose, the compiled
kernel compiles the same function into its loops, and the test oracle checks both, so a new
map is one entry here and one function there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import step_model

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


@dataclass(frozen=True)
class FeatureMap:
    """
    One feature map ``phi(q, r)``: a registry entry of :data:`MAPS`.

    Attributes
    ----------
    name : str
        The name in scenario files, gains files and the ``features`` parameter.
    function : callable
        ``function(s0, s1, s2, row, index, phi, D)`` of :mod:`step_model`: writes ``phi``
        (m,) and ``D = dphi/dq`` (m, 3) for the pose ``(s0, s1, s2)`` the law sees, the
        reference row and the observed components ``index``.
    labels : callable
        ``labels(observed) -> list``: the name of each feature, i.e. of each column of K.
    uses_reference : bool
        True if ``phi`` depends on the reference (then the controller needs one).
    partial : bool
        True if the map accepts partial observation (``observed`` a subset of the pose).
    feedforward : str
        The default feed-forward mode for this map.

    """

    name: str
    function: object
    labels: object
    uses_reference: bool = False
    partial: bool = False
    feedforward: str = "none"


_ERRORS = ["e_x", "e_y", "e_theta"]


def schedule_speeds() -> np.ndarray:
    """Return the nodes [m/s] of the speed schedule of ``tracking_error_scheduled``."""
    return (step_model.SCHEDULE_FIRST
            + step_model.SCHEDULE_STEP * np.arange(step_model.SCHEDULE_NODES))


def _scheduled_labels():
    return [f"{e} @ {v:+.2f} m/s" for v in schedule_speeds() for e in _ERRORS]


#: Every feature map, by name. A new map: its scalar function in :mod:`step_model` and an
#: entry here; the controller, the kernel and the oracle then run it.
MAPS = {m.name: m for m in (
    FeatureMap("pose", step_model.pose_features, lambda observed: list(observed), partial=True),
    FeatureMap("pose_affine", step_model.pose_affine_features,
               lambda observed: list(observed) + ["1"], partial=True),
    FeatureMap("tracking_error", step_model.tracking_error_features,
               lambda observed: list(_ERRORS), uses_reference=True, feedforward="arc"),
    FeatureMap("tracking_error_kanayama", step_model.kanayama_features,
               lambda observed: _ERRORS + ["v_r e_y", "v_r sin e_theta", "v_r (cos e_theta - 1)"],
               uses_reference=True, feedforward="arc"),
    FeatureMap("tracking_error_scheduled", step_model.scheduled_features,
               lambda observed: _scheduled_labels(), uses_reference=True, feedforward="arc"),
)}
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
        object.__setattr__(self, "_index", np.array(
            [POSE_COMPONENTS.index(c) for c in self.observed], dtype=np.int64))

    @property
    def map(self) -> FeatureMap:
        return MAPS[self.kind]

    @property
    def observed_index(self) -> np.ndarray:
        """Observed pose components as indices 0, 1, 2 of ``[x, y, theta]`` (int64)."""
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

    def value_and_jacobian(self, q, reference=None):
        """
        Return ``phi(q, r)`` (..., dim) and ``dphi/dq`` (..., dim, 3) for poses (..., 3).

        ``reference`` (..., 5) rows ``[x_d, y_d, theta_d, v_r, omega_r]`` broadcast against
        ``q``; maps on the absolute pose ignore it (it may be None for them). Each pose is
        one call of the map's :mod:`step_model` function.
        """
        q = np.asarray(q, dtype=float)
        if reference is None:
            if self.uses_reference:
                raise ValueError(f"features {self.kind} need the reference (x_d, y_d, theta_d, "
                                 "v_r, omega_r)")
            reference = np.zeros(5)
        reference = np.asarray(reference, dtype=float)
        shape = np.broadcast_shapes(q.shape[:-1], reference.shape[:-1])
        qs = np.broadcast_to(q, shape + (3,)).reshape(-1, 3)
        rows = np.broadcast_to(reference, shape + (reference.shape[-1],)).reshape(qs.shape[0], -1)
        m, fn, index = self.dim, self.map.function, self._index
        phi, D = np.empty((qs.shape[0], m)), np.empty((qs.shape[0], m, 3))
        for i in range(qs.shape[0]):
            fn(float(qs[i, 0]), float(qs[i, 1]), float(qs[i, 2]), rows[i], index, phi[i], D[i])
        return phi.reshape(shape + (m,)), D.reshape(shape + (m, 3))

    def value(self, q, reference=None) -> np.ndarray:
        """Return ``phi(q, r)`` with shape (..., dim) (:meth:`value_and_jacobian`)."""
        return self.value_and_jacobian(q, reference)[0]

    def jacobian(self, q, reference=None) -> np.ndarray:
        """Return ``d phi / d q`` with shape (..., dim, 3) (:meth:`value_and_jacobian`)."""
        return self.value_and_jacobian(q, reference)[1]

    def describe(self) -> dict:
        return {"features": self.kind, "observed": list(self.observed)}
