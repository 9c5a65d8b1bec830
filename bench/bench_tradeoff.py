r"""
The price of robustness against robustness: what one constant K can have of both.

Two goals of the default K pull apart: its nominal J at most 1.10 times the nominal K's
(the price of robustness), and its mean J over held-out robots at most 1.2 times its own
nominal J in every class (robustness). This bench sweeps the weight ``w`` of the nominal
robot in the objective of the default synthesis,

.. math::

    f_w(K) = w\, J_0(K) + (1 - w)\, \mathrm{CVaR}_{0.1}\big(J_0(K), \dots, J_{M-1}(K)\big),

member 0 being the nominal robot of the default ensemble (:func:`ensemble.default_ensemble`,
the same members, the screened search and the margin 0.98 as the default synthesis):
``w = 0`` is the default K, ``w = 1`` the nominal synthesis from the same 42 starts. Every
K is judged as in ``bench_robust.py``, on its held-out robots (seed 1, 500 per class), and
its price is taken against the nominal K of ``bench/results/robust.json`` (1024 starts).

Per case and weight: the price, the largest mean / nominal and worst / nominal over the six
classes (and which class), and the divergences. A weight meets both goals when its price
is at most 1.10 and every class's mean / nominal at most 1.2.

Writes bench/results/tradeoff.json and tradeoff.md.
``python -m bench.bench_tradeoff [--cases line circle sinusoid] [--periods 0.4 0.064]
[--weights 0 0.25 0.5 0.75 0.9 1]`` (the defaults; about 15 min).
"""
import argparse
import json
import os
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from bench.bench_robust import (CASES, CLASSES, GOALS, HELD_OUT, class_spec, judge,
                                scenario_of)
from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller import stability
from ddmr_lti_controller import synthesis as syn
from ddmr_lti_controller.ensemble import EnsembleObjective, draw_members, risk_weights
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.starts import principled_starts

WEIGHTS = (0.0, 0.25, 0.5, 0.75, 0.9, 1.0)


class Blended:
    """``f_w`` of the module docstring over the members of an ensemble objective."""

    def __init__(self, ensemble: EnsembleObjective, w: float):
        self.ensemble, self.w, self.members = ensemble, float(w), ensemble.members

    def screen(self):
        inner = self.ensemble.screen()
        return None if inner is None else Blended(inner, self.w)

    def __call__(self, K):
        J, G = self.ensemble.member_costs(K)
        spec = self.ensemble.spec
        c = (1.0 - self.w) * risk_weights(J, spec.objective, spec.alpha)
        c[:, 0] += self.w  # member 0: the nominal robot
        return np.sum(c * J, axis=1), np.einsum("sm,smij->sij", c, G)


def synthesise(sc, w: float, starts) -> np.ndarray:
    """Return the K of ``f_w``: the default synthesis' search with the blended objective."""
    pb = Problem.from_scenario(sc)
    spec = sc.ensemble_for()
    objective = Blended(EnsembleObjective(pb, spec), w)
    bound, _ = syn.start_box(sc, starts)
    cfg = sc.synthesis
    res = syn.multistart_search(pb, sc.initial_gain(), objective,
                                syn.default_starts(spec.members), cfg.seed, bound,
                                syn.DEFAULT_ITERATIONS["lbfgs"], cfg.tolerance, cfg.init_scale,
                                sc.margin_for(), extra_starts=[K for _, K in starts])
    return np.asarray(res.K)


def run_case(case, h, weights, nominal_K_J):
    nominal_sc = scenario_of(case, h, ensemble=False)
    pb = Problem.from_scenario(nominal_sc)
    held = {name: draw_members(class_spec(name, h), pb, HELD_OUT, stream=1) for name in CLASSES}
    textbook = kan.textbook_gains_of(pb, standstill=True)
    tuned = kan.tune_kanayama(pb, textbook=textbook).gains
    starts = principled_starts(nominal_sc, textbook=textbook, tuned=tuned)
    sc = scenario_of(case, h, ensemble=True)
    rows = []
    for w in weights:
        t0 = time.perf_counter()
        K = synthesise(sc, w, starts)
        r = judge(pb, K, held)
        means = {k: v["mean_over_nominal"] for k, v in r["classes"].items()}
        worsts = {k: v["worst_over_nominal"] for k, v in r["classes"].items()}
        row = dict(weight=w, nominal_J=r["nominal_J"], price=r["nominal_J"] / nominal_K_J,
                   worst_mean_over_nominal=max(means.values()),
                   worst_mean_class=max(means, key=means.get),
                   worst_worst_over_nominal=max(worsts.values()),
                   worst_worst_class=max(worsts, key=worsts.get),
                   divergences=sum(v["divergences"] for v in r["classes"].values()),
                   spectral_radius=stability.largest_spectral_radius(pb, K),
                   K=K.tolist(), wall_s=time.perf_counter() - t0)
        row["both_goals"] = bool(row["price"] <= GOALS["price"]
                                 and row["worst_mean_over_nominal"] <= GOALS["mean_over_nominal"]
                                 and row["divergences"] == 0)
        rows.append(row)
        print(f"{case} h={h} w={w:g}: price {row['price']:.3f}, mean/nominal "
              f"{row['worst_mean_over_nominal']:.2f} ({row['worst_mean_class']}), worst/nominal "
              f"{row['worst_worst_over_nominal']:.2f}, diverged {row['divergences']}, rho "
              f"{row['spectral_radius']:.3f} ({row['wall_s']:.0f} s)", flush=True)
    return rows


def markdown(results) -> str:
    L = ["# Price of robustness against robustness", "",
         f"Machine: {results['machine']}. Command: `python -m bench.bench_tradeoff`. "
         "w: weight of the nominal robot in the objective (0: the default K). Price: "
         "nominal J / the nominal K's (robust.json). Mean and worst / nominal: the largest "
         f"over the six held-out classes ({HELD_OUT} robots each). Both goals: price <= "
         f"{GOALS['price']}, every class's mean / nominal <= {GOALS['mean_over_nominal']}, "
         "no divergence.", "",
         "| case | w | nominal J | price | mean / nominal (class) | worst / nominal (class) "
         "| diverged | spectral radius | both goals |", "|---|---|---|---|---|---|---|---|---|"]
    for case, rows in results["cases"].items():
        for r in rows:
            L.append(f"| {case} | {r['weight']:g} | {r['nominal_J']:.4g} | {r['price']:.3f} | "
                     f"{r['worst_mean_over_nominal']:.2f} ({r['worst_mean_class']}) | "
                     f"{r['worst_worst_over_nominal']:.2f} ({r['worst_worst_class']}) | "
                     f"{r['divergences']} | {r['spectral_radius']:.3f} | "
                     f"{'met' if r['both_goals'] else 'missed'} |")
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["line", "circle", "sinusoid"],
                    choices=sorted(CASES))
    ap.add_argument("--periods", type=float, nargs="+", default=[0.4, 0.064])
    ap.add_argument("--weights", type=float, nargs="+", default=list(WEIGHTS))
    args = ap.parse_args(argv)
    with open(os.path.join(_common.RESULTS, "robust.json"), encoding="utf-8") as fh:
        robust = json.load(fh)["results"]
    results = {"machine": _common.machine(), "cases": {}}
    for h in args.periods:
        for case in args.cases:
            key = f"{case} h={h:g}"
            nominal = robust[key]["controllers"]["nominal K"]["nominal_J"]
            results["cases"][key] = run_case(case, h, args.weights, nominal)
            _common.write_json("tradeoff.json", results)
            _common.write_text("tradeoff.md", markdown(results))
    return results


if __name__ == "__main__":
    main()
