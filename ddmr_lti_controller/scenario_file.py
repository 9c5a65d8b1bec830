"""
The scenario file reader: a YAML document -> a validated :class:`scenario.Scenario`.

One ``parse_*`` function per section (``robot``, ``trajectory``, ``weights``,
``feedback``, ``synthesis`` and its ``ensemble``); each names the key path of what it
refuses (:class:`scenario.ScenarioError`). What holds between sections (a whole number
of control periods, an initial gain inside the box) :class:`scenario.Scenario` checks
itself when it is built.
"""
from __future__ import annotations

import csv
import os
from typing import TYPE_CHECKING

import numpy as np
import yaml

from .features import FEATURE_KINDS, POSE_COMPONENTS, Features
from .feedforward import FEEDFORWARD_MODES
from .model import ROBOT_RANGES, SATURATION_MODES, RobotParams
from .scenario import (DEFAULT, METHODS, Scenario, ScenarioError, SynthesisConfig, _fail,
                       check_horizon)
from .step_model import MIN_TIME_CONSTANT
from .trajectory import (TRAJECTORY_TYPES, Circle, FigureEight, Line, Point, Samples, Trajectory,
                         load_samples_csv)
from .validation import MAX_MAGNITUDE, number, yaml_error_summary

if TYPE_CHECKING:  # the ensemble module is offline code: loaded only to parse its block
    from .ensemble import EnsembleSpec


# --------------------------------------------------------------------------- validation helpers


def _mapping(node, path, allowed, required=()):
    if not isinstance(node, dict):
        _fail(path or "document", f"expected a mapping, got {type(node).__name__}")
    for key in node:
        if not isinstance(key, str):
            _fail(path or "document", f"keys must be strings, got {key!r}")
    unknown = sorted(set(node) - set(allowed))
    if unknown:
        where = f"{path}." if path else ""
        _fail(f"{where}{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in required:
        if key not in node:
            where = f"{path}." if path else ""
            _fail(f"{where}{key}", "missing required key")
    return node


def _number(value, path, **rules):
    try:
        return number(value, max_magnitude=MAX_MAGNITUDE, **rules)
    except ValueError as exc:
        _fail(path, str(exc))


def _vector(value, path, length=None, min_length=None, **number_kw):
    if not isinstance(value, (list, tuple)):
        _fail(path, f"expected a list{f' of {length} numbers' if length else ''}, got {value!r}")
    if length is not None and len(value) != length:
        _fail(path, f"expected {length} numbers, got {len(value)}")
    if min_length is not None and len(value) < min_length:
        _fail(path, f"expected at least {min_length} numbers, got {len(value)}")
    return np.array([_number(v, f"{path}[{i}]", **number_kw) for i, v in enumerate(value)],
                    dtype=float)


def _choice(value, path, options):
    if not isinstance(value, str) or value not in options:
        _fail(path, f"expected one of {', '.join(options)}, got {value!r}")
    return value


# --------------------------------------------------------------------------- sections

def parse_robot(node, path="robot") -> RobotParams:
    node = _mapping(node, path, ("wheel_radius", "wheel_base", "max_wheel_speed"))
    defaults = RobotParams()
    kw = {k: _number(node.get(k, getattr(defaults, k)), f"{path}.{k}", low=low, high=high)
          for k, (low, high) in ROBOT_RANGES.items()}
    return RobotParams(**kw)


def parse_trajectory(node, path="trajectory", base_dir=".") -> Trajectory:
    if not isinstance(node, dict):
        _fail(path, f"expected a mapping, got {type(node).__name__}")
    kind = _choice(node.get("type"), f"{path}.type", TRAJECTORY_TYPES)
    if kind == "line":
        _mapping(node, path, ("type", "start", "velocity"), ("start", "velocity"))
        start = _vector(node["start"], f"{path}.start", 2)
        vel = _vector(node["velocity"], f"{path}.velocity", 2)
        if not np.any(vel != 0):
            _fail(f"{path}.velocity", "must not be zero (use type: point for a fixed pose)")
        return Line(tuple(start), tuple(vel))
    if kind == "circle":
        _mapping(node, path, ("type", "center", "radius", "angular_rate", "phase"),
                 ("center", "radius", "angular_rate"))
        rate = _number(node["angular_rate"], f"{path}.angular_rate")
        if rate == 0:
            _fail(f"{path}.angular_rate", "must not be zero")
        return Circle(tuple(_vector(node["center"], f"{path}.center", 2)),
                      _number(node["radius"], f"{path}.radius", positive=True), rate,
                      _number(node.get("phase", 0.0), f"{path}.phase"))
    if kind == "figure_eight":
        _mapping(node, path, ("type", "center", "amplitude", "period"),
                 ("center", "amplitude", "period"))
        return FigureEight(tuple(_vector(node["center"], f"{path}.center", 2)),
                           tuple(_vector(node["amplitude"], f"{path}.amplitude", 2,
                                         positive=True)),
                           _number(node["period"], f"{path}.period", positive=True))
    if kind == "point":
        _mapping(node, path, ("type", "pose"), ("pose",))
        return Point(tuple(_vector(node["pose"], f"{path}.pose", 3)))
    # samples
    _mapping(node, path, ("type", "t", "x", "y", "theta", "csv"))
    if "csv" in node:
        if any(k in node for k in ("t", "x", "y", "theta")):
            _fail(f"{path}.csv", "give either csv or the t, x, y lists, not both")
        if not isinstance(node["csv"], str):
            _fail(f"{path}.csv", f"expected a file path, got {node['csv']!r}")
        csv_path = os.path.join(base_dir, node["csv"])
        try:
            data = load_samples_csv(csv_path)
        except (OSError, ValueError, TypeError, UnicodeDecodeError, csv.Error) as exc:
            _fail(f"{path}.csv", str(exc))
    else:
        for key in ("t", "x", "y"):
            if key not in node:
                _fail(f"{path}.{key}", "missing required key (or give csv)")
        data = {k: node[k] for k in ("t", "x", "y", "theta") if k in node}
    t = _vector(data["t"], f"{path}.t", min_length=2)
    n = t.size
    x = _vector(data["x"], f"{path}.x", n)
    y = _vector(data["y"], f"{path}.y", n)
    theta = _vector(data["theta"], f"{path}.theta", n) if "theta" in data else None
    if np.any(np.diff(t) <= 0):
        _fail(f"{path}.t", "sample times must be strictly increasing")
    return Samples(tuple(t), tuple(x), tuple(y), None if theta is None else tuple(theta))


def parse_weights(node, path="weights"):
    node = _mapping(node, path, ("P", "Q"), ("P", "Q"))
    P = _vector(node["P"], f"{path}.P", 3, nonnegative=True)
    Q = _vector(node["Q"], f"{path}.Q", 3, nonnegative=True)
    if not (np.any(P > 0) or np.any(Q > 0)):
        _fail(path, "P and Q are all zero: the cost would be identically zero")
    return P, Q


def parse_feedback(node, path="feedback"):
    node = _mapping(node, path, ("features", "saturation", "observed", "feedforward",
                                 "latency_compensation"))
    kind = _choice(node.get("features", "pose"), f"{path}.features", FEATURE_KINDS)
    saturation = _choice(node.get("saturation", "clip"), f"{path}.saturation", SATURATION_MODES)
    feedforward = None
    if node.get("feedforward") is not None:
        feedforward = _choice(node["feedforward"], f"{path}.feedforward", FEEDFORWARD_MODES)
    try:
        features = Features(kind, node.get("observed", POSE_COMPONENTS))
    except ValueError as exc:  # "observed[1]: reason" -> "feedback.observed[1]: reason"
        where, _, reason = str(exc).partition(": ")
        _fail(f"{path}.{where}", reason)
    compensation = _number(node.get("latency_compensation", 0.0),
                           f"{path}.latency_compensation", nonnegative=True)
    return features, saturation, feedforward, compensation


def parse_synthesis(node, path="synthesis", n_features=3,
                    features: Features | None = None, base_dir: str = ".",
                    control_period: float | None = None) -> SynthesisConfig:
    """
    Validate a ``synthesis`` block (:class:`scenario.SynthesisConfig`).

    Without ``ensemble`` (or with ``ensemble: default``) ``lbfgs`` is synthesised over
    :func:`ensemble.default_ensemble` of the scenario's period (:data:`scenario.DEFAULT`,
    resolved when it runs); ``ensemble: none`` (or null) is the nominal robot.
    """
    node = _mapping(node, path, ("method", "n_starts", "seed", "gain_bound", "max_iterations",
                                 "tolerance", "step", "initial_gain", "init_scale", "R",
                                 "ensemble", "warm_start", "spectral_radius_max"))
    d = SynthesisConfig()
    kw = {"method": _choice(node.get("method", d.method), f"{path}.method", METHODS)}
    if node.get("n_starts") is not None:
        kw["n_starts"] = _number(node["n_starts"], f"{path}.n_starts", integer=True, low=1,
                                 high=4096)
    kw["seed"] = _number(node.get("seed", d.seed), f"{path}.seed", integer=True, low=0,
                         high=2**32 - 1)
    if node.get("gain_bound") is not None:
        kw["gain_bound"] = _number(node["gain_bound"], f"{path}.gain_bound", positive=True)
    if node.get("max_iterations") is not None:
        kw["max_iterations"] = _number(node["max_iterations"], f"{path}.max_iterations",
                                       integer=True, low=1, high=10_000_000)
    if node.get("tolerance") is not None:
        kw["tolerance"] = _number(node["tolerance"], f"{path}.tolerance", nonnegative=True)
    if node.get("step") is not None:
        kw["step"] = _number(node["step"], f"{path}.step", positive=True)
    kw["init_scale"] = _number(node.get("init_scale", d.init_scale), f"{path}.init_scale",
                               positive=True)
    kw["R"] = _number(node.get("R", d.R), f"{path}.R", nonnegative=True)
    if node.get("initial_gain") is not None:
        kw["initial_gain"] = parse_gain_matrix(node["initial_gain"], f"{path}.initial_gain",
                                               n_features)  # the box: Scenario.__post_init__
    block = node.get("ensemble", DEFAULT)
    if block == DEFAULT:  # built for the scenario when it is synthesised
        kw["ensemble"] = DEFAULT
    elif block is not None and block != "none":
        if kw["method"] != "lbfgs":  # before the block is parsed (SynthesisConfig checks too)
            _fail(f"{path}.ensemble", f"needs method lbfgs, got {kw['method']!r}")
        kw["ensemble"] = parse_ensemble(block, f"{path}.ensemble", base_dir)
    value = node.get("spectral_radius_max", DEFAULT)  # none (or null): no margin
    kw["spectral_radius_max"] = (None if value is None or value == "none" else DEFAULT
                                 if value == DEFAULT else
                                 _number(value, f"{path}.spectral_radius_max", positive=True))
    if node.get("warm_start") is not None:
        kw["warm_start"] = _warm_start(node["warm_start"], f"{path}.warm_start", features,
                                       base_dir)
    return SynthesisConfig(**kw)


def _warm_start(value, path, features, base_dir) -> np.ndarray:
    """Return the K of the gains file ``value`` (relative to the scenario), same features."""
    from .gains import GainsFileError, load_gains  # noqa: PLC0415 - gains imports no scenario

    if not isinstance(value, str) or not value:
        _fail(path, f"expected the path of a gains file, got {value!r}")
    try:
        gains = load_gains(os.path.join(base_dir, os.path.expanduser(value)))
    except GainsFileError as exc:
        _fail(path, str(exc))
    if features is not None and gains.features != features:
        _fail(path, f"the file is for features {gains.features.kind} "
                    f"{list(gains.features.observed)}, the scenario uses {features.kind} "
                    f"{list(features.observed)}")
    return np.asarray(gains.K, float)


def _scale_range(value, path):
    lo, hi = _vector(value, path, 2, positive=True)
    if lo > hi:
        _fail(path, f"expected [low, high] with low <= high, got {value!r}")
    return float(lo), float(hi)


def parse_ensemble(node, path="synthesis.ensemble", base_dir=".") -> EnsembleSpec:
    """Validate a ``synthesis.ensemble`` block (:class:`ensemble.EnsembleSpec`)."""
    from .ensemble import MAX_MEMBERS, OBJECTIVES, EnsembleSpec
    node = _mapping(node, path, ("members", "seed", "include_nominal", "initial_poses",
                                 "wheel_radius_scale", "wheel_base_scale", "odometry_noise",
                                 "actuation_latency", "wheel_slip", "motor_time_constant",
                                 "encoder_resolution", "objective", "alpha", "held_out",
                                 "trajectories", "random_trajectories",
                                 "held_out_trajectories", "screen_members"))
    d = EnsembleSpec()
    kw = {"members": _number(node.get("members", d.members), f"{path}.members", integer=True,
                             low=1, high=MAX_MEMBERS),
          "seed": _number(node.get("seed", d.seed), f"{path}.seed", integer=True, low=0,
                          high=2**32 - 1),
          "held_out": _number(node.get("held_out", d.held_out), f"{path}.held_out",
                              integer=True, low=1, high=100_000),
          "random_trajectories": _number(node.get("random_trajectories", 0),
                                         f"{path}.random_trajectories", integer=True, low=0,
                                         high=MAX_MEMBERS),
          "held_out_trajectories": _number(node.get("held_out_trajectories", 0),
                                           f"{path}.held_out_trajectories", integer=True,
                                           low=0, high=10_000),
          "screen_members": _number(node.get("screen_members", d.screen_members),
                                    f"{path}.screen_members", integer=True, low=0,
                                    high=MAX_MEMBERS),
          "objective": _choice(node.get("objective", d.objective), f"{path}.objective",
                               OBJECTIVES)}
    include = node.get("include_nominal", d.include_nominal)
    if not isinstance(include, bool):
        _fail(f"{path}.include_nominal", f"expected true or false, got {include!r}")
    kw["include_nominal"] = include
    alpha = _number(node.get("alpha", d.alpha), f"{path}.alpha", positive=True)
    if alpha > 1.0:
        _fail(f"{path}.alpha", f"must be in (0, 1], got {alpha}")
    kw["alpha"] = alpha
    poses = node.get("initial_poses")
    where = f"{path}.initial_poses"
    if isinstance(poses, list):
        if not poses:
            _fail(where, "an empty list gives no members; give at least one pose or leave it out")
        kw["initial_poses"] = np.array([_vector(q, f"{where}[{i}]", 3)
                                        for i, q in enumerate(poses)])
    elif isinstance(poses, dict):
        box = _mapping(poses, where, ("low", "high", "count"), ("low", "high", "count"))
        low = _vector(box["low"], f"{where}.low", 3)
        high = _vector(box["high"], f"{where}.high", 3)
        if np.any(low > high):
            _fail(where, "low must be <= high in every component")
        kw["initial_pose_box"] = np.array([low, high])
        kw["initial_pose_count"] = _number(box["count"], f"{where}.count", integer=True, low=1,
                                           high=MAX_MEMBERS)
    elif poses is not None:
        _fail(where, f"expected a list of poses or a mapping with low, high, count, got {poses!r}")
    for key in ("wheel_radius_scale", "wheel_base_scale"):
        if node.get(key) is not None:
            kw[key] = _scale_range(node[key], f"{path}.{key}")
    if node.get("odometry_noise") is not None:
        sp, sth = _vector(node["odometry_noise"], f"{path}.odometry_noise", 2, nonnegative=True)
        kw["odometry_noise"] = (float(sp), float(sth))
    if node.get("actuation_latency") is not None:
        lo, hi = _vector(node["actuation_latency"], f"{path}.actuation_latency", 2,
                         nonnegative=True)
        if lo > hi:
            _fail(f"{path}.actuation_latency", f"expected [low, high] with low <= high, got "
                                               f"{node['actuation_latency']!r}")
        kw["actuation_latency"] = (float(lo), float(hi))
    if node.get("wheel_slip") is not None:
        lo, hi = _vector(node["wheel_slip"], f"{path}.wheel_slip", 2, nonnegative=True)
        if not lo <= hi < 1.0:
            _fail(f"{path}.wheel_slip", f"expected [low, high] with 0 <= low <= high < 1, got "
                                        f"{node['wheel_slip']!r}")
        kw["wheel_slip"] = (float(lo), float(hi))
    if node.get("motor_time_constant") is not None:
        lo, hi = _vector(node["motor_time_constant"], f"{path}.motor_time_constant", 2,
                         nonnegative=True)
        if not MIN_TIME_CONSTANT <= lo <= hi:
            _fail(f"{path}.motor_time_constant", f"expected [low, high] [s] with "
                                                 f"{MIN_TIME_CONSTANT} <= low <= high, got "
                                                 f"{node['motor_time_constant']!r}")
        kw["motor_time_constant"] = (float(lo), float(hi))
    if node.get("encoder_resolution") is not None:
        lo, hi = _vector(node["encoder_resolution"], f"{path}.encoder_resolution", 2,
                         integer=True, low=1, high=10**9)
        if lo > hi:
            _fail(f"{path}.encoder_resolution", f"expected [low, high] counts per revolution "
                                                f"with low <= high, got "
                                                f"{node['encoder_resolution']!r}")
        kw["encoder_resolution"] = (int(lo), int(hi))
    if node.get("trajectories") is not None:
        items = node["trajectories"]
        if not isinstance(items, list) or not items:
            _fail(f"{path}.trajectories", f"expected a non-empty list of trajectories, got "
                                          f"{items!r}")
        kw["trajectories"] = tuple(parse_trajectory(t, f"{path}.trajectories[{i}]", base_dir)
                                   for i, t in enumerate(items))
    return EnsembleSpec(**kw)


def parse_gain_matrix(value, path, n_features) -> np.ndarray:
    """
    Parse a 2 x n_features gain.

    A nested list, a flat row-major list, or one number for all entries.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return np.full((2, n_features), _number(value, path))
    if not isinstance(value, (list, tuple)):
        _fail(path, f"expected a 2x{n_features} matrix, got {value!r}")
    if len(value) == 2 and all(isinstance(row, (list, tuple)) for row in value):
        rows = [_vector(row, f"{path}[{i}]", n_features) for i, row in enumerate(value)]
        return np.vstack(rows)
    flat = _vector(value, path, 2 * n_features)
    return flat.reshape(2, n_features)


_TOP_KEYS = ("robot", "trajectory", "initial_pose", "duration", "control_period", "weights",
             "feedback", "synthesis", "name", "description")


def parse_scenario(doc, source: str | None = None) -> Scenario:
    """Validate a parsed YAML document and build the :class:`Scenario`."""
    doc = _mapping(doc, "", _TOP_KEYS,
                   ("trajectory", "initial_pose", "duration", "control_period", "weights"))
    base_dir = os.path.dirname(os.path.abspath(source)) if source else "."
    robot = parse_robot(doc.get("robot", {}))
    trajectory = parse_trajectory(doc["trajectory"], base_dir=base_dir)
    q0 = _vector(doc["initial_pose"], "initial_pose", 3)
    duration = _number(doc["duration"], "duration", positive=True)
    h = _number(doc["control_period"], "control_period", positive=True)
    check_horizon(duration, h)  # before anything else is read (Scenario checks it again)
    P, Q = parse_weights(doc["weights"])
    features, saturation, feedforward, compensation = parse_feedback(doc.get("feedback", {}))
    synthesis = parse_synthesis(doc.get("synthesis", {}), n_features=features.dim,
                                features=features, base_dir=base_dir, control_period=h)
    return Scenario(robot=robot, trajectory=trajectory, initial_pose=q0, duration=duration,
                    control_period=h, P=P, Q=Q, features=features, saturation=saturation,
                    synthesis=synthesis, source=source, document=doc, feedforward=feedforward,
                    latency_compensation=compensation)


def load_scenario(path: str) -> Scenario:
    """Read and validate a scenario YAML file; raises :class:`ScenarioError` on any problem."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    return loads_scenario(text, source=path)


def loads_scenario(text: str, source: str | None = None) -> Scenario:
    """Validate a scenario given as YAML text."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{source or 'scenario'}: invalid YAML: "
                            f"{yaml_error_summary(exc)}") from None
    # not covered: exotic YAML
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:  # pragma: no cover
        raise ScenarioError(f"{source or 'scenario'}: invalid YAML: {exc}") from None
    try:
        return parse_scenario(doc, source=source)
    except ScenarioError as exc:
        if source:
            raise ScenarioError(f"{source}: {exc}") from None
        raise
