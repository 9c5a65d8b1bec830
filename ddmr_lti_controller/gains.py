"""
The gains file: K and everything needed to apply it, as a ROS 2 parameters file.

The file is a standard ``--params-file`` document for the controller, under the
wildcard key ``/**``, so that it applies to the node that is given it, whatever its
name (``-r __node:=...``) and namespace::

    /**:
      ros__parameters:
        gain_matrix: [k11, k12, k13, k21, k22, k23]   # K row-major, 2 x dim
        features: "pose"                              # or "pose_affine"
        observed: ["x", "y", "theta"]                 # partial observation: a subset
        saturation: "clip"
        wheel_radius: 0.0205                          # [m]
        wheel_base: 0.052                             # [m]
        max_wheel_speed: 7.0                          # [rad/s]
        control_period: 0.4                           # [s]

Every string value is double-quoted: rcl's own parser (behind ``--ros-args
--params-file``) reads YAML 1.1 scalars, in which an unquoted ``y`` is a boolean,
so ``observed: [x, y, theta]`` would be refused. Quoted, rcl and PyYAML read the
same values.

It is written atomically (temporary file in the same folder, fsync, then
``os.replace``), so a reader sees either the old file or the new one, never a
partial one, even if the writer is killed mid-write. The file gets the mode
that the umask gives a new file (``0o666 & ~umask``), as ``open()`` would. The
writer holds an exclusive ``flock`` on its temporary file; a writer killed before the
rename leaves it behind unlocked, and :func:`remove_stale_temp_files` (run before every
write and when the ``gain_synthesis`` node starts) removes exactly those.
"""
from __future__ import annotations

import fcntl
import math
import os
import re
import secrets
import stat
import time
from dataclasses import dataclass

import numpy as np
import yaml

from .features import POSE_COMPONENTS, Features
from .feedforward import FEEDFORWARD_MODES
from .model import ROBOT_RANGES, SATURATION_MODES, RobotParams, robot_problems
from .validation import number_problem, yaml_error_summary

#: Node name the gains file is written for (the controller's default name).
NODE_NAME = "lti_controller"


class GainsFileError(ValueError):
    """The gains file is unreadable or invalid; the message says why."""


@dataclass(frozen=True)
class Gains:
    """
    A validated gain ``K`` (2 x features.dim) with everything needed to apply it.

    ``feedforward`` is the feed-forward mode K was synthesised with
    (:data:`feedforward.FEEDFORWARD_MODES`); a file without the key means the default of
    its features (``none`` for the paper's maps on the absolute pose).
    ``latency_compensation`` [s] is the prediction K was synthesised with
    (:class:`rollout.Problem`); a file without the key means 0 (none).
    """

    K: np.ndarray
    features: Features
    saturation: str
    robot: RobotParams
    control_period: float
    feedforward: str = "none"
    latency_compensation: float = 0.0

    @classmethod
    def for_scenario(cls, scenario, K) -> "Gains":
        """Return the gain ``K`` with the scenario's features, saturation, robot and period."""
        return cls(np.asarray(K, float), scenario.features, scenario.saturation, scenario.robot,
                   scenario.control_period, scenario.feedforward_mode,
                   float(scenario.latency_compensation))

    def apply_to(self, scenario):
        """
        Return the scenario as a controller runs it with these gains.

        The file's features, saturation and robot replace the scenario's (the initial pose,
        trajectory, horizon and weights stay).
        """
        synthesis = ({} if self.features == scenario.features
                     else {"initial_gain": None})  # a K0 of the scenario's own map
        return scenario.with_changes(features=self.features, saturation=self.saturation,
                                     robot=self.robot, feedforward=self.feedforward,
                                     latency_compensation=self.latency_compensation,
                                     synthesis=synthesis)

    def mismatches(self, features: Features, robot: RobotParams, control_period: float,
                   feedforward: str | None = None,
                   latency_compensation: float | None = None) -> list:
        """
        List what differs from a running controller's read-only settings.

        A controller can swap in a new K (and saturation, speed limit) at runtime only
        for the features, feed-forward, wheel geometry, control period and latency
        compensation it runs with (``feedforward``, ``latency_compensation`` None: not
        compared).

        Returns
        -------
        list of str
            One phrase per difference (empty: compatible).

        """
        out = []
        if self.features != features:
            out.append(f"features {self.features.kind} {list(self.features.observed)} "
                       f"(running: {features.kind} {list(features.observed)})")
        if feedforward is not None and self.feedforward != feedforward:
            out.append(f"feedforward {self.feedforward} (running: {feedforward})")
        for name, mine, theirs in (("wheel_radius", robot.wheel_radius, self.robot.wheel_radius),
                                   ("wheel_base", robot.wheel_base, self.robot.wheel_base),
                                   ("control_period", control_period, self.control_period),
                                   ("latency_compensation", latency_compensation,
                                    self.latency_compensation)):
            if mine is None:
                continue
            if not math.isclose(mine, theirs, rel_tol=1e-12, abs_tol=0.0):
                out.append(f"{name} {theirs} (running: {mine})")
        return out

    def parameters(self) -> dict:
        """Return the ``ros__parameters`` mapping (plain Python types)."""
        return {"gain_matrix": [float(v) for v in np.ravel(self.K)],
                "features": self.features.kind,
                "observed": list(self.features.observed),
                "feedforward": self.feedforward,
                "saturation": self.saturation,
                "wheel_radius": float(self.robot.wheel_radius),
                "wheel_base": float(self.robot.wheel_base),
                "max_wheel_speed": float(self.robot.max_wheel_speed),
                "control_period": float(self.control_period),
                "latency_compensation": float(self.latency_compensation)}


def validate_gain_vector(values, features: Features) -> np.ndarray:
    """
    Check a row-major gain vector against the features; return K (2, dim).

    Raises
    ------
    ValueError
        With a reason naming the expected length or the non-finite entry.

    """
    try:
        flat = np.asarray(list(values), dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"gain_matrix must be a list of numbers, got {values!r}") from None
    expected = 2 * features.dim
    if flat.ndim != 1 or flat.size != expected:
        raise ValueError(f"gain_matrix has {flat.size} values; features '{features.kind}' "
                         f"observing {list(features.observed)} need {expected} "
                         f"(K is 2x{features.dim}, row-major)")
    bad = np.flatnonzero(~np.isfinite(flat))
    if bad.size:
        raise ValueError(f"gain_matrix[{bad[0]}] is {flat[bad[0]]}: every entry must be finite")
    return flat.reshape(2, features.dim)


def gains_from_parameters(params: dict, where: str = "gains") -> Gains:
    """Build :class:`Gains` from a ``ros__parameters`` mapping, validating every key."""
    if not isinstance(params, dict):
        raise GainsFileError(f"{where}: ros__parameters must be a mapping")
    required = ("gain_matrix", "features")
    missing = [k for k in required if k not in params]
    if missing:
        raise GainsFileError(f"{where}: missing key(s) {missing}")
    try:
        features = Features(params["features"], params.get("observed", POSE_COMPONENTS))
    except (ValueError, TypeError) as exc:
        raise GainsFileError(f"{where}: {exc}") from None
    feedforward = params.get("feedforward", features.default_feedforward)
    if feedforward not in FEEDFORWARD_MODES:
        raise GainsFileError(f"{where}: feedforward must be one of {FEEDFORWARD_MODES}, "
                             f"got {feedforward!r}")
    saturation = params.get("saturation", "clip")
    if saturation not in SATURATION_MODES:
        raise GainsFileError(f"{where}: saturation must be one of {SATURATION_MODES}, "
                             f"got {saturation!r}")
    numbers = {}
    defaults = RobotParams()
    for key, default in (("wheel_radius", defaults.wheel_radius),
                         ("wheel_base", defaults.wheel_base),
                         ("max_wheel_speed", defaults.max_wheel_speed), ("control_period", 0.4)):
        value = params.get(key, default)
        problem = (robot_problems({key: value}).get(key) if key in ROBOT_RANGES
                   else number_problem(value, positive=True))
        if problem is not None:
            raise GainsFileError(f"{where}: {key} {problem}")
        numbers[key] = float(value)
    try:
        K = validate_gain_vector(params["gain_matrix"]
                                 if isinstance(params["gain_matrix"], (list, tuple))
                                 else [params["gain_matrix"]], features)
    except ValueError as exc:
        raise GainsFileError(f"{where}: {exc}") from None
    compensation = params.get("latency_compensation", 0.0)
    problem = number_problem(compensation, nonnegative=True)
    if problem is None and compensation > numbers["control_period"]:
        problem = f"must be at most control_period ({numbers['control_period']} s)"
    if problem is not None:
        raise GainsFileError(f"{where}: latency_compensation {problem}")
    robot = RobotParams(numbers["wheel_radius"], numbers["wheel_base"], numbers["max_wheel_speed"])
    return Gains(K, features, saturation, robot, numbers["control_period"], feedforward,
                 float(compensation))


#: The key a gains file is written under: every node, every namespace (the file is given to
#: the one controller that runs it).
GAINS_KEY = "/**"


def node_key(node_name: str = NODE_NAME) -> str:
    """Return the key ``/**/<node_name>`` of a section written for one node by name."""
    return f"/**/{node_name.rstrip('/').rsplit('/', 1)[-1]}"


def _parameters_section(doc: dict, node_name: str = NODE_NAME):
    """
    Return the ``ros__parameters`` mapping of the controller in a parameters document, or None.

    Keys tried, in this order: ``/**/<name>``, ``<name>``, ``/<name>``, ``/**``, any key
    whose last segment is ``<name>``; failing all, the document's only node section
    (a gains file written for a controller of another name).
    """
    name = node_name.rstrip("/").rsplit("/", 1)[-1]
    sections = {k: v["ros__parameters"] for k, v in doc.items()
                if isinstance(k, str) and isinstance(v, dict) and "ros__parameters" in v}
    for key in (node_key(name), name, f"/{name}", "/**"):
        if key in sections:
            return sections[key]
    for key, params in sections.items():
        if key.rstrip("/").rsplit("/", 1)[-1] == name:
            return params
    return next(iter(sections.values())) if len(sections) == 1 else None


def load_gains(path: str, node_name: str = NODE_NAME) -> Gains:
    """
    Read and validate a gains file; raises :class:`GainsFileError` with the reason.

    ``node_name`` picks the section when the file holds several (see :func:`_parameters_section`).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except OSError as exc:
        raise GainsFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise GainsFileError(f"{path}: malformed YAML: {yaml_error_summary(exc)}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise GainsFileError(f"{path}: malformed YAML: {type(exc).__name__}") from None
    if not isinstance(doc, dict):
        raise GainsFileError(f"{path}: expected a mapping with a '{node_key()}' entry, got "
                             f"{type(doc).__name__}")
    params = _parameters_section(doc, node_name)
    if params is None:
        raise GainsFileError(f"{path}: no '{GAINS_KEY}:' or '{node_key(node_name)}:' "
                             "ros__parameters section")
    return gains_from_parameters(params, where=path)


#: Most header lines :func:`gains_header` returns, and most characters of each.
MAX_HEADER_LINES, MAX_HEADER_LINE = 64, 400


def gains_header(path: str) -> str:
    """
    Return the comment lines that open a gains file (what made K and what K gives).

    At most :data:`MAX_HEADER_LINES` lines of at most :data:`MAX_HEADER_LINE` characters,
    ``#`` and one space removed; "" when the file cannot be read or has none.
    """
    lines = []
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            while len(lines) < MAX_HEADER_LINES:
                raw = fh.readline(4 * MAX_HEADER_LINE)  # a line without an end: cut, not read
                if not raw.startswith("#"):
                    break
                lines.append(raw[1:].rstrip("\n")[:MAX_HEADER_LINE].removeprefix(" "))
                if not raw.endswith("\n"):
                    break
    except OSError:
        return ""
    return "\n".join(lines)


def load_compatible_gains(path: str, node_name: str, features: Features, robot: RobotParams,
                          control_period: float, feedforward: str | None = None,
                          latency_compensation: float | None = None) -> Gains:
    """
    Load a gains file that a running controller can swap in (see :meth:`Gains.mismatches`).

    Raises
    ------
    GainsFileError
        When the file is unreadable or invalid, or made for other features, wheels or period.

    """
    gains = load_gains(path, node_name)
    mismatches = gains.mismatches(features, robot, control_period, feedforward,
                                  latency_compensation)
    if mismatches:
        raise GainsFileError(f"{path}: not applicable without a restart (read-only parameters "
                             f"differ): {'; '.join(mismatches)}")
    return gains


def atomic_write_text(path: str, text: str) -> None:
    """
    Write ``text`` to ``path`` atomically: temp file in the same folder, fsync, ``os.replace``.

    The folder is fsynced too, so the rename itself survives a crash.
    """
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = _create_temp(folder, os.path.basename(path))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # released when this process closes it or dies
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:
        dir_fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


#: A temporary file younger than this [s] is never removed (its writer may not hold its lock
#: yet: the lock is taken right after the file is created).
STALE_TEMP_MIN_AGE = 1.0


def _temp_pattern(name: str):
    """Return the name pattern of :func:`_create_temp`'s files for the file ``name``."""
    return re.compile(rf"\.{re.escape(name)}\.[0-9a-f]{{12}}\.tmp")


def remove_stale_temp_files(path: str) -> list:
    """
    Remove the temporary files that killed writers of ``path`` left; return their paths.

    Only regular files named as :func:`_create_temp` names them for ``path``, older than
    :data:`STALE_TEMP_MIN_AGE` and whose writer no longer holds their ``flock`` (it died
    before the rename); a symbolic link or a file of a live writer is never touched.
    """
    folder = os.path.dirname(os.path.abspath(path))
    pattern = _temp_pattern(os.path.basename(path))
    try:
        names = sorted(n for n in os.listdir(folder) if pattern.fullmatch(n))
    except OSError:
        return []
    removed = []
    for name in names:
        tmp = os.path.join(folder, name)
        try:
            fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:  # gone, a link (ELOOP) or unreadable: not ours to remove
            continue
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode) or time.time() - info.st_mtime < STALE_TEMP_MIN_AGE:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # a live writer holds it
                continue
            same = os.lstat(tmp)
            if (same.st_dev, same.st_ino) == (info.st_dev, info.st_ino):
                os.unlink(tmp)
                removed.append(tmp)
        except OSError:
            continue
        finally:
            os.close(fd)
    return removed


def _create_temp(folder: str, name: str, attempts: int = 100):
    """
    Create ``folder/.<name>.<random>.tmp`` exclusively; return ``(fd, path)``.

    Mode ``0o666`` is reduced by the process umask, so the file ends up with the
    permissions any new file would get (``tempfile.mkstemp`` would force ``0o600``).
    """
    for _ in range(attempts):
        tmp = os.path.join(folder, f".{name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name for {name} in {folder}")


class _Quoted(str):
    """A string value emitted double-quoted (see :func:`dump_parameters`)."""


def _quote_values(node):
    if isinstance(node, dict):
        return {k: _quote_values(v) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [_quote_values(v) for v in node]
    if isinstance(node, str):
        return _Quoted(node)
    return node


class _ParamsDumper(yaml.SafeDumper):
    """
    SafeDumper that double-quotes :class:`_Quoted` values (keys stay plain).

    A sequence of scalars is written in flow style (``[a, b]``), as the shipped files
    are, even when its items are quoted.
    """

    def represent_sequence(self, tag, sequence, flow_style=None):
        node = super().represent_sequence(tag, sequence, flow_style)
        node.flow_style = all(isinstance(item, yaml.ScalarNode) for item in node.value)
        return node


_ParamsDumper.add_representer(
    _Quoted, lambda dumper, value: dumper.represent_scalar("tag:yaml.org,2002:str", str(value),
                                                           style='"'))


def dump_parameters(doc: dict, header: str = "") -> str:
    """
    YAML text of a ROS 2 parameters document that rcl and PyYAML read alike.

    Every string *value* is double-quoted, so that rcl's YAML 1.1 scalar rules
    (``y``, ``on``, ``no`` ... are booleans there) cannot change its type; sequences
    are written in flow style. ``header`` lines become comments.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    body = yaml.dump(_quote_values(doc), Dumper=_ParamsDumper, default_flow_style=None,
                     sort_keys=False, width=100)
    return "\n".join(lines + [body])


def dump_gains(gains: Gains, header: str = "") -> str:
    """
    Return the YAML text of a gains file (key :data:`GAINS_KEY`).

    The ``header`` lines become comments.
    """
    return dump_parameters({GAINS_KEY: {"ros__parameters": gains.parameters()}}, header)


def write_gains(path: str, gains: Gains, header: str = "") -> None:
    """
    Validate and write a gains file atomically (stale temporary files removed first).

    Non-finite K is refused before anything is written.
    """
    validate_gain_vector(np.ravel(gains.K), gains.features)
    text = dump_gains(gains, header)
    # the text must load back to the same K: never write what the controller would refuse
    check = gains_from_parameters(yaml.safe_load(text)[GAINS_KEY]["ros__parameters"],
                                  where=path)
    if not np.array_equal(check.K, gains.K):
        raise GainsFileError(f"{path}: gains did not survive the YAML round trip")
    remove_stale_temp_files(path)
    atomic_write_text(path, text)
