"""
The controller without ROS: odometry numbers in, one saturated wheel command out.

:class:`ControllerCore` is what the ``lti_controller`` node runs for every odometry
message; the node only converts messages to the numbers taken here. It holds the
state a law needs between messages and applies the measurement guards:

Measurement guards (:meth:`ControllerCore.measure`)
    * a NaN/Inf anywhere in the 13 numbers of an odometry message (position,
      orientation quaternion, linear and angular twist) rejects it;
    * a zero-norm quaternion rejects it; a non-unit one is normalised (scaled by its
      largest component first, so that huge components do not overflow);
    * a position jump of more than ``max_pose_jump`` [m] from the last accepted
      position rejects it (:meth:`ControllerCore.clear_jump_reference` forgets that
      position, after an odometry timeout);
    * a position that moved faster than the robot can: with a speed limit
      ``v_lim`` [m/s] (the node's ``speed_margin * wheel_radius * max_wheel_speed``)
      and a noise allowance ``delta`` [m] (``max_position_noise``), a message at stamp
      ``t`` is accepted only if ``|p - p_j| <= v_lim max(t - t_j, 0) + delta`` both for
      the last accepted message ``j`` and for an anchor, the first accepted message of
      the current span of :data:`SPEED_ANCHOR_SPAN` seconds. Forged odometry can then
      move the believed pose by at most ``v_lim + delta / SPEED_ANCHOR_SPAN`` [m/s];
    * a stamp more than ``stamp_lead`` [s] ahead of the node's clock rejects it (one
      message stamped years ahead would otherwise become "now" for the reference); a
      stamp within the lead counts as the clock's "now" for the speed guard and the time
      base, so that a message stamped just ahead cannot make the real ones that follow
      look older than it;
    * the yaw is unwrapped against the previous heading, so the features see a
      continuous heading; the first accepted yaw is used as it is, in (-pi, pi].

Control laws (:meth:`ControllerCore.law`)
    ``lti``: ``u = sat(u_ff + K phi(q, r))``, the paper's (6) with the features of
    :mod:`ddmr_lti_controller.features` and the feed-forward of
    :mod:`ddmr_lti_controller.feedforward`; ``kanayama``: Kanayama's law, which is that
    same law with the gain :func:`kanayama.kanayama_gain_matrix` of the features
    ``tracking_error_kanayama`` and the ``twist`` feed-forward. Each step is a function of
    :mod:`ddmr_lti_controller.step_model`, the one the synthesis compiles. The reference
    ``r`` comes from a
    :class:`~ddmr_lti_controller.reference.Reference` at the odometry's stamp; before it
    starts the command is zero (the robot holds still). Whatever the input, the command
    is finite and within ``+-max_wheel_speed``: a non-finite result becomes a zero
    command with the reason.

Latency compensation (``latency_compensation = tau_c`` [s])
    The command computed from the odometry at ``t_k`` acts only from ``t_k + tau``. With
    ``tau_c > 0`` the law is evaluated at the pose predicted ``tau_c`` ahead by the exact
    arc of the command in force (the last one this core issued, zero before the first;
    :func:`step_model.predict_pose`), against the reference row ``tau_c`` ahead
    (:func:`step_model.row_ahead`): the loop :class:`rollout.Problem` models with the
    same ``latency_compensation``, so a K synthesised for it is optimal for it. The core
    knows only what it issued: a stop by the robot's own command timeout, or a reset of a
    simulator, is not seen until the next command.

Odometry prediction (``predict_odometry``; :meth:`ControllerCore.law` with ``now_ns``)
    A real driver's odometry is measured at its stamp ``t_s`` and used at ``t_now``: it
    arrives late, with jitter, and a timer law uses the latest one whenever it fires. The
    law is then evaluated at the pose at ``t_now``, predicted from the odometry by the
    exact arcs of the commands this core issued, each acting from its issue time plus
    ``tau_c`` (:attr:`issued`; the one acting at ``t_s`` first), against the reference at
    ``t_now``; with ``tau_c > 0`` it predicts on to ``t_now + tau_c`` the same way (the
    commands acting then), against the reference row ``tau_c`` after ``t_now``. A clock
    that went back (a simulator reset) empties the history.
    This is the latency model of :class:`rollout.Plant` seen from the other side: the
    part of the delay the controller can measure it removes, the rest
    (``actuation_latency``) K is synthesised for. An odometry older than
    ``max_prediction`` [s] (or stamped after ``t_now``) is used as it is, unpredicted: a
    simulator's own clock (lockstep), or a driver whose clock is far from ours.
"""
from __future__ import annotations

import dataclasses
import collections
from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import model
from . import step_model as sm
from .constants import NS_PER_S
from .features import Features
from .feedforward import FEEDFORWARD_MODES, row_feedforward
from .gains import validate_gain_vector
from .kanayama import KANAYAMA_FEATURES, kanayama_gain_matrix
from .odometry import _distance, planar_pose
from .reference import Reference, ReferenceError

CONTROL_LAWS = ("lti", "kanayama")
_NO_ROW = np.zeros(5)  # the row a map on the absolute pose is given (it reads none of it)
#: Default ``[k_x 1/s, k_y 1/m^2, k_theta 1/m]`` of the Kanayama law: the textbook gains
#: (damping 0.7, natural frequency 1 rad/s) at the paper line's speed v_r = 0.0471 m/s.
DEFAULT_KANAYAMA_GAINS = (1.4, 450.0, 29.7)
#: Span [s] of the speed guard's anchor (module docstring).
SPEED_ANCHOR_SPAN = 1.0
#: Commands kept for the odometry prediction (each with its issue time).
ISSUED_KEPT = 64


@dataclass
class Command:
    """
    One controller decision.

    Attributes
    ----------
    u : ndarray (2,)
        Saturated wheel speeds ``[u_R, u_L]`` [rad/s] to publish (zero when rejected).
    v, omega : float
        Body twist of ``u`` [m/s], [rad/s].
    pose : ndarray (3,) or None
        Pose ``[x m, y m, theta rad]`` (continuous heading) the command was computed
        from; None when the odometry was rejected.
    t : float or None
        Reference time [s] of that odometry (stamp minus the first accepted stamp).
    reason : str or None
        Why a zero command replaced the law's output; None for a normal command.
    waiting : bool
        True for the zero of a law that waits for its reference to start (no reference
        yet, or before its first stamp): normal operation, not a fault.

    """

    u: np.ndarray
    v: float
    omega: float
    pose: Optional[np.ndarray] = None
    t: Optional[float] = None
    reason: Optional[str] = None
    waiting: bool = False

    @property
    def valid(self) -> bool:
        """Return True for a command of the law, False for a zero that replaced it."""
        return self.reason is None


class SettingError(ValueError):
    """A setting of the controller is missing or invalid; ``name`` says which."""

    def __init__(self, name: str, message: str):
        super().__init__(message)
        self.name = name


class ControllerCore:
    """
    Odometry numbers -> wheel-speed command, with the guards of the module docstring.

    Parameters
    ----------
    K : array_like (2, features.dim)
        Gain of the ``lti`` law (unused by ``kanayama``).
    features : Features
    robot : RobotParams
    saturation : {'clip', 'scale'}
    max_pose_jump : float
        Largest accepted position change [m] between consecutive accepted messages.
    reference : Reference or None
        What the laws that need a reference track (:mod:`ddmr_lti_controller.reference`);
        replaced at runtime by :meth:`set_reference`.
    mode : {'lti', 'kanayama'}
    kanayama_gains : sequence of 3 floats
        ``(k_x [1/s], k_y [1/m^2], k_theta [1/m])``.
    feedforward : {'none', 'twist', 'arc'}
        Feed-forward of the ``lti`` law.
    control_period : float
        ``h`` [s], the period the feed-forward covers (the period K was made for).
    speed_limit : float or None
        ``v_lim`` [m/s] of the speed guard (module docstring); None: no speed guard.
    position_noise : float
        ``delta`` [m], the odometry position noise the speed guard allows.
    stamp_lead : float or None
        Largest lead [s] of an odometry stamp over the clock passed to :meth:`measure`;
        None: stamps are not compared with a clock.
    latency_compensation : float
        ``tau_c`` [s] in ``[0, control_period]`` (module docstring); 0: none.
    max_prediction : float
        Oldest odometry [s] the prediction to ``now`` applies to (module docstring); 0: the
        law always runs on the odometry as it is.
    max_tracking_error : float
        Divergence guard [m]: when the position is farther than this from the reference
        ``|(x, y) - (x_d, y_d)|``, the law stops the robot (zero, :attr:`stopped` says why)
        until :meth:`set_reference` gives a new reference. 0: off.

    """

    #: Settings that may change while the controller runs (:meth:`update`).
    RUNTIME = ("gain_matrix", "saturation", "max_wheel_speed", "max_pose_jump", "kanayama_gains")

    def __init__(self, K, features: Features, robot: model.RobotParams, saturation: str = "clip",
                 max_pose_jump: float = 0.5, reference: Optional[Reference] = None,
                 mode: str = "lti", kanayama_gains=DEFAULT_KANAYAMA_GAINS,
                 feedforward: str = "none", control_period: float = 0.4,
                 speed_limit: Optional[float] = None, position_noise: float = 0.05,
                 stamp_lead: Optional[float] = None, latency_compensation: float = 0.0,
                 max_prediction: float = 0.0, max_tracking_error: float = 0.0):
        if mode not in CONTROL_LAWS:
            raise ValueError(f"mode must be one of {', '.join(CONTROL_LAWS)}, got {mode!r}")
        if feedforward not in FEEDFORWARD_MODES:
            raise ValueError(f"feedforward must be one of {', '.join(FEEDFORWARD_MODES)}, got "
                             f"{feedforward!r}")
        self.feedforward = feedforward
        self.control_period = float(control_period)
        self.latency_compensation = float(latency_compensation)  # [s]
        if not 0.0 <= self.latency_compensation <= self.control_period:
            raise ValueError(f"latency_compensation must be in [0, control_period = "
                             f"{self.control_period}] s, got {latency_compensation}")
        self.in_force = np.zeros(2)  # the last command issued [rad/s] (compensation)
        #: ``(issued at [ns], u [rad/s])`` of the latest commands issued with a time
        self.issued: collections.deque = collections.deque(maxlen=ISSUED_KEPT)
        self._before_issued = np.zeros(2)  # in force before the oldest kept (0: at rest)
        self.max_prediction_ns = round(max(0.0, float(max_prediction)) * NS_PER_S)
        self._latency_ns = round(self.latency_compensation * NS_PER_S)  # issue -> acting
        self.predicted = 0     # laws run on a pose predicted to now
        self.unpredicted = 0   # laws given a time whose odometry was too old (or ahead)
        self.features = features
        self.robot = robot
        self.saturation = saturation
        self.max_pose_jump = float(max_pose_jump)
        self.reference = reference
        self.mode = mode
        self.kanayama_gains = tuple(float(k) for k in kanayama_gains)
        self.K = validate_gain_vector(np.ravel(K), features)
        self._kanayama_K = kanayama_gain_matrix(self.kanayama_gains, robot)
        self.heading: Optional[float] = None             # continuous heading [rad]
        self.last_position: Optional[np.ndarray] = None  # last accepted [x, y] [m]
        self.first_stamp_ns: Optional[int] = None
        self.last_stamp_ns: Optional[int] = None  # of the latest accepted odometry [ns]
        self.speed_limit = None if speed_limit is None else float(speed_limit)  # [m/s]
        self.position_noise = float(position_noise)  # [m]
        self.stamp_lead_ns = None if stamp_lead is None else round(float(stamp_lead) * NS_PER_S)
        self._anchor: Optional[tuple] = None  # (stamp_ns, [x, y]) of the speed guard
        #: [m] a robot farther than this from its reference is stopped (0: never)
        self.max_tracking_error = float(max_tracking_error)
        #: why the divergence guard stopped the robot (None: it did not); a new reference
        #: clears it
        self.stopped: Optional[str] = None
        self._stopped_on: Optional[Reference] = None  # the reference it was stopped on

    def describe(self) -> str:
        """One line: K, the features, the saturation and the wheel limit."""
        return (f"{self.K.tolist()}, features {self.features.kind} "
                f"{list(self.features.observed)}, saturation {self.saturation}, "
                f"u_max={self.robot.max_wheel_speed} rad/s")

    @property
    def needs_reference(self) -> bool:
        """Tell whether the law in force uses a reference (and holds still without one)."""
        return (self.mode == "kanayama" or self.features.uses_reference
                or self.feedforward != "none")

    @classmethod
    def from_gains(cls, gains, reference: Optional[Reference] = None,
                   **options) -> "ControllerCore":
        """
        Build the ``lti`` law of a :class:`gains.Gains` on ``reference``.

        K, features, robot, saturation, feed-forward and period are the gains'; ``options``
        are the other keywords of the constructor (the guards).
        """
        return cls(gains.K, gains.features, gains.robot, gains.saturation,
                   reference=reference, feedforward=gains.feedforward,
                   control_period=gains.control_period,
                   latency_compensation=gains.latency_compensation, **options)

    @classmethod
    def from_settings(cls, settings: dict, features: Features, reference=None,
                      reference_topic: bool = False) -> "ControllerCore":
        """
        Build the core from the node's parameters (names as in ``params.CONTROLLER``).

        ``settings["gain_matrix"]`` None means: not given. The ``lti`` law refuses to run
        without a gain (it never drives with K = 0); a law that needs a reference refuses
        to run without a source of one (``scenario_file``, or the ``~/reference`` topic
        when ``reference_topic``).

        Raises
        ------
        SettingError
            Naming the setting (``gain_matrix``, ``controller_mode``, ``features``,
            ``feedforward``).

        """
        mode = str(settings["controller_mode"])
        feedforward = str(settings.get("feedforward", "none"))
        if reference is None and not reference_topic:
            for name, needs in (("controller_mode", mode == "kanayama"),
                                ("features", features.uses_reference),
                                ("feedforward", feedforward != "none")):
                if needs:
                    raise SettingError(name, f"{name} {settings.get(name, features.kind)} needs a "
                                             "reference: set scenario_file or "
                                             "reference_topic: true")
        K = settings["gain_matrix"]
        if K is None:
            if mode == "lti":
                raise SettingError(
                    "gain_matrix", "no gains: set gains_file (a gains file written by "
                    "ddmr-synthesize or the gain_synthesis service) or gain_matrix (K row-major, "
                    f"2 x {features.dim} values for features {features.kind} "
                    f"{list(features.observed)}); the controller does not drive with K = 0")
            K = np.zeros(2 * features.dim)  # kanayama: K is not used
        robot = model.RobotParams(settings["wheel_radius"], settings["wheel_base"],
                                  settings["max_wheel_speed"])
        margin = float(settings.get("speed_margin", 0.0))
        speed_limit = margin * robot.wheel_radius * robot.max_wheel_speed if margin > 0 else None
        lead = settings.get("max_stamp_lead")
        compensation = float(settings.get("latency_compensation", 0.0))
        if compensation > float(settings["control_period"]):
            raise SettingError("latency_compensation", f"latency_compensation {compensation} s "
                               f"exceeds control_period {settings['control_period']} s: a "
                               "command acts before the next one")
        return cls(K, features, robot, settings["saturation"], settings["max_pose_jump"],
                   reference=reference, mode=mode, kanayama_gains=settings["kanayama_gains"],
                   feedforward=feedforward, control_period=settings["control_period"],
                   speed_limit=speed_limit,
                   position_noise=float(settings.get("max_position_noise", 0.05)),
                   stamp_lead=None if lead is None else float(lead)
                   + float(settings["control_period"]), latency_compensation=compensation,
                   max_prediction=(float(settings.get("odom_timeout", 0.0))
                                   if settings.get("predict_odometry", False) else 0.0),
                   max_tracking_error=float(settings.get("max_tracking_error", 0.0)))

    # -------------------------------------------------------------- state changes

    def update(self, **changes) -> None:
        """
        Apply runtime changes by name (:attr:`RUNTIME`); the values must be valid.

        ``gain_matrix`` is validated against the features (raises ValueError).
        """
        unknown = set(changes) - set(self.RUNTIME)
        if unknown:
            raise KeyError(f"not a runtime setting of the controller: {sorted(unknown)}")
        if "gain_matrix" in changes:
            self.K = validate_gain_vector(np.ravel(changes["gain_matrix"]), self.features)
        if "saturation" in changes:
            self.saturation = str(changes["saturation"])
        if "max_wheel_speed" in changes:
            self.robot = dataclasses.replace(self.robot,
                                             max_wheel_speed=float(changes["max_wheel_speed"]))
        if "max_pose_jump" in changes:
            self.max_pose_jump = float(changes["max_pose_jump"])
        if "kanayama_gains" in changes:
            self.kanayama_gains = tuple(float(k) for k in changes["kanayama_gains"])
            self._kanayama_K = kanayama_gain_matrix(self.kanayama_gains, self.robot)

    def law_in_force(self) -> tuple:
        """
        Return ``(K (2, m), features, feed-forward)`` of the law the next command runs.

        ``lti``: the gain, features and feed-forward set; ``kanayama``: Kanayama's gain of
        ``tracking_error_kanayama`` with the ``twist`` feed-forward.
        """
        if self.mode == "kanayama":
            return self._kanayama_K, KANAYAMA_FEATURES, "twist"
        return self.K.reshape(2, self.features.dim), self.features, self.feedforward

    def set_reference(self, reference: Optional[Reference]) -> None:
        """
        Track ``reference`` from the next command on (it replaces the previous one at once).

        A robot the divergence guard stopped (:attr:`stopped`) drives again on another
        reference; the same one delivered again (a latched Path re-sent when its
        subscription matches anew) keeps it stopped.
        """
        if self.stopped is not None and (reference is None
                                         or not reference.same_as(self._stopped_on)):
            self.stopped = None
        self.reference = reference

    def take_timed_reference(self, reference, clock_now_ns: int) -> None:
        """
        Track a timed reference at once, unless it has already ended.

        "Now" is taken in the time base the law looks the reference up in: the stamp of
        the latest accepted odometry, or ``clock_now_ns`` (the node's clock) before the
        first one.

        Raises
        ------
        ReferenceError
            If the reference's last stamp is before now; the reference in force stays.

        """
        now_ns, now_of = self.last_stamp_ns, "the latest odometry"
        if now_ns is None:
            now_ns, now_of = int(clock_now_ns), "the node's clock"
        if reference.ends_before(now_ns):
            raise ReferenceError(f"it ends at {reference.end_ns / NS_PER_S:.3f} s, before now "
                                 f"({now_ns / NS_PER_S:.3f} s by {now_of})")
        self.set_reference(reference)

    def clear_jump_reference(self) -> None:
        """Forget the last accepted position: the next sane pose is accepted whatever it is."""
        self.last_position = None
        self._anchor = None

    # -------------------------------------------------------------- computation

    def zero(self, reason: str, now_ns: Optional[int] = None) -> Command:
        """Return a zero command that replaces the law's, with the reason (issued at now_ns)."""
        self.in_force = np.zeros(2)
        if now_ns is not None:
            self.mark_issued(int(now_ns))
        return Command(np.zeros(2), 0.0, 0.0, None, None, reason)

    def mark_issued(self, now_ns: int) -> None:
        """Keep the command in force with its issue time (a clock that went back: restart)."""
        if self.issued and now_ns < self.issued[-1][0]:  # e.g. a simulator's clock reset
            self.issued.clear()
            self._before_issued = np.zeros(2)
        if len(self.issued) == self.issued.maxlen:
            self._before_issued = self.issued[0][1]
        self.issued.append((now_ns, self.in_force))

    def predict_to(self, pose, stamp_ns: int, now_ns: int):
        """
        Return the pose at ``now_ns`` predicted from ``pose`` at ``stamp_ns``, or None.

        By the exact arcs (:func:`step_model.predict_pose`) of the commands issued before
        ``now``, each acting from its issue time plus ``latency_compensation`` (the latency
        the law is told of; the one in force at ``stamp`` first, zero before any). None when
        the odometry is older than ``max_prediction`` or stamped after ``now`` (module
        docstring): the law then takes it as it is.
        """
        age = int(now_ns) - int(stamp_ns)
        if self.max_prediction_ns <= 0 or not 0 <= age <= self.max_prediction_ns:
            return None
        r, base = self.robot.wheel_radius, self.robot.wheel_base
        t = int(stamp_ns)
        u = self._before_issued  # before the oldest kept: at rest, or the one pushed out
        later = []
        for issued_at, command in self.issued:  # in issue order (mark_issued keeps it)
            acts = issued_at + self._latency_ns
            if acts <= t:
                u = command
            elif acts < int(now_ns):
                later.append((acts, command))
        s0, s1, s2 = float(pose[0]), float(pose[1]), float(pose[2])
        for acts, command in later + [(int(now_ns), None)]:
            seconds = (acts - t) / NS_PER_S
            if seconds > 0.0:
                s0, s1, s2, *_ = sm.predict_pose(s0, s1, s2, float(u[0]), float(u[1]), r,
                                                 base, seconds)
            t = acts
            if command is not None:
                u = command
        return np.array([s0, s1, s2])

    def measure(self, values, stamp_ns: int, clock_ns: Optional[int] = None):
        """
        Validate odometry numbers and update the state.

        Parameters
        ----------
        values : sequence of 13 floats
            In the order of :data:`odometry.ODOMETRY_FIELDS`.
        stamp_ns : int
            Stamp of the message [ns].
        clock_ns : int or None
            The node's clock [ns] when the message arrived, for the stamp-lead guard
            (None: not checked).

        Returns
        -------
        pose : ndarray (3,) or None
            ``[x, y, theta]`` with the continuous heading, None when rejected.
        reason : str or None
            Why the message was rejected.

        """
        pose, reason = planar_pose(values)
        if pose is None:
            return None, reason
        stamp_ns = int(stamp_ns)
        if (clock_ns is not None and self.stamp_lead_ns is not None
                and stamp_ns > int(clock_ns) + self.stamp_lead_ns):
            return None, (f"stamp {stamp_ns / NS_PER_S:.3f} s is "
                          f"{(stamp_ns - int(clock_ns)) / NS_PER_S:.3f} s ahead of the node's "
                          f"clock (at most {self.stamp_lead_ns / NS_PER_S:g} s)")
        if clock_ns is not None and self.stamp_lead_ns is not None:
            stamp_ns = min(stamp_ns, int(clock_ns))  # the guards' time: never after "now"
        if self.last_position is not None:
            jump = _distance(pose, self.last_position)
            if not jump <= self.max_pose_jump:
                return None, (f"position jump of {jump:.3g} m exceeds max_pose_jump = "
                              f"{self.max_pose_jump} m")
            reason = self._speed_problem(pose, stamp_ns, jump)
            if reason is not None:
                return None, reason
        if self._anchor is None or stamp_ns - self._anchor[0] >= SPEED_ANCHOR_SPAN * NS_PER_S:
            self._anchor = (stamp_ns, pose[:2].copy())
        if self.first_stamp_ns is None:
            self.first_stamp_ns = stamp_ns
        self.last_stamp_ns = stamp_ns
        theta = pose[2] if self.heading is None else model.unwrap_heading(self.heading, pose[2])
        self.heading = float(theta)
        self.last_position = pose[:2].copy()
        return np.array([pose[0], pose[1], theta]), None

    def _speed_problem(self, pose, stamp_ns: int, step: float) -> Optional[str]:
        """Why ``pose`` at ``stamp_ns`` moved faster than the speed guard allows, or None."""
        if self.speed_limit is None:
            return None
        for distance, since_ns, what in (
                (step, self.last_stamp_ns, "the last accepted odometry"),
                (_distance(pose, self._anchor[1]), self._anchor[0], "the odometry accepted at "
                 f"{self._anchor[0] / NS_PER_S:.3f} s")):
            dt = max(stamp_ns - since_ns, 0) / NS_PER_S  # [s]
            allowed = self.speed_limit * dt + self.position_noise  # [m]
            if not distance <= allowed:
                return (f"moved {distance:.3g} m in {dt:.3g} s since {what}, more than the robot "
                        f"can ({self.speed_limit:.3g} m/s x {dt:.3g} s + "
                        f"{self.position_noise:g} m of noise)")
        return None

    def law(self, pose: np.ndarray, stamp_ns: int = 0, now_ns: Optional[int] = None) -> Command:
        """
        Return the saturated command for an accepted pose measured at ``stamp_ns``.

        With ``now_ns`` (the node's clock when the command is issued) and
        ``max_prediction``, the law runs at the pose predicted to ``now_ns`` against the
        reference there (module docstring), and the command is kept with that time.
        Zero (with the reason) before the reference starts, or if the result is not finite.
        The command becomes the one in force (:attr:`in_force`, for the compensation).
        """
        at, predicted = stamp_ns, False
        if now_ns is not None and self.max_prediction_ns > 0:
            # to now, and on by tau_c with the commands that act then (module docstring)
            ahead = self.predict_to(pose, stamp_ns, int(now_ns) + self._latency_ns)
            if ahead is None:
                self.unpredicted += 1
            else:
                pose, at, predicted = ahead, int(now_ns), True
                self.predicted += 1
        command = self._law(pose, at, predicted)
        self.in_force = command.u.copy()
        if now_ns is not None:
            self.mark_issued(int(now_ns))
        return command

    def _law(self, pose: np.ndarray, stamp_ns: int, predicted: bool = False) -> Command:
        """
        Compute the command of :meth:`law`, without the bookkeeping.

        ``predicted``: ``pose`` is already the pose ``tau_c`` after ``stamp_ns`` (only the
        reference row is moved ahead here).
        """
        first = self.first_stamp_ns if self.first_stamp_ns is not None else int(stamp_ns)
        t, row = None, None
        if self.needs_reference:
            if self.reference is None:
                return Command(np.zeros(2), 0.0, 0.0, pose, None, "no reference yet",
                               waiting=True)
            t = self.reference.time(stamp_ns, first)
            row = self.reference.row(stamp_ns, first, self.control_period)
            if row is None:
                return Command(np.zeros(2), 0.0, 0.0, pose, t,
                               f"the reference starts in {-t:.3f} s: holding still",
                               waiting=True)
        if self.stopped is not None:
            return Command(np.zeros(2), 0.0, 0.0, pose, t, self.stopped)
        if row is not None and self.max_tracking_error > 0.0:
            off = float(np.hypot(pose[0] - row[0], pose[1] - row[1]))
            if not off <= self.max_tracking_error:  # NaN too
                self._stopped_on = self.reference
                self.stopped = (f"stopped: the robot is {off:.3f} m from its reference, more "
                                f"than max_tracking_error = {self.max_tracking_error:g} m (K "
                                "diverges, or the robot is blocked or was moved); a new "
                                "reference drives it again")
                return Command(np.zeros(2), 0.0, 0.0, pose, t, self.stopped)
        K, feats, ff = self.law_in_force()
        umax, r, base = self.robot.max_wheel_speed, self.robot.wheel_radius, self.robot.wheel_base
        row = _NO_ROW if row is None else row
        phi, D = np.empty(feats.dim), np.empty((feats.dim, 3))
        tau = self.latency_compensation
        try:
            with np.errstate(all="ignore"):
                ff0, ff1 = row_feedforward(ff, row, self.robot)
                s0, s1, s2 = float(pose[0]), float(pose[1]), float(pose[2])
                law_row = row
                if tau > 0.0:  # the pose and the reference tau ahead (module docstring)
                    if not predicted:
                        s0, s1, s2, *_ = sm.predict_pose(s0, s1, s2, float(self.in_force[0]),
                                                         float(self.in_force[1]), r, base, tau)
                    law_row = np.empty(5)
                    sm.row_ahead(row, tau, law_row)
                feats.map.function(s0, s1, s2, law_row, feats.observed_index, phi, D)
                z0, z1 = sm.law_input(K, phi, ff0, ff1)
        except (ValueError, OverflowError) as exc:  # math's domain errors (a cos of inf)
            return Command(np.zeros(2), 0.0, 0.0, pose, t, f"the law failed: {exc}")
        if not (np.isfinite(z0) and np.isfinite(z1)):
            return Command(np.zeros(2), 0.0, 0.0, pose, t,
                           f"non-finite command {[float(z0), float(z1)]} before saturation")
        u0, u1, *_ = sm.saturate(z0, z1, umax, self.saturation == "scale")
        u = np.array([u0, u1])
        if not (np.all(np.isfinite(u)) and np.all(np.abs(u) <= umax)):
            return Command(np.zeros(2), 0.0, 0.0, pose, t,
                           f"non-finite or out-of-range command {u.tolist()}")
        v, omega = sm.wheels_to_twist(u0, u1, r, base)
        return Command(u, float(v), float(omega), pose, t, None)

    def command(self, values, stamp_ns: int, clock_ns: Optional[int] = None) -> Command:
        """Map odometry numbers to a command: what the node publishes with ``trigger: odom``."""
        pose, reason = self.measure(values, stamp_ns, clock_ns)
        if pose is None:
            return self.zero(reason)
        return self.law(pose, stamp_ns)
