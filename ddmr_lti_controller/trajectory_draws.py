r"""
Random feasible trajectories: the ensemble of paths a shipped K is synthesised and judged on.

A K that is to follow "any Path" must be synthesised on more than one trajectory, and
judged on trajectories it never saw. :func:`draw_trajectories` deals ``count`` trajectories
of five kinds in turn, each drawn from a seeded stream (stream 0: synthesis, stream 1:
held out), all within the robot's limits:

``line``
    Constant speed ``v``, no turn.
``arc``
    Constant speed and curvature ``kappa``, either sense (radius ``1 / |kappa|``).
``figure_eight``
    The lemniscate of :class:`trajectory.FigureEight`, period set so that its top speed is
    the drawn ``v``.
``spline``
    Smoothly varying speed and turn rate: ``v(t) = v (1 + a sin(2 pi t / T_v + p))`` and
    ``omega(t) = sum_i b_i sin(2 pi t / T_i + p_i)``.
``stop``
    Drive, brake to rest, wait, and drive again, on a gentle curve.

Every kind but the lemniscate is integrated exactly from its twist, one arc
(:func:`step_model.arc_step`) per :data:`SAMPLE_PERIOD`, and kept as
:class:`trajectory.Samples` with the headings, so that the arc between two samples
(:func:`step_model.arc_twist`, the twist of a reference row) is the twist integrated.
All start at the origin with a drawn heading; an ensemble member starts at its
trajectory's start plus its own offset (:func:`ensemble.draw_members`).

Feasibility: the reference speed is at most :data:`SPEED_FRACTION` ``[1] r u_max`` and its
wheel speeds, ``(|v| + |omega| l / 2) / r``, at most :data:`WHEEL_FRACTION` ``u_max``, so
that the feedback keeps a share of every wheel's range.
"""
from __future__ import annotations

import math

import numpy as np

from . import step_model as sm
from .model import RobotParams
from .trajectory import FigureEight, Samples

KINDS = ("line", "arc", "figure_eight", "spline", "stop")
#: Range of the drawn speed, as a fraction of the robot's top speed ``r u_max``.
SPEED_FRACTION = (0.25, 0.5)
#: Largest wheel speed of a reference, as a fraction of ``u_max``.
WHEEL_FRACTION = 0.6
#: Spacing [s] of the samples of an integrated trajectory.
SAMPLE_PERIOD = 0.05
#: Range [1/m] of the curvature of an arc (radius 0.2 to 0.67 m), cut to the wheel limit.
ARC_CURVATURE = (1.5, 5.0)


def _turn_budget(robot: RobotParams, v: float) -> float:
    """Return the largest ``|omega|`` [rad/s] at speed ``v`` within :data:`WHEEL_FRACTION`."""
    wheel = WHEEL_FRACTION * robot.max_wheel_speed * robot.wheel_radius  # [m/s] per wheel
    return max(0.0, 2.0 * (wheel - abs(v)) / robot.wheel_base)


def integrate(v, omega, heading: float, period: float = SAMPLE_PERIOD) -> Samples:
    """
    Return the trajectory of the twists ``v[k], omega[k]`` held over ``[k h, (k+1) h)``.

    Integrated exactly by :func:`step_model.arc_step` from the origin at ``heading`` [rad];
    ``len(v) + 1`` samples with their headings.
    """
    v, omega = np.asarray(v, float), np.asarray(omega, float)
    q = np.empty((v.size + 1, 3))
    q[0] = (0.0, 0.0, heading)
    for k in range(v.size):
        q[k + 1] = sm.arc_step(q[k, 0], q[k, 1], q[k, 2], v[k], omega[k], period)[:3]
    t = np.arange(v.size + 1) * period
    return Samples(tuple(t), tuple(q[:, 0]), tuple(q[:, 1]), tuple(q[:, 2]))


def _draw_one(kind: str, rng: np.random.Generator, robot: RobotParams, duration: float):
    """Return ``(description, Trajectory)`` of one drawn trajectory of ``kind``."""
    top = robot.wheel_radius * robot.max_wheel_speed  # [m/s]
    v = float(rng.uniform(*SPEED_FRACTION)) * top
    heading = float(rng.uniform(-math.pi, math.pi))
    n = int(math.ceil(duration / SAMPLE_PERIOD)) + 1
    t = np.arange(n) * SAMPLE_PERIOD
    budget = _turn_budget(robot, v)
    if kind == "line":
        return f"line v={v:.3f} m/s", integrate(np.full(n, v), np.zeros(n), heading)
    if kind == "arc":
        kappa = min(float(rng.uniform(*ARC_CURVATURE)), budget / v) * rng.choice([-1.0, 1.0])
        return (f"arc radius {1.0 / abs(kappa):.2f} m {'left' if kappa > 0 else 'right'} "
                f"v={v:.3f} m/s", integrate(np.full(n, v), np.full(n, v * kappa), heading))
    if kind == "figure_eight":
        ax = float(rng.uniform(0.25, 0.5))
        ay = ax * float(rng.uniform(0.3, 0.6))
        probe = FigureEight((0.0, 0.0), (ax, ay), 1.0)  # speeds scale with 1 / period
        grid = np.linspace(0.0, 1.0, 2001)
        speed, turn = probe.twist(grid)
        wheel = (speed + np.abs(turn) * robot.wheel_base / 2.0) / robot.wheel_radius
        period = max(float(np.max(speed)) / v,
                     float(np.max(wheel)) / (WHEEL_FRACTION * robot.max_wheel_speed))
        return (f"figure-eight {2 * ax:.2f} x {2 * ay:.2f} m, period {period:.1f} s",
                FigureEight((0.0, 0.0), (ax, ay), period))
    if kind == "spline":
        speed = v * (1.0 + 0.3 * np.sin(2 * math.pi * t / rng.uniform(8.0, 20.0)
                                        + rng.uniform(0, 2 * math.pi)))
        speed = np.minimum(speed, SPEED_FRACTION[1] * top)
        parts = [(rng.uniform(0.2, 0.5), rng.uniform(6.0, 20.0), rng.uniform(0, 2 * math.pi))
                 for _ in range(2)]
        omega = sum(b * np.sin(2 * math.pi * t / T + p) for b, T, p in parts)
        room = np.array([_turn_budget(robot, s) for s in speed])
        omega = np.clip(omega * np.minimum(1.0, budget / max(np.max(np.abs(omega)), 1e-12)),
                        -room, room)
        return f"spline v~{v:.3f} m/s", integrate(speed, omega, heading)
    if kind == "stop":
        brake_at = float(rng.uniform(0.25, 0.45)) * duration  # [s]
        rest = float(rng.uniform(3.0, 6.0))  # [s]
        ramp = 2.0  # [s] to brake or to start
        speed = v * np.clip(np.maximum((brake_at - t) / ramp,
                                       (t - brake_at - ramp - rest) / ramp), 0.0, 1.0)
        kappa = float(np.clip(rng.uniform(-1.0, 1.0), -budget / v, budget / v))  # [1/m]
        # at rest from brake_at for rest + ramp seconds (the second ramp starts after rest)
        return (f"stop at {brake_at:.1f} s for {rest + ramp:.1f} s v={v:.3f} m/s",
                integrate(speed, kappa * speed, heading))
    raise ValueError(f"unknown trajectory kind {kind!r}; one of {', '.join(KINDS)}")


def draw_trajectories(count: int, seed: int, stream: int, robot: RobotParams,
                      duration: float) -> list:
    """
    Draw ``count`` trajectories of :data:`KINDS`, dealt in turn, from ``(seed, stream)``.

    Parameters
    ----------
    count : int
        How many trajectories (kinds dealt in the order of :data:`KINDS`).
    seed, stream : int
        The generator is ``SeedSequence([seed, stream, 7])``: stream 0 for the synthesis,
        stream 1 for the held-out report, so that the two never share a draw.
    robot : RobotParams
        Its limits bound every reference (module docstring).
    duration : float
        Length [s] each trajectory covers.

    Returns
    -------
    list of (str, Trajectory)
        A description of each (kind, size, speed) and the trajectory.

    """
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(stream), 7]))
    drawn = []
    for i in range(count):
        name, trajectory = _draw_one(KINDS[i % len(KINDS)], rng, robot, float(duration))
        drawn.append((f"#{i} {name}", trajectory))
    return drawn
