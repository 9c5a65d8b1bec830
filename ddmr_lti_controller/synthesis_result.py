"""The outcome of a synthesis, whichever method gave it (:mod:`.synthesis`)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .optim import NonFiniteError, check_finite
from .rollout import Problem, metrics


class SynthesisError(RuntimeError):
    """The synthesis failed (non-finite cost or gradient, diverging iterates)."""


@dataclass
class SynthesisResult:
    """
    Outcome of a synthesis run.

    ``cost_history`` holds the best J after each iteration (index 0: the
    starting gain); ``rollouts`` counts closed-loop simulations (one per gain
    per cost evaluation, each with its gradient pass).
    """

    K: np.ndarray
    J: float
    initial_J: float
    method: str
    iterations: int
    rollouts: int
    wall_s: float
    converged: bool
    cost_history: list = field(default_factory=list)
    message: str = ""
    start_costs: list = field(default_factory=list)
    start_initial_costs: list = field(default_factory=list)
    #: ``lbfgs``: where each start ended (K of each, in the order of ``start_costs``)
    start_gains: list = field(default_factory=list, repr=False)
    #: labels of the starts whose J is in ``start_initial_costs`` (``initial_gain`` first)
    start_labels: list = field(default_factory=list)
    #: ensemble synthesis only: the objective and the held-out report
    #: (:func:`ensemble.held_out_report`); J, initial_J, cost_history are then the objective's
    ensemble: dict | None = None
    #: what ``message`` says, as data (:func:`synthesize`; the same keys for every method):
    #: ``initial_J_of_starts`` (label -> J of ``initial_gain`` and each principled start),
    #: ``gain_bound``, ``gain_bound_raised``, ``clipped_starts``, ``kanayama_twist_J``
    #: (None unless computed), ``above_kanayama``, ``no_start_improved``
    report: dict = field(default_factory=dict)
    #: the compiled Problem the result was computed on (:func:`synthesize`)
    problem: Problem | None = None

    def summary(self, problem: Problem) -> dict:
        """Return the JSON summary printed by ``ddmr-synthesize --json``."""
        m = metrics(problem, self.K)
        out = {"J": m["J"], "initial_J": self.initial_J, "E": m["E"],
               "final_position_error": m["final_position_error"],
               "max_wheel_speed": m["max_wheel_speed"], "K": self.K.tolist(),
               "features": problem.features.kind, "observed": list(problem.features.observed),
               "saturation": problem.saturation, "method": self.method,
               "iterations": self.iterations, "rollouts": self.rollouts, "wall_s": self.wall_s,
               "converged": self.converged, "message": self.message,
               "cost_history": [float(c) for c in self.cost_history]}
        for key in ("spectral_radius", "spectral_radius_max", "spectral_radius_exceeded"):
            if key in self.report:
                out[key] = self.report[key]
        if self.ensemble is not None:
            out["ensemble"] = self.ensemble
        return out


def _check_finite(J, grad, what):
    try:
        check_finite(J, grad, what)
    except NonFiniteError as exc:
        raise SynthesisError(str(exc)) from None
