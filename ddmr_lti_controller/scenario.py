"""
Scenarios: the validated :class:`Scenario` and how it is read from a file.

A scenario fixes everything the offline synthesis needs: the robot, the desired
trajectory, the initial pose, the horizon ``[0, t_f]`` and control period ``h``
(``N = t_f / h`` steps, the paper's Step 0), the weights ``P`` and ``Q`` of the
cost (12), the feedback features and saturation, and the synthesis method.

Every problem is reported as a :class:`ScenarioError` whose message starts with
the key path (``weights.Q[2]: ...``); no other exception escapes
:func:`load_scenario` for any YAML document. The YAML reader is
:mod:`.scenario_file` (loaded on first use: a node that reads no scenario file
never loads it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from .features import Features
from .feedforward import FEEDFORWARD_MODES
from .constants import SPECTRAL_RADIUS_MAX
from .model import SATURATION_MODES, RobotParams
from .trajectory import Trajectory
from .validation import number_problem

if TYPE_CHECKING:  # the ensemble module is offline code: loaded only to parse its block
    from .ensemble import EnsembleSpec

METHODS = ("lbfgs", "paper_gd", "paper_vectorized")
MAX_STEPS = 200_000  # N above this is refused: the rollout stores N x 3 states per start
#: Default box ``|K_ij| <= gain_bound`` of the synthesis per kind of feature map. On the
#: absolute pose 50 (the paper's K is within +-5). On the tracking error the entries scale
#: with the wheel geometry: Kanayama's ``k_y`` alone gives ``l/(2r) k_y = 1.27 k_y`` (the
#: textbook k_y of the paper line is 450), so the box must hold such gains.
DEFAULT_GAIN_BOUND = {"pose": 50.0, "reference": 1e5}


def default_gain_bound(features) -> float:
    """Return the default box of the synthesis for a feature map (:data:`DEFAULT_GAIN_BOUND`)."""
    return DEFAULT_GAIN_BOUND["reference" if features.uses_reference else "pose"]


class ScenarioError(ValueError):
    """A scenario (or gains) document is invalid; the message names the key path."""


#: The number rules of the synthesis options (:func:`validation.number`), checked by
#: :class:`SynthesisConfig` however it is built (the file reader checks them first).
_SYNTHESIS_RULES = {"n_starts": {"integer": True, "low": 1},
                    "seed": {"integer": True, "low": 0}, "gain_bound": {"positive": True},
                    "max_iterations": {"integer": True, "low": 1},
                    "tolerance": {"nonnegative": True}, "step": {"positive": True},
                    "init_scale": {"positive": True}, "R": {"nonnegative": True},
                    "spectral_radius_max": {"positive": True}}


def check_horizon(duration, control_period) -> int:
    """
    Return ``N``, the number of control periods in ``duration`` [s].

    ``duration`` must be a whole number (>= 1) of ``control_period`` [s], at most
    :data:`MAX_STEPS` of them; else :class:`ScenarioError` naming ``duration``.
    """
    h, duration = float(control_period), float(duration)
    if not (math.isfinite(h) and h > 0.0):
        _fail("control_period", f"must be > 0, got {h}")
    n = duration / h
    if not math.isfinite(n) or n > MAX_STEPS + 1:
        _fail("duration", f"{duration} s / {h} s = {n:.6g} steps exceeds the limit of "
                          f"{MAX_STEPS}")
    if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
        _fail("duration", f"{duration} s is not a whole number (>= 1) of control periods "
                          f"of {h} s")
    if round(n) > MAX_STEPS:
        _fail("duration",
              f"{duration} s / {h} s = {round(n)} steps exceeds the limit of {MAX_STEPS}")
    return int(round(n))


@dataclass(frozen=True)
class SynthesisConfig:
    """
    Options of the gain synthesis (``synthesis:`` block).

    Attributes
    ----------
    method : {'lbfgs', 'paper_gd', 'paper_vectorized'}
    n_starts : int or None
        Number of starting gains for ``lbfgs`` (the first is ``initial_gain``); None:
        :func:`synthesis.default_starts`, about :data:`synthesis.START_BUDGET` rollouts per
        evaluation (1024 starts on the nominal robot, fewer over an ensemble).
    seed : int
        Seed of the random starts.
    gain_bound : float or None
        Box ``|K_ij| <= gain_bound``: the closed bounded convex set of Sec. III-B
        (None: :data:`DEFAULT_GAIN_BOUND` of the feature map).
    max_iterations : int or None
        Iteration cap (method default when None: 300 for lbfgs, 5000 for the paper's).
    tolerance : float
        ``lbfgs``: projected-gradient tolerance. Paper methods: the ``delta`` of
        Step 5 (stop when ``J <= delta``).
    step : float or None
        ``epsilon`` of the update rule (18) for the paper methods (None: the
        method's default, :func:`synthesis.default_step`).
    initial_gain : ndarray or None
        ``K_0`` (2 x dim); None means the paper's ``1e-6`` everywhere.
    init_scale : float
        Half-width of the uniform distribution of the random starts' gains.
    R : float
        Weight of the ``kbar^T R kbar`` term of (10) (``paper_vectorized``), ``R = R I``.
    ensemble : EnsembleSpec, "default" or None
        ``lbfgs`` only: optimise one K over an ensemble of perturbed robots
        (:mod:`ddmr_lti_controller.ensemble`); :data:`DEFAULT`: the default ensemble,
        built for the scenario's period when it is synthesised
        (:meth:`Scenario.ensemble_for`; a scenario file without the key); None: the
        nominal robot only.
    warm_start : ndarray or None
        The K of a related scenario (``synthesis.warm_start``: a gains file for the same
        feature map), one more start of ``lbfgs`` (:mod:`ddmr_lti_controller.starts`).
    spectral_radius_max : float or None
        ``lbfgs`` on a map that uses a reference: the largest spectral radius of the
        nominal loop linearised along the reference that the synthesis keeps
        (:class:`stability.MarginPenalty`; None: no margin). :data:`DEFAULT` (a
        scenario file without the key): :data:`constants.SPECTRAL_RADIUS_MAX` for a
        synthesis over an ensemble, none for the nominal one
        (:meth:`Scenario.margin_for`).

    """

    method: str = "lbfgs"
    n_starts: int | None = None
    seed: int = 0
    gain_bound: float | None = None
    max_iterations: int | None = None
    tolerance: float | None = None
    step: float | None = None
    initial_gain: np.ndarray | None = None
    init_scale: float = 2.0
    R: float = 0.0
    ensemble: EnsembleSpec | str | None = None
    warm_start: np.ndarray | None = None
    spectral_radius_max: float | str | None = None

    def __post_init__(self):
        if self.method not in METHODS:
            _fail("synthesis.method", f"expected one of {', '.join(METHODS)}, got {self.method!r}")
        for name, rules in _SYNTHESIS_RULES.items():
            value = getattr(self, name)
            problem = (None if value is None or value is DEFAULT
                       else number_problem(value, **rules))
            if problem is not None:
                _fail(f"synthesis.{name}", problem)
        if isinstance(self.ensemble, str) and self.ensemble is not DEFAULT:
            _fail("synthesis.ensemble", f"expected a mapping, default or none, got "
                                        f"{self.ensemble!r}")
        if self.ensemble not in (None, DEFAULT) and self.method != "lbfgs":
            _fail("synthesis.ensemble", f"needs method lbfgs, got {self.method!r}")


@dataclass(frozen=True)
class Scenario:
    """
    A validated scenario. ``P`` and ``Q`` are the diagonals of the weight matrices.

    ``feedforward`` None means the default of the features (``arc`` for the
    tracking-error maps, ``none`` for the paper's maps on the absolute pose).
    """

    robot: RobotParams
    trajectory: Trajectory
    initial_pose: np.ndarray
    duration: float
    control_period: float
    P: np.ndarray
    Q: np.ndarray
    features: Features
    saturation: str = "clip"
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)
    feedforward: str | None = None
    source: str | None = None
    document: dict | None = field(default=None, repr=False, compare=False)
    #: ``feedback.latency_compensation`` [s] in ``[0, control_period]``
    #: (:class:`rollout.Problem`); 0: none.
    latency_compensation: float = 0.0

    def __post_init__(self):
        """
        Check what holds between fields, however the scenario was built.

        :func:`parse_scenario` checks each key as it reads it; this runs for every
        :class:`Scenario`, so that :meth:`with_changes` cannot make an invalid one:
        a whole number of control periods, at most :data:`MAX_STEPS`; vectors of the
        right size; known modes; an ``initial_gain`` of the features' size inside the box.
        """
        check_horizon(self.duration, self.control_period)
        for name, low in (("initial_pose", None), ("P", 0.0), ("Q", 0.0)):
            v = np.asarray(getattr(self, name), dtype=float)
            below = low is not None and bool(np.any(v < low))
            if v.shape != (3,) or not np.all(np.isfinite(v)) or below:
                _fail(name if name == "initial_pose" else f"weights.{name}",
                      f"expected 3 finite numbers{' >= 0' if low is not None else ''}, got "
                      f"{v.tolist()}")
        if not (np.any(np.asarray(self.P) > 0) or np.any(np.asarray(self.Q) > 0)):
            _fail("weights", "P and Q are all zero: the cost would be identically zero")
        if self.saturation not in SATURATION_MODES:
            _fail("feedback.saturation", f"expected one of {', '.join(SATURATION_MODES)}, got "
                                         f"{self.saturation!r}")
        if self.feedforward is not None and self.feedforward not in FEEDFORWARD_MODES:
            _fail("feedback.feedforward", f"expected one of {', '.join(FEEDFORWARD_MODES)}, "
                                          f"got {self.feedforward!r}")
        if not 0.0 <= self.latency_compensation <= self.control_period:
            _fail("feedback.latency_compensation",
                  f"must be within [0, control_period = {self.control_period}] s, got "
                  f"{self.latency_compensation}")
        latency = getattr(self.ensemble_for(), "actuation_latency", None)
        if latency is not None and latency[1] > self.control_period:
            _fail("synthesis.ensemble.actuation_latency",
                  f"must be within [0, control_period = {self.control_period}] s (a command acts "
                  f"before the next one), got {list(latency)}")
        K0 = self.synthesis.initial_gain
        if K0 is not None:
            if np.shape(K0) != (2, self.features.dim):
                _fail("synthesis.initial_gain", f"expected 2 x {self.features.dim} for features "
                                                f"{self.features.kind}, got {np.shape(K0)}")
            if np.any(np.abs(K0) > self.gain_bound):
                _fail("synthesis.initial_gain", f"entries exceed gain_bound {self.gain_bound}")

    @property
    def n_steps(self) -> int:
        """``N`` of Step 0: the number of control periods in ``[0, t_f]``."""
        return int(round(self.duration / self.control_period))

    @property
    def times(self) -> np.ndarray:
        """Sample times ``t_k = k h``, ``k = 0..N`` [s]."""
        return np.arange(self.n_steps + 1) * self.control_period

    def reference(self) -> np.ndarray:
        """Desired poses ``q^d(t_k)``, shape (N+1, 3)."""
        return self.trajectory.pose(self.times)

    @property
    def feedforward_mode(self) -> str:
        """Name the feed-forward mode in force (:data:`feedforward.FEEDFORWARD_MODES`)."""
        return self.feedforward or self.features.default_feedforward

    @property
    def gain_bound(self) -> float:
        """Give the box ``|K_ij| <= gain_bound`` of the synthesis (the file's, else the map's)."""
        if self.synthesis.gain_bound is not None:
            return self.synthesis.gain_bound
        return default_gain_bound(self.features)

    def ensemble_for(self, method: str | None = None):
        """
        Return the ensemble a synthesis by ``method`` (default: the scenario's) runs over.

        The :class:`ensemble.EnsembleSpec` of the file, the default one
        (:func:`ensemble.default_ensemble` for this control period) for ``lbfgs`` when the
        file has none, or None: the nominal robot (``ensemble: none``, or a paper method).
        """
        spec = self.synthesis.ensemble
        if spec is not DEFAULT:
            return spec
        if (method or self.synthesis.method) != "lbfgs":
            return None
        from .ensemble import default_ensemble  # noqa: PLC0415 - offline only
        return default_ensemble(self.control_period)

    def margin_for(self, method: str | None = None) -> float | None:
        """Return the spectral radius the synthesis by ``method`` keeps (None: no margin)."""
        bound = self.synthesis.spectral_radius_max
        if bound is not DEFAULT:
            return bound
        return SPECTRAL_RADIUS_MAX if self.ensemble_for(method) is not None else None

    def initial_gain(self) -> np.ndarray:
        """``K_0`` of shape (2, dim): from the file, or the paper's ``1e-6`` matrix."""
        if self.synthesis.initial_gain is not None:
            return np.array(self.synthesis.initial_gain, dtype=float)
        return np.full((2, self.features.dim), 1e-6)

    def with_changes(self, **changes) -> "Scenario":
        """
        Return a copy with fields replaced.

        ``synthesis`` fields may be passed as ``synthesis={...}``.
        """
        syn = changes.pop("synthesis", None)
        if syn is not None:  # one new Scenario, checked once with all the changes
            changes["synthesis"] = replace(self.synthesis, **syn)
        return replace(self, **changes)


#: The value of ``synthesis.ensemble`` and ``spectral_radius_max`` in a file without them:
#: resolved for the scenario by :meth:`Scenario.ensemble_for` and :meth:`Scenario.margin_for`.
DEFAULT = "default"


def _fail(path: str, message: str):
    raise ScenarioError(f"{path}: {message}" if path else message)


def parse_scenario(doc, source: str | None = None) -> Scenario:
    """Validate a parsed YAML document and build the :class:`Scenario` (:mod:`.scenario_file`)."""
    from .scenario_file import parse_scenario as parse

    return parse(doc, source)


def load_scenario(path: str) -> Scenario:
    """Read and validate a scenario YAML file; raises :class:`ScenarioError` on any problem."""
    from .scenario_file import load_scenario as load

    return load(path)


def loads_scenario(text: str, source: str | None = None) -> Scenario:
    """Validate a scenario given as YAML text."""
    from .scenario_file import loads_scenario as loads

    return loads(text, source)
