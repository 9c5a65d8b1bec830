"""
Robust by default: the default ensemble, and ``ensemble: none`` for the nominal synthesis.

A scenario without ``synthesis.ensemble`` is synthesised over
:func:`ensemble.default_ensemble`; ``ensemble: none`` is the paper's nominal synthesis.

What the default holds, how the file spells it, and what the CLI and the gains file's
header report of a K: its nominal J, the held-out robots and the spectral radius.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml

from ddmr_lti_controller import gains as gains_module
from ddmr_lti_controller.ensemble import (DEFAULT_MEMBERS, DEFAULT_SCREEN_MEMBERS,
                                          PLANT_EFFECTS, default_effects, default_ensemble)
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.scenario_file import loads_scenario
from ddmr_lti_controller.synthesis import synthesize
from ddmr_lti_controller.tools import cli
from helpers import PAPER, SCENARIOS, SUITE


def doc_of(path):
    return yaml.safe_load(open(path, encoding="utf-8"))


def test_the_default_ensemble_holds_every_plant_effect_of_a_real_e_puck():
    spec = default_ensemble(0.4)
    assert spec.members == DEFAULT_MEMBERS and spec.include_nominal
    assert spec.objective == "cvar" and spec.alpha == 0.1
    assert spec.wheel_radius_scale == (0.95, 1.05) and spec.wheel_base_scale == (0.9, 1.1)
    assert spec.odometry_noise == pytest.approx((0.01, np.deg2rad(1.0)))
    assert spec.actuation_latency == (0.0, 0.4)  # up to one period
    assert default_ensemble(0.064).actuation_latency == (0.0, 0.064)
    assert spec.wheel_slip == (0.0, 0.15) and spec.motor_time_constant == (0.05, 0.15)
    assert spec.encoder_resolution == (1000, 1000)
    assert 0 < spec.screen_members == DEFAULT_SCREEN_MEMBERS < spec.members  # screened starts


def test_a_scenario_without_an_ensemble_gets_the_default_and_none_is_nominal():
    doc = doc_of(f"{SCENARIOS}/epuck_circle.yaml")
    assert "ensemble" not in doc["synthesis"]
    sc = load_scenario(f"{SCENARIOS}/epuck_circle.yaml")
    assert sc.ensemble_for() == default_ensemble(doc["control_period"])
    assert sc.margin_for() == 0.98
    for nominal in ("none", None):  # the paper's problem: no ensemble and no margin
        doc["synthesis"]["ensemble"] = nominal
        nominal_sc = loads_scenario(yaml.safe_dump(doc))
        assert nominal_sc.ensemble_for() is None and nominal_sc.margin_for() is None
    doc["synthesis"]["spectral_radius_max"] = 0.9  # unless it asks for one
    assert loads_scenario(yaml.safe_dump(doc)).margin_for() == 0.9
    doc["synthesis"] = {"method": "paper_gd"}  # the paper's methods are nominal
    assert loads_scenario(yaml.safe_dump(doc)).ensemble_for() is None


def test_the_default_is_built_for_the_period_and_the_method_it_runs_with():
    sc = load_scenario(f"{SCENARIOS}/epuck_circle.yaml")
    faster = sc.with_changes(control_period=0.1)  # its latency range follows the period
    assert faster.ensemble_for().actuation_latency == (0.0, 0.1)
    assert sc.ensemble_for("paper_gd") is None and sc.margin_for("paper_gd") is None
    short = sc.with_changes(duration=4.0)
    result = synthesize(short, method="paper_gd", max_iterations=3)  # no ensemble to refuse
    assert result.method == "paper_gd" and result.ensemble is None


def test_the_shipped_paper_scenario_and_the_suite_are_nominal():
    assert load_scenario(PAPER).synthesis.ensemble is None  # Sec. IV: J = 51.2329
    for name in ("line", "circle", "figure_eight", "sinusoid", "point"):
        assert load_scenario(f"{SUITE}/{name}.yaml").synthesis.ensemble is None


def test_the_cli_and_the_header_report_the_held_out_robots_and_the_margin(tmp_path, capsys):
    doc = doc_of(f"{SCENARIOS}/epuck_circle.yaml")
    doc.update(duration=8.0)
    doc["synthesis"] = {"n_starts": 2, "max_iterations": 5}
    path = tmp_path / "circle.yaml"
    path.write_text(yaml.safe_dump(doc))
    sc = load_scenario(str(path))
    small = dataclasses.replace(sc.ensemble_for(), members=3, held_out=8)
    doc["synthesis"]["ensemble"] = {
        k: (list(v) if isinstance(v, tuple) else v)
        for k, v in dataclasses.asdict(small).items()
        if v is not None and k not in ("initial_poses", "initial_pose_box",
                                       "initial_pose_count", "trajectories")}
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "gains.yaml"
    assert cli.synthesize_main([str(path), "-o", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "nominal J" in text and "held-out robots" in text and "spectral radius" in text
    assert "8 (seed 0, stream 1)" in text and "diverged" in text
    header = open(out, encoding="utf-8").read().split("/**", 1)[0]
    assert "nominal J = " in header and "held-out 8: mean" in header
    assert "spectral radius of the nominal loop along the reference: " in header
    assert cli.synthesize_main([str(path), "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    held = summary["ensemble"]["held_out"]
    for key in ("nominal_J", "mean_J", "p95_J", "worst_J", "divergences"):
        assert key in held
    assert summary["spectral_radius"] == pytest.approx(held["spectral_radius"], rel=1e-12)
    assert gains_module.load_gains(str(out)).features.kind == "tracking_error_kanayama"


def test_the_default_effects_are_every_plant_effect_of_the_default_ensemble():
    for h in (0.4, 0.064, 0.02):
        effects, full = default_effects(h), default_ensemble(h)
        assert set(effects) == set(PLANT_EFFECTS)
        assert all(effects[k] is not None and effects[k] == getattr(full, k) for k in effects)
        assert effects["actuation_latency"] == (0.0, h)
