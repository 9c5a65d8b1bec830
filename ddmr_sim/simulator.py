"""
The simulated e-puck without ROS: commands in, true and measured poses out.

:class:`Simulator` is the plant of the ``epuck_sim`` node (the node only converts
messages). It steps the one model, :mod:`ddmr_lti_controller.step_model` (wheel
speeds saturated as the robot would, exact arc for the held twist): the functions the
synthesis compiles, so the DDS loop and the offline rollout integrate the same equations.

Lockstep (simulated time)
    :meth:`lockstep_step` advances exactly one ``control_period`` per command; the
    step counter gives the stamp ``k h`` of the current odometry, and
    :meth:`answers_current_step` tells whether a stamped command answers it (a late
    answer to an older odometry must not add a step). A non-finite command is never
    applied: that step is taken with the wheels stopped (lockstep has no clock to time
    a stale command out on).
Real time (wall clock)
    :meth:`realtime_tick` integrates the time elapsed since the previous tick (the
    difference of the odometry stamps, or of the steady clock; passed in by the caller),
    at most ``max_time_step``, with the last valid
    command, or with the wheels stopped when none came for ``cmd_timeout`` seconds. A
    non-finite command leaves the previous one in force until that timeout.

Odometry noise (``odom_noise = [sigma_position m, sigma_heading rad]``) is added to
the *measured* pose only (:meth:`measured_pose`); the true heading stays continuous.
With ``encoder_resolution`` the measured pose is the encoders' odometry instead of the
true pose: the wheels' rotation floored to whole counts, integrated by one exact arc per
lockstep step (as :class:`rollout.Plant` does) or per real-time tick, with the robot's
own geometry (no drift by geometry or slip).

Plant effects (each the one model's, :class:`rollout.Plant`): ``actuation_latency``,
``wheel_slip``, ``motor_time_constant`` (first-order wheel-speed lag,
:func:`step_model.lag_step`; the robot starts at rest) and ``encoder_resolution``.
"""
from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ddmr_lti_controller import model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.constants import NS_PER_S

#: Largest disagreement [s] of the stamps' and the steady clock's differences over one
#: real-time tick for which the stamps' is integrated (module docstring).
CLOCK_AGREEMENT = 1e-3
#: Real time with latency: fewest commands the queue of those waiting to act holds; it holds
#: at least one per tick of the latency (the node hands over at most one per tick).
MIN_PENDING = 16


def _checked_saturation(mode) -> str:
    """Return ``mode`` if it is one of :data:`model.SATURATION_MODES`, else raise ValueError."""
    if mode not in model.SATURATION_MODES:
        raise ValueError(f"saturation must be one of {model.SATURATION_MODES}, got {mode!r}")
    return str(mode)


def slip_generator(seed: int) -> np.random.Generator:
    """Return the seeded generator of the slip factors (a stream apart from the noise's)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 1]))


def encoder_phase(seed: int) -> np.ndarray:
    """Return the initial wheel angles in counts, in [0, 1) (R, L), seeded apart from the rest."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 2])).uniform(0.0, 1.0, 2)


def slip_factors(seed: int, steps: int, low: float, high: float) -> np.ndarray:
    """
    Return the factors ``f = 1 - s`` (steps, 2) the simulator applies, step by step.

    The same draws as :meth:`Simulator.draw_slip` from :func:`slip_generator`, so an
    offline rollout (:class:`rollout.Plant` ``wheel_slip``) can replay a simulated run.
    """
    return 1.0 - slip_generator(seed).uniform(low, high, size=(steps, 2))


@dataclass
class Tick:
    """
    What one real-time tick did.

    Attributes
    ----------
    dt : float
        Time integrated [s].
    u : ndarray (2,)
        Wheel speeds applied [rad/s] (zero when the command was stale).
    elapsed : float
        Time since the previous tick [s] (one period for the first tick).
    late : bool
        The tick came more than two periods after the previous one.
    lost : float
        Elapsed time beyond ``max_time_step`` that was not integrated [s].
    went_stale : bool
        The command timed out at this tick (the robot stops; reported once).
    clock_jump : float or None
        The stamps' difference minus the steady clock's [s] when they disagree by more
        than :data:`CLOCK_AGREEMENT` (the node's clock was set, or does not run in real
        time): the steady difference was integrated instead. None when they agree.

    """

    dt: float
    u: np.ndarray
    elapsed: float
    late: bool = False
    lost: float = 0.0
    went_stale: bool = False
    clock_jump: Optional[float] = None


class Simulator:
    """
    A kinematic differential-drive robot (see the module docstring).

    Parameters
    ----------
    robot : RobotParams
    saturation : {'clip', 'scale'}
    initial_pose : array_like (3,)
        Start and reset pose ``[x m, y m, theta rad]``.
    control_period : float
        Lockstep step ``h`` [s].
    rate : float
        Real-time tick rate [Hz].
    max_time_step : float
        Real time: longest time [s] integrated at one tick.
    cmd_timeout : float
        Real time: a command older than this [s] stops the wheels.
    odom_noise : array_like (2,)
        ``[sigma_position m, sigma_heading rad]`` of the measured pose.
    seed : int
        Seed of the noise (re-applied by :meth:`reset`).
    wheel_radius_scale : array_like (2,)
        ``[s_R, s_L]``: the simulated wheels have radii ``s_R r`` and ``s_L r``.
    wheel_base_scale : float
        The simulated wheel base is ``b l``. The commands are still turned into wheel
        speeds with the nominal ``r`` and ``l`` of ``robot`` (a motor driver knows only
        those); the robot then moves by :func:`model.mismatched_wheel_to_twist`. At the
        default 1 the plant is exactly the nominal model.
    actuation_latency : float
        ``tau`` [s] in ``[0, control_period]``: a command acts ``tau`` after it is
        received, the previous one until then (lockstep: the command answering the
        odometry of ``t_k`` acts from ``t_k + tau``; the first is preceded by none). The
        plant effect of :class:`rollout.Plant` ``actuation_latency``. 0: none (in real
        time a command then acts from the start of the tick that takes it, as before).
    wheel_slip : array_like (2,)
        ``[low, high]`` in ``[0, 1)``: at each step (lockstep) or tick (real time) each
        wheel turns at ``f = 1 - s`` times its command, ``s`` drawn uniformly from the
        range by :func:`slip_factors` (seeded with ``seed``). ``[0, 0]``: no slip.
    motor_time_constant : float
        ``T_m`` [s] of a first-order lag of each wheel's speed behind its command, 0 or at
        least :data:`step_model.MIN_TIME_CONSTANT`. 0: none.
    encoder_resolution : int
        Counts per wheel revolution of the encoders the odometry integrates (initial angles
        within one count from :func:`encoder_phase`). 0: the odometry is the true pose.

    """

    #: Settings that may change while the simulator runs (:meth:`update`).
    RUNTIME = ("max_wheel_speed", "saturation", "initial_pose", "odom_noise", "cmd_timeout")

    def __init__(self, robot: model.RobotParams, saturation: str = "clip",
                 initial_pose=(-1.5, 0.0, 0.0), control_period: float = 0.4, rate: float = 50.0,
                 max_time_step: float = 0.1, cmd_timeout: float = 0.5, odom_noise=(0.0, 0.0),
                 seed: int = 0, wheel_radius_scale=(1.0, 1.0), wheel_base_scale: float = 1.0,
                 actuation_latency: float = 0.0, wheel_slip=(0.0, 0.0),
                 motor_time_constant: float = 0.0, encoder_resolution: int = 0):
        self.robot = robot
        self.motor_time_constant = float(motor_time_constant)  # [s]
        if not (self.motor_time_constant == 0.0
                or self.motor_time_constant >= sm.MIN_TIME_CONSTANT):
            raise ValueError(f"motor_time_constant must be 0 (none) or at least "
                             f"{sm.MIN_TIME_CONSTANT} s, got {motor_time_constant}")
        self.encoder_resolution = int(encoder_resolution)
        if self.encoder_resolution < 0 or self.encoder_resolution != encoder_resolution:
            raise ValueError(f"encoder_resolution must be a whole number of counts per "
                             f"revolution >= 0 (0: none), got {encoder_resolution}")
        self.wheel_slip = tuple(float(s) for s in wheel_slip)
        if not 0.0 <= self.wheel_slip[0] <= self.wheel_slip[1] < 1.0:
            raise ValueError(f"wheel_slip must be [low, high] with 0 <= low <= high < 1, got "
                             f"{list(wheel_slip)}")
        self.actuation_latency = float(actuation_latency)  # [s]
        if not 0.0 <= self.actuation_latency <= float(control_period):
            raise ValueError(f"actuation_latency must be in [0, control_period = "
                             f"{control_period}] s, got {actuation_latency}")
        self.wheel_radius_scale = tuple(float(v) for v in wheel_radius_scale)
        self.wheel_base_scale = float(wheel_base_scale)
        #: wheel-to-twist matrix of the simulated robot; None: the nominal model
        self.plant = None
        if self.wheel_radius_scale != (1.0, 1.0) or self.wheel_base_scale != 1.0:
            self.plant = model.mismatched_wheel_to_twist(robot, self.wheel_radius_scale,
                                                         self.wheel_base_scale)
        self.saturation = _checked_saturation(saturation)
        self.initial_pose = np.array(initial_pose, dtype=float)  # [m, m, rad]
        self.control_period = float(control_period)  # [s]
        self.period = 1.0 / float(rate)  # [s] real-time tick period
        self.max_time_step = float(max_time_step)  # [s]
        self.cmd_timeout = float(cmd_timeout)  # [s]
        self.odom_noise = np.array(odom_noise, dtype=float)  # [m, rad]
        self.seed = int(seed)
        self.late_ticks = 0       # real time: ticks more than two periods after the previous
        self.lost_time = 0.0      # real time: elapsed time not integrated (beyond the cap) [s]
        self.reset()

    @classmethod
    def from_settings(cls, p: dict) -> "Simulator":
        """Build the simulator from the node's parameters (names as in ``params.SIMULATOR``)."""
        return cls(model.RobotParams(p["wheel_radius"], p["wheel_base"], p["max_wheel_speed"]),
                   p["saturation"], p["initial_pose"], p["control_period"], p["rate"],
                   p["max_time_step"], p["cmd_timeout"], p["odom_noise"], p["seed"],
                   p["wheel_radius_scale"], p["wheel_base_scale"], p["actuation_latency"],
                   p["wheel_slip"], p["motor_time_constant"], p["encoder_resolution"])

    def describe(self) -> str:
        """One line: the robot, the saturation, the initial pose and any plant mismatch."""
        r = self.robot
        return (f"r={r.wheel_radius} m, l={r.wheel_base} m, u_max={r.max_wheel_speed} rad/s, "
                f"saturation={self.saturation}, initial pose={self.initial_pose.tolist()}"
                + ("" if self.plant is None else
                   f"; plant mismatch: wheel radii x{list(self.wheel_radius_scale)}, wheel base "
                   f"x{self.wheel_base_scale}")
                + (f"; actuation latency {self.actuation_latency} s"
                   if self.actuation_latency > 0.0 else "")
                + (f"; wheel slip {list(self.wheel_slip)}" if self.wheel_slip[1] > 0.0 else "")
                + (f"; wheel-speed lag T_m = {self.motor_time_constant} s"
                   if self.motor_time_constant > 0.0 else "")
                + (f"; encoders {self.encoder_resolution} counts/rev"
                   if self.encoder_resolution > 0 else ""))

    def offline_plant(self, steps: int, actuation_latency: Optional[float] = None):
        """
        Return this robot as a :class:`rollout.Plant` of one rollout over ``steps`` steps.

        The same model as the simulator's (one step per tick at ``rate = 1 / h``): its
        wheel radii and base, latency (or ``actuation_latency`` [s] instead), slip factors
        (:func:`slip_factors` of its seed), lag and encoders. The odometry noise is not
        replayed: with ``odom_noise`` set the rollout sees the true pose.
        """
        from ddmr_lti_controller.rollout import Plant

        tau = self.actuation_latency if actuation_latency is None else actuation_latency
        counts = self.encoder_resolution
        return Plant(
            wheel_to_twist=None if self.plant is None else self.plant[None],
            actuation_latency=np.array([min(float(tau), self.control_period)]) if tau else None,
            wheel_slip=(slip_factors(self.seed, steps, *self.wheel_slip)[None]
                        if self.wheel_slip[1] > 0.0 else None),
            motor_time_constant=(np.array([self.motor_time_constant])
                                 if self.motor_time_constant > 0.0 else None),
            encoder_resolution=np.array([float(counts)]) if counts else None,
            encoder_phase=encoder_phase(self.seed)[None] if counts else None)

    # -------------------------------------------------------------- state

    def reset(self) -> None:
        """Back to the initial pose, no command, step 0, noise re-seeded."""
        self.q = self.initial_pose.copy()  # true pose, continuous heading
        self.u = np.zeros(2)               # last valid saturated command [rad/s]
        self.command_time: Optional[float] = None  # steady-clock time of that command [s]
        # real time, latency: (steady time it acts from [s], u), oldest first
        self.pending = collections.deque(maxlen=MIN_PENDING + math.ceil(
            self.actuation_latency / self.period))
        self.stale = False                 # real time: the command timed out (reported)
        self.steps = 0                     # lockstep: steps since start or reset
        self.last_tick: Optional[float] = None
        self.last_stamp_ns: Optional[int] = None  # [ns] of the previous real-time tick
        self.rng = np.random.default_rng(self.seed)
        self.slip_rng = slip_generator(self.seed)
        self.slip: Optional[np.ndarray] = None  # this step's slip factors (None: no slip)
        self.wheel_speed = np.zeros(2)     # lag: the wheels' speeds [rad/s], at rest
        self.odom = self.q.copy()          # encoders: the odometry's pose
        self.count_step = 2.0 * math.pi / max(self.encoder_resolution, 1)  # [rad]
        self.wheel_angle = encoder_phase(self.seed) * self.count_step  # [rad] (R, L)
        self.counts = np.array([sm.encoder_counts(a, self.count_step)
                                for a in self.wheel_angle])

    def update(self, **changes) -> None:
        """Apply runtime changes by name (:attr:`RUNTIME`); the values must be valid."""
        unknown = set(changes) - set(self.RUNTIME)
        if unknown:
            raise KeyError(f"not a runtime setting of the simulator: {sorted(unknown)}")
        if "max_wheel_speed" in changes:
            self.robot = dataclasses.replace(self.robot,
                                             max_wheel_speed=float(changes["max_wheel_speed"]))
        if "saturation" in changes:
            self.saturation = _checked_saturation(changes["saturation"])
        if "initial_pose" in changes:  # takes effect at the next reset
            self.initial_pose = np.array(changes["initial_pose"], dtype=float)
        if "odom_noise" in changes:
            self.odom_noise = np.array(changes["odom_noise"], dtype=float)
        if "cmd_timeout" in changes:
            self.cmd_timeout = float(changes["cmd_timeout"])

    # -------------------------------------------------------------- commands

    def wheels_for(self, v: float, omega: float) -> Optional[np.ndarray]:
        """Saturated wheel speeds [rad/s] of a twist command, or None when it is not finite."""
        v, omega = float(v), float(omega)
        u = sm.twist_to_wheels(v, omega, self.robot.wheel_radius, self.robot.wheel_base)
        if not (np.isfinite(v) and np.isfinite(omega) and np.all(np.isfinite(u))):
            return None
        u0, u1, *_ = sm.saturate(u[0], u[1], self.robot.max_wheel_speed,
                                 self.saturation == "scale")
        return np.array([u0, u1])

    def reported_twist(self, u) -> tuple:
        """Return the twist ``(v [m/s], omega [rad/s])`` of the wheel speeds ``u`` by (1)."""
        return sm.wheels_to_twist(float(u[0]), float(u[1]), self.robot.wheel_radius,
                                  self.robot.wheel_base)

    def draw_slip(self) -> None:
        """Draw the slip factors of the next step (or tick); none without ``wheel_slip``."""
        low, high = self.wheel_slip
        self.slip = None if high == 0.0 else 1.0 - self.slip_rng.uniform(low, high, size=2)

    def twist_of(self, u0: float, u1: float) -> tuple:
        """Return the body twist of wheel speeds [rad/s] on the robot that moves, with slip."""
        if self.slip is not None:  # the wheels move the robot at f u over this step
            u0, u1 = float(self.slip[0]) * u0, float(self.slip[1]) * u1
        if self.plant is None:
            return sm.wheels_to_twist(u0, u1, self.robot.wheel_radius, self.robot.wheel_base)
        T = self.plant
        return sm.wheels_to_twist_by(u0, u1, T[0, 0], T[0, 1], T[1, 0], T[1, 1])

    def move(self, q: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """
        Pose after ``dt`` [s] with the command ``u`` [rad/s] held: the model's step.

        ``[v, omega] = T u`` of the robot that moves (the mismatched one when set), then
        :func:`step_model.arc_step`; with ``motor_time_constant`` the wheels' speeds relax
        to ``u`` (:func:`step_model.lag_step`). The functions the synthesis compiles. The
        wheels' speeds and angles advance with it.
        """
        u0, u1 = float(u[0]), float(u[1])
        v, omega = self.twist_of(u0, u1)
        x0, x1, x2 = float(q[0]), float(q[1]), float(q[2])
        tm = self.motor_time_constant
        f0, f1 = (1.0, 1.0) if self.slip is None else (float(self.slip[0]), float(self.slip[1]))
        if tm == 0.0:
            x, y, theta, *_ = sm.arc_step(x0, x1, x2, v, omega, dt)
            self.wheel_angle += (f0 * u0 * dt, f1 * u1 * dt)
            return np.array([x, y, theta])
        m0, m1 = float(self.wheel_speed[0]), float(self.wheel_speed[1])
        va, wa = self.twist_of(m0, m1)
        x, y, theta = sm.lag_step(x0, x1, x2, va, wa, v, omega, tm, dt)
        decay = sm.lag_decay(tm, dt)
        self.wheel_angle += (f0 * sm.lag_angle(m0, u0, tm, dt, decay),
                             f1 * sm.lag_angle(m1, u1, tm, dt, decay))
        self.wheel_speed = np.array([sm.lag_motor(m0, u0, decay), sm.lag_motor(m1, u1, decay)])
        return np.array([x, y, theta])

    def integrate_odometry(self, dt: float) -> None:
        """Integrate the encoders' counts turned since the last call over ``dt`` [s]."""
        if self.encoder_resolution == 0 or dt <= 0.0:
            return
        step = self.count_step
        n_r = sm.encoder_counts(float(self.wheel_angle[0]), step)
        n_l = sm.encoder_counts(float(self.wheel_angle[1]), step)
        d_r = (n_r - float(self.counts[0])) * step / dt
        d_l = (n_l - float(self.counts[1])) * step / dt
        if self.plant is None:
            v, omega = sm.wheels_to_twist(d_r, d_l, self.robot.wheel_radius, self.robot.wheel_base)
        else:
            T = self.plant
            v, omega = sm.wheels_to_twist_by(d_r, d_l, T[0, 0], T[0, 1], T[1, 0], T[1, 1])
        self.counts = np.array([n_r, n_l])
        x, y, theta, *_ = sm.arc_step(float(self.odom[0]), float(self.odom[1]),
                                      float(self.odom[2]), v, omega, dt)
        self.odom = np.array([x, y, theta])

    def set_command(self, v: float, omega: float, now: float) -> bool:
        """
        Take a real-time command ``(v [m/s], omega [rad/s])`` received at ``now`` [s].

        Returns False (and keeps the previous command) when it is not finite.
        """
        u = self.wheels_for(v, omega)
        if u is None:
            return False
        if self.actuation_latency > 0.0:  # it acts tau later
            self.pending.append((float(now) + self.actuation_latency, u))
        else:
            self.u = u
        self.command_time, self.stale = float(now), False
        return True

    def stop(self) -> None:
        """Stop the wheels now: the command in force becomes zero (a new one replaces it)."""
        self.u = np.zeros(2)
        self.pending.clear()

    # -------------------------------------------------------------- lockstep

    @property
    def stamp_ns(self) -> int:
        """
        Lockstep stamp of the current step, ``round(k h 1e9)`` [ns].

        There is no accumulated rounding.
        """
        return round(self.steps * self.control_period * NS_PER_S)

    @property
    def sim_time(self) -> float:
        """Lockstep simulated time [s], ``steps * control_period``."""
        return self.steps * self.control_period

    def answers_current_step(self, stamp_ns: int) -> bool:
        """Return True if a command stamped ``stamp_ns`` answers the current step's odometry."""
        return int(stamp_ns) == self.stamp_ns

    def lockstep_step(self, v: float, omega: float) -> bool:
        """
        Advance one control period with the command ``(v, omega)``.

        Returns False when the command is not finite: the step is then taken with the
        wheels stopped.
        """
        u = self.wheels_for(v, omega)
        finite = u is not None
        self.draw_slip()
        tau = self.actuation_latency
        if tau > 0.0:  # the previous command until t_k + tau
            self.q = self.move(self.q, self.u, tau)
        self.u = u if finite else np.zeros(2)
        self.q = self.move(self.q, self.u, self.control_period - tau)
        self.integrate_odometry(self.control_period)
        self.steps += 1
        return finite

    # -------------------------------------------------------------- real time

    def realtime_tick(self, now: float, stamp_ns: Optional[int] = None) -> Tick:
        """
        Integrate the time elapsed since the previous tick (capped), at steady time ``now``.

        With ``stamp_ns`` (the node-clock stamp [ns] the odometry of this tick will carry)
        the time integrated is the difference of the stamps, so that the pose is exactly
        the one for its stamp, as long as it agrees with the steady clock's difference to
        :data:`CLOCK_AGREEMENT`; otherwise (a clock that was set, or simulated time) the
        steady difference is integrated and ``Tick.clock_jump`` says by how much they
        differ. Without a stamp, the steady difference. Lateness and the command timeout
        always run on the steady clock.
        """
        steady = self.period if self.last_tick is None else float(now) - self.last_tick
        elapsed, jump = steady, None
        if stamp_ns is not None:
            if self.last_stamp_ns is not None:
                by_stamps = (int(stamp_ns) - self.last_stamp_ns) / NS_PER_S
                if abs(by_stamps - steady) <= CLOCK_AGREEMENT:
                    elapsed = by_stamps
                else:
                    jump = by_stamps - steady
            self.last_stamp_ns = int(stamp_ns)
        self.last_tick = float(now)
        dt = min(max(elapsed, 0.0), self.max_time_step)
        tick = Tick(dt=dt, u=self.u, elapsed=steady, late=steady > 2.0 * self.period,
                    lost=max(0.0, elapsed - self.max_time_step), clock_jump=jump)
        if tick.late:
            self.late_ticks += 1
            self.lost_time += tick.lost
        # delayed commands that act within this tick: the tick's time in pieces [s]
        pieces, start = [], float(now) - steady
        while self.pending and self.pending[0][0] <= now:
            t_act, u = self.pending.popleft()
            pieces.append((self.u, max(0.0, t_act - start)))
            start, self.u = max(start, t_act), u
        if self.command_time is None:
            tick.u, pieces = np.zeros(2), []
        elif now - self.command_time > self.cmd_timeout:
            tick.u, pieces = np.zeros(2), []
            tick.went_stale = not self.stale
            self.stale = True
            self.stop()  # the command in force is "stopped": none comes back after a timeout
        else:
            tick.u = self.u
        self.draw_slip()
        scale = dt / steady if steady > 0.0 else 0.0  # steady time -> integrated time
        for u, seconds in pieces:
            self.q = self.move(self.q, u, seconds * scale)
            dt -= seconds * scale
        self.q = self.move(self.q, tick.u, max(dt, 0.0))
        self.integrate_odometry(tick.dt)
        return tick

    def tick_warnings(self, tick: Tick) -> list:
        """Return what a real-time tick has to report: lateness, a clock that jumped."""
        out = []
        if tick.late:
            out.append(
                f"real-time tick {tick.elapsed * 1e3:.1f} ms after the previous one (period "
                f"{self.period * 1e3:.1f} ms): "
                + (f"integrating max_time_step = {self.max_time_step} s, the simulation falls "
                   f"{tick.lost:.3f} s behind the wall clock" if tick.lost > 0.0
                   else "the elapsed time is integrated")
                + f"; {self.late_ticks} late tick(s) so far")
        if tick.clock_jump is not None:
            out.append(
                f"real time: the odometry stamps moved {tick.clock_jump * 1e3:+.1f} ms against "
                f"the steady clock over one tick (the node clock was set, or is simulated "
                f"time): the steady clock's {tick.elapsed * 1e3:.1f} ms were integrated")
        return out

    # -------------------------------------------------------------- measurement

    def measured_pose(self) -> np.ndarray:
        """
        Return the pose odometry reports.

        It is the true pose (with ``encoder_resolution``: the encoders' odometry) plus
        Gaussian noise of ``odom_noise``.
        """
        x, y, theta = (float(c) for c in (self.odom if self.encoder_resolution else self.q))
        sigma_p, sigma_th = (float(s) for s in self.odom_noise)
        if sigma_p > 0.0 or sigma_th > 0.0:
            n = self.rng.standard_normal(3)
            x, y, theta = x + sigma_p * n[0], y + sigma_p * n[1], theta + sigma_th * n[2]
        return np.array([x, y, theta])
