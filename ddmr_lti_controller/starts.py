"""
Principled starting gains of the synthesis, per feature map.

The batched L-BFGS of :mod:`ddmr_lti_controller.synthesis` starts from ``K0`` (the
scenario's ``initial_gain``, the paper's ``1e-6`` by default), from the gains below, from
random perturbations of these, and from uniform random gains, all in one batched rollout.

``tracking_error_kanayama``
    Kanayama's law with textbook gains and with gains tuned on the same J
    (:func:`kanayama.tune_kanayama`), each as the K of this map
    (:func:`kanayama.kanayama_gain_matrix`). Since L-BFGS only accepts decreasing steps,
    the synthesised J is never above the J of these gains under the scenario's
    feed-forward (with ``feedforward: twist`` that is Kanayama's law itself).
``tracking_error``
    The same two laws linearised at the reference's mean speed
    (:func:`kanayama.linearised_kanayama_matrix`).
maps on the absolute pose
    None: their starts are ``K0`` and uniform random gains, as in the paper's setting.
"""
from __future__ import annotations

import numpy as np

from . import kanayama


def principled_starts(scenario, textbook=None, tuned=None) -> list:
    """
    Return ``[(label, K), ...]`` for the scenario's feature map (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The scenario whose synthesis starts from these gains.
    textbook, tuned : array_like (3,), optional
        Kanayama gains ``(k_x, k_y, k_theta)`` already known for this scenario (computed
        when not given: :func:`kanayama.scenario_textbook_gains`, :func:`kanayama.tune_kanayama`).

    """
    kind = scenario.features.kind
    if kind not in ("tracking_error", "tracking_error_kanayama"):
        return []
    if textbook is None:
        textbook = kanayama.scenario_textbook_gains(scenario, standstill=True)
    if tuned is None:
        tuned = kanayama.tune_kanayama(scenario, textbook=textbook).gains
    laws = (("kanayama_textbook", textbook), ("kanayama_tuned", tuned))
    if kind == "tracking_error_kanayama":
        return [(label, kanayama.kanayama_gain_matrix(g, scenario.robot)) for label, g in laws]
    v, _ = scenario.trajectory.twist(scenario.times)
    v_bar = float(np.mean(v))
    return [(f"{label}_linearised", kanayama.linearised_kanayama_matrix(g, v_bar, scenario.robot))
            for label, g in laws]
