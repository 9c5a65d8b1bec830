r"""
Ensemble synthesis: one constant K that is good over many imperfect robots.

The paper assumes exact wheel geometry and noise-free full-state feedback. A real robot
has neither: its wheel radii and wheel base differ from the data sheet, it starts where
it was put down, and its odometry is noisy. An ensemble is a set of M *members*
``i = 1..M``, each a simulated plant with

- its initial pose ``q_0^i``;
- per-wheel radius scales ``[s_R, s_L]`` and a wheel-base scale ``b``
  (:func:`model.mismatched_wheel_to_twist`);
- one realisation ``n_k^i ~ N(0, diag(sigma_p^2, sigma_p^2, sigma_theta^2))`` of odometry
  noise per step;
- its actuation latency ``tau^i`` in ``[0, h]`` (:class:`rollout.Plant`): each command
  acts ``tau^i`` after the odometry it answers;
- its wheel slip: per step and wheel a factor ``f = 1 - s``, ``s`` drawn in a range;
- its first-order wheel-speed lag, time constant ``T_m^i`` drawn in a range;
- its encoders: ``N^i`` counts per revolution (drawn whole in a range) and a random
  initial angle within one count; the law then sees the encoders' odometry;
- optionally its trajectory: with ``trajectories``, members are dealt in turn to the
  scenario's own trajectory and the listed ones (same duration, period, weights and
  features); a member on another trajectory starts from that trajectory's pose at t = 0
  plus the member's offset from the scenario's reference start.

The controller is the nominal one: it turns ``K phi`` into wheel speeds and its
feed-forward from the nominal geometry; only the robot that moves is the member. With
``J_i(K)`` the cost (12) of member i, the synthesis minimises one of

.. math::

    \bar J(K) = \frac1M \sum_i J_i(K) \quad (\texttt{mean}), \qquad
    \max_i J_i(K) \quad (\texttt{max}), \qquad
    \mathrm{CVaR}_\alpha(K) = \frac{1}{\alpha M} \sum_{j=1}^{M} c_j J_{(j)}(K)
    \quad (\texttt{cvar}),

where ``J_(1) >= J_(2) >= ...`` are the members' costs sorted down and
``c_j = min(1, max(0, alpha M - (j - 1)))`` weighs the worst ``alpha M`` members (the
empirical conditional value at risk; ``alpha = 1`` is the mean, ``alpha = 1/M`` the max).
Each objective is a weighted sum ``sum_i c_i J_i`` with weights that are constant where
the order of the ``J_i`` does not change, so its gradient ``sum_i c_i dJ_i/dK`` is exact
there; every ``dJ_i/dK`` is the adjoint of :mod:`kernel` with the member's fixed noise
realisation (a fixed realisation keeps the loop a smooth map of K). Members times starts
run in one batched rollout.

The members are drawn from a seeded stream; the held-out members that the result is
judged on come from another stream of the same seed (:func:`draw_members` with
``stream = 1``), so a K is never reported on the members it was fitted to.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import model
from . import step_model as sm
from .rollout import Plant, Problem, as_batch, final_position_error, metrics, simulate

OBJECTIVES = ("mean", "cvar", "max")
#: A member whose final position error exceeds this [m] counts as diverged.
DIVERGENCE_DISTANCE = 0.5
#: Most members of one ensemble (members times starts run in one batch).
MAX_MEMBERS = 4096


@dataclass(frozen=True)
class EnsembleSpec:
    """
    The ``synthesis.ensemble`` block of a scenario (validated by :mod:`scenario`).

    Attributes
    ----------
    members : int
        M, the members the synthesis optimises over (the nominal robot included when
        ``include_nominal``).
    seed : int
        Seed of the members (training stream 0, held-out stream 1).
    include_nominal : bool
        Member 0 is the nominal robot from the scenario's initial pose, without noise.
    initial_poses : ndarray (P, 3) or None
        Poses the members start from, in turn (None: the scenario's initial pose).
    initial_pose_box : ndarray (2, 3) or None
        ``[low, high]`` of uniformly drawn initial poses (instead of a list).
    initial_pose_count : int
        Number of poses drawn from the box (each member takes one in turn).
    wheel_radius_scale : (float, float) or None
        Range of the per-wheel radius scales, drawn uniformly and independently per wheel.
    wheel_base_scale : (float, float) or None
        Range of the wheel-base scale, drawn uniformly.
    odometry_noise : (float, float) or None
        ``[sigma_position m, sigma_heading rad]`` of the odometry noise.
    actuation_latency : (float, float) or None
        Range [s] of the actuation latency, drawn uniformly, within ``[0, h]``.
    wheel_slip : (float, float) or None
        Range in ``[0, 1)`` of the slip ``s``, drawn per member, step and wheel.
    motor_time_constant : (float, float) or None
        Range [s] of the wheel-speed time constant ``T_m``, drawn uniformly, at least
        :data:`step_model.MIN_TIME_CONSTANT`.
    encoder_resolution : (int, int) or None
        Range of the encoders' counts per revolution, drawn whole and uniformly.
    objective : {'mean', 'cvar', 'max'}
    alpha : float
        Level of ``cvar`` in (0, 1]: the fraction of worst members averaged.
    held_out : int
        Members of the held-out report.
    trajectories : tuple of Trajectory or None
        More trajectories the members are dealt to (after the scenario's own).
    random_trajectories : int
        More trajectories drawn by :func:`trajectory_draws.draw_trajectories` from
        ``(seed, stream 0)`` within the scenario's robot and duration (after the listed ones).
    held_out_trajectories : int
        With more than 0, the held-out members are dealt to this many trajectories drawn from
        ``(seed, stream 1)`` instead of the synthesis' ones, and the report names them.
    screen_members : int
        With more than 0 (and fewer than M), the multi-start search is screened
        (:func:`synthesis.screened_search`): every start runs on the first
        ``max(screen_members, T)`` members only (the nominal one and one per trajectory
        among them), and the best distinct ends then run on all M. 0: every start on all
        M members.

    """

    members: int = 32
    seed: int = 0
    include_nominal: bool = True
    initial_poses: np.ndarray | None = None
    initial_pose_box: np.ndarray | None = None
    initial_pose_count: int = 8
    wheel_radius_scale: tuple | None = None
    wheel_base_scale: tuple | None = None
    odometry_noise: tuple | None = None
    actuation_latency: tuple | None = None
    wheel_slip: tuple | None = None
    motor_time_constant: tuple | None = None
    encoder_resolution: tuple | None = None
    objective: str = "mean"
    alpha: float = 0.2
    held_out: int = 200
    trajectories: tuple | None = None
    random_trajectories: int = 0
    held_out_trajectories: int = 0
    screen_members: int = 0


#: Members of the default ensemble (:func:`default_ensemble`).
DEFAULT_MEMBERS = 24
#: Members the default ensemble's starts are screened on (:func:`synthesis.screened_search`):
#: on the default syntheses of bench_robust's 8 cases, screening on 3 of the 24 members
#: ended within -0.9 % to +1.9 % of the unscreened search's objective, in 3 to 22 % of its
#: time (bench/results/robust.json; epuck_circle.yaml: bench/results/synthesis.json).
DEFAULT_SCREEN_MEMBERS = 3


#: The plant effects of an :class:`EnsembleSpec` (each a range, or None: not drawn).
PLANT_EFFECTS = ("wheel_radius_scale", "wheel_base_scale", "odometry_noise", "actuation_latency",
                 "wheel_slip", "motor_time_constant", "encoder_resolution")


def default_effects(control_period: float) -> dict:
    """Return the ranges of :data:`PLANT_EFFECTS` in :func:`default_ensemble` (every one)."""
    full = default_ensemble(control_period)
    return {name: getattr(full, name) for name in PLANT_EFFECTS}


def default_ensemble(control_period: float) -> EnsembleSpec:
    r"""
    Return the ensemble a scenario without ``synthesis.ensemble`` is synthesised over.

    :data:`DEFAULT_MEMBERS` members (the nominal robot first), each with every plant effect
    of a real e-puck at once: wheel radii ``x[0.95, 1.05]`` per wheel, wheel base
    ``x[0.9, 1.1]``, odometry noise 1 cm / 1 deg per step, actuation latency in
    ``[0, h]``, slip in ``[0, 0.15]`` per step and wheel, wheel-speed lag
    ``T_m in [0.05, 0.15]`` s and encoders of 1000 counts per revolution; objective CVaR at
    ``alpha = 0.1``; 200 held-out members. The starts are screened on
    :data:`DEFAULT_SCREEN_MEMBERS` members. ``synthesis.ensemble: none`` is the nominal
    synthesis of the paper.
    """
    return EnsembleSpec(members=DEFAULT_MEMBERS, seed=0, include_nominal=True,
                        wheel_radius_scale=(0.95, 1.05), wheel_base_scale=(0.9, 1.1),
                        odometry_noise=(0.01, float(np.deg2rad(1.0))),
                        actuation_latency=(0.0, float(control_period)), wheel_slip=(0.0, 0.15),
                        motor_time_constant=(0.05, 0.15), encoder_resolution=(1000, 1000),
                        objective="cvar", alpha=0.1, held_out=200,
                        screen_members=DEFAULT_SCREEN_MEMBERS)


@dataclass(frozen=True)
class Members:
    """
    Drawn members: what differs from the nominal scenario, one row per member.

    Attributes
    ----------
    q0 : ndarray (M, 3)
    wheel_radius_scale : ndarray (M, 2)
        ``[s_R, s_L]``.
    wheel_base_scale : ndarray (M,)
    noise : ndarray (M, N, 3) or None
    wheel_to_twist : ndarray (M, 2, 2)
        The members' robots (:func:`model.mismatched_wheel_to_twist`).
    trajectory : ndarray (M,) of int
        Index of each member's problem (0: the scenario's own trajectory).
    actuation_latency : ndarray (M,) or None
        ``tau`` [s] of each member (None: no latency).
    wheel_slip : ndarray (M, N, 2) or None
        Slip factors ``f = 1 - s`` of each member (None: no slip).
    motor_time_constant : ndarray (M,) or None
        ``T_m`` [s] of each member (None: no lag).
    encoder_resolution : ndarray (M,) or None
        Counts per revolution of each member (None: the law sees the true pose).
    encoder_phase : ndarray (M, 2) or None
        Initial wheel angles in counts, in ``[0, 1)``.

    """

    q0: np.ndarray
    wheel_radius_scale: np.ndarray
    wheel_base_scale: np.ndarray
    noise: np.ndarray | None
    wheel_to_twist: np.ndarray
    trajectory: np.ndarray | None = None
    actuation_latency: np.ndarray | None = None
    wheel_slip: np.ndarray | None = None
    motor_time_constant: np.ndarray | None = None
    encoder_resolution: np.ndarray | None = None
    encoder_phase: np.ndarray | None = None

    @property
    def count(self) -> int:
        return self.q0.shape[0]

    def groups(self) -> list:
        """``[(problem index, member indices), ...]`` for every trajectory with members."""
        t = np.zeros(self.count, int) if self.trajectory is None else self.trajectory
        return [(int(g), np.flatnonzero(t == g)) for g in np.unique(t)]

    def subset(self, idx) -> "Members":
        """Return the members ``idx`` (an index array), in that order."""
        return Members(**{f.name: (None if getattr(self, f.name) is None
                                   else getattr(self, f.name)[idx])
                          for f in dataclasses.fields(self)})

    def plant(self, repeats: int = 1) -> Plant:
        """Return the members as a :class:`rollout.Plant`, the whole set ``repeats`` times over."""
        def tile(a):
            return None if a is None else np.tile(a, (repeats,) + (1,) * (a.ndim - 1))
        return Plant(q0=tile(self.q0), wheel_to_twist=tile(self.wheel_to_twist),
                     measurement_noise=tile(self.noise),
                     actuation_latency=tile(self.actuation_latency),
                     wheel_slip=tile(self.wheel_slip),
                     motor_time_constant=tile(self.motor_time_constant),
                     encoder_resolution=tile(self.encoder_resolution),
                     encoder_phase=tile(self.encoder_phase))


def draw_members(spec: EnsembleSpec, problem: Problem, count: int, stream: int = 0,
                 include_nominal: bool | None = None, problems=None) -> Members:
    """
    Draw ``count`` members of ``spec`` for ``problem`` from the seeded ``stream``.

    Stream 0 holds the synthesis members, stream 1 the held-out ones. With
    ``include_nominal`` (default: the spec's, on stream 0 only) member 0 is the nominal
    robot from ``problem.q0`` without noise. ``problems`` (from :func:`member_problems`)
    are the trajectories the members are dealt to; member i goes to ``i mod T``.
    """
    if count < 1:
        raise ValueError(f"an ensemble needs at least one member, got {count}")
    if include_nominal is None:
        include_nominal = spec.include_nominal and stream == 0
    rng = np.random.default_rng(np.random.SeedSequence([int(spec.seed), int(stream)]))
    N = problem.n_steps
    if spec.initial_poses is not None:
        poses = np.asarray(spec.initial_poses, float)
    elif spec.initial_pose_box is not None:
        low, high = np.asarray(spec.initial_pose_box, float)
        poses = rng.uniform(low, high, size=(spec.initial_pose_count, 3))
    else:
        poses = np.asarray(problem.q0, float)[None]
    q0 = poses[np.arange(count) % poses.shape[0]]
    s = np.ones((count, 2))
    if spec.wheel_radius_scale is not None:
        s = rng.uniform(*spec.wheel_radius_scale, size=(count, 2))
    b = np.ones(count)
    if spec.wheel_base_scale is not None:
        b = rng.uniform(*spec.wheel_base_scale, size=count)
    noise = None
    if spec.odometry_noise is not None and any(v > 0.0 for v in spec.odometry_noise):
        sp, sth = spec.odometry_noise
        noise = rng.standard_normal((count, N, 3)) * np.array([sp, sp, sth])
    if include_nominal:
        q0 = np.vstack([np.asarray(problem.q0, float)[None], q0[:-1]])
        s[0], b[0] = 1.0, 1.0
        if noise is not None:
            noise[0] = 0.0
    T = model.mismatched_wheel_to_twist(problem.robot, s, b)
    latency = None
    if spec.actuation_latency is not None:  # drawn last: the other draws stay as they were
        low, high = spec.actuation_latency
        if not 0.0 <= low <= high <= problem.h:
            raise ValueError(f"actuation_latency [{low}, {high}] s must be within [0, h = "
                             f"{problem.h}] s")
        latency = rng.uniform(low, high, size=count)
        if include_nominal:
            latency[0] = 0.0
    slip = None
    if spec.wheel_slip is not None and not 0.0 <= spec.wheel_slip[0] <= spec.wheel_slip[1] < 1.0:
        raise ValueError(f"wheel_slip {list(spec.wheel_slip)} must be [low, high] with "
                         "0 <= low <= high < 1")
    if spec.wheel_slip is not None and spec.wheel_slip[1] > 0.0:  # drawn after the latency
        slip = 1.0 - rng.uniform(*spec.wheel_slip, size=(count, N, 2))
        if include_nominal:
            slip[0] = 1.0
    lag = None
    if spec.motor_time_constant is not None:  # drawn after the slip
        low, high = spec.motor_time_constant
        if not sm.MIN_TIME_CONSTANT <= low <= high:
            raise ValueError(f"motor_time_constant [{low}, {high}] s must have "
                             f"{sm.MIN_TIME_CONSTANT} <= low <= high")
        lag = rng.uniform(low, high, size=count)
        if include_nominal:  # the nominal robot takes each command at once
            lag[0] = 0.0
    resolution = phase = None
    if spec.encoder_resolution is not None:  # drawn after the lag
        low, high = (int(v) for v in spec.encoder_resolution)
        if not 1 <= low <= high:
            raise ValueError(f"encoder_resolution [{low}, {high}] must have 1 <= low <= high")
        resolution = rng.integers(low, high + 1, size=count).astype(float)
        phase = rng.uniform(0.0, 1.0, size=(count, 2))
        if include_nominal:  # and sees its true pose
            resolution[0] = 0.0
    trajectory = None
    if problems is not None and (len(problems) > 1 or problems[0] is not problem):
        trajectory = np.arange(count) % len(problems)
        start = problem.reference[0]
        for g in range(len(problems)):  # the same offset from that trajectory's start
            if problems[g] is problem:
                continue
            on = trajectory == g
            q0[on] = q0[on] - start + problems[g].reference[0]
    return Members(q0=q0, wheel_radius_scale=s, wheel_base_scale=b, noise=noise,
                   wheel_to_twist=T, trajectory=trajectory, actuation_latency=latency,
                   wheel_slip=slip, motor_time_constant=lag, encoder_resolution=resolution,
                   encoder_phase=phase)


def member_trajectories(scenario, held_out: bool = False) -> list:
    """
    Return ``(name, Trajectory)`` of the trajectories an ensemble's members are dealt to.

    Synthesis (``held_out`` False): the scenario's own, ``ensemble.trajectories`` and
    ``random_trajectories`` drawn from stream 0. Held out: the ``held_out_trajectories``
    drawn from stream 1 when there are any, else the synthesis' own.
    """
    from .trajectory_draws import draw_trajectories  # noqa: PLC0415 (offline only)

    spec = scenario.ensemble_for()
    if spec is None:
        return [("the scenario's", scenario.trajectory)]
    if held_out and spec.held_out_trajectories > 0:
        return draw_trajectories(spec.held_out_trajectories, spec.seed, 1, scenario.robot,
                                 scenario.duration)
    listed = [(f"listed #{i} {t.kind}", t) for i, t in enumerate(spec.trajectories or ())]
    drawn = draw_trajectories(spec.random_trajectories, spec.seed, 0, scenario.robot,
                              scenario.duration)
    return [("the scenario's", scenario.trajectory)] + listed + drawn


def member_problems(scenario, problem: Problem | None = None, held_out: bool = False,
                    trajectories=None) -> list:
    """
    Return the compiled problems of :func:`member_trajectories` (the same order).

    The scenario's own is ``problem`` (compiled here when None); ``trajectories``: what
    :func:`member_trajectories` returned, when the caller has it already.
    """
    problem = problem or Problem.from_scenario(scenario)
    if trajectories is None:
        trajectories = member_trajectories(scenario, held_out)
    out = []
    for name, trajectory in trajectories:
        out.append(problem if trajectory is scenario.trajectory
                   else Problem.from_scenario(scenario.with_changes(trajectory=trajectory)))
    return out


def risk_weights(J: np.ndarray, objective: str, alpha: float = 1.0) -> np.ndarray:
    r"""
    Weights ``c`` (S, M) with ``objective = sum_i c_i J_i`` for each row of ``J`` (S, M).

    ``mean``: ``1/M``; ``max``: 1 on the worst member; ``cvar``: the empirical CVaR at
    level ``alpha`` (module docstring). Ties are broken by the member index.
    """
    J = np.asarray(J, float)
    S, M = J.shape
    if objective == "mean":
        return np.full((S, M), 1.0 / M)
    if objective == "max":
        alpha = 1.0 / M
    elif objective != "cvar":
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    tail = alpha * M  # number of members averaged (may be fractional)
    order = np.argsort(-J, axis=1, kind="stable")
    rank_weight = np.clip(tail - np.arange(M), 0.0, 1.0) / tail  # by rank, worst first
    c = np.empty((S, M))
    np.put_along_axis(c, order, np.broadcast_to(rank_weight, (S, M)), axis=1)
    return c


class EnsembleObjective:
    """
    ``K (S, 2, m) -> (objective (S,), gradient (S, 2, m))`` over the drawn members.

    The callable that :func:`synthesis.lbfgs_synthesis` minimises instead of the nominal
    J: each of the S gains is rolled out on every member, all S M rollouts in one batch.
    """

    def __init__(self, problem: Problem, spec: EnsembleSpec, members: Members | None = None,
                 problems=None):
        self.problem, self.spec = problem, spec
        self.problems = list(problems) if problems is not None else [problem]
        self.members = members or draw_members(spec, problem, spec.members,
                                               problems=self.problems)
        self._groups = [(self.problems[g], idx, self.members.subset(idx))
                        for g, idx in self.members.groups()]
        self._plants: dict = {}

    def _plant(self, S: int) -> list:
        if S not in self._plants:  # keep only the latest batch size
            self._plants = {S: [m.plant(S) for _, _, m in self._groups]}
        return self._plants[S]

    def member_costs(self, K) -> tuple[np.ndarray, np.ndarray]:
        """
        Return ``J`` (S, M) and ``dJ/dK`` (S, M, 2, m) of every gain on every member.

        One batched rollout per trajectory: all S gains on all of its members.
        """
        # the kernel is offline code: imported here, so that loading a scenario (which
        # parses its ensemble block) does not load it into the nodes
        from .kernel import value_and_grad  # noqa: PLC0415

        K = as_batch(K, self.problem.features)
        S, M = K.shape[0], self.members.count
        J = np.empty((S, M))
        G = np.empty((S, M) + K.shape[1:])
        for (problem, idx, _), plant in zip(self._groups, self._plant(S)):
            Jg, Gg = value_and_grad(problem, np.repeat(K, idx.size, axis=0), plant=plant)
            J[:, idx] = Jg.reshape(S, idx.size)
            G[:, idx] = Gg.reshape((S, idx.size) + K.shape[1:])
        return J, G

    def screen(self) -> "EnsembleObjective | None":
        """
        Return the objective over the members the starts are screened on, or None.

        The first ``max(spec.screen_members, T)`` members: member i is dealt to trajectory
        ``i mod T``, so they hold one member of each of the T trajectories, and member 0 is
        the nominal robot when ``include_nominal``. None when ``screen_members`` is 0 or
        they would be all M.
        """
        count = max(self.spec.screen_members, len(self.problems))
        if self.spec.screen_members == 0 or count >= self.members.count:
            return None
        return EnsembleObjective(self.problem, self.spec, self.members.subset(np.arange(count)),
                                 self.problems)

    def __call__(self, K) -> tuple[np.ndarray, np.ndarray]:
        J, G = self.member_costs(K)
        c = risk_weights(J, self.spec.objective, self.spec.alpha)
        return np.sum(c * J, axis=1), np.einsum("sm,smij->sij", c, G)


def evaluate_members(problem: Problem, K, members: Members, problems=None) -> dict:
    """
    Cost J and final position error [m] of one gain on each member (no gradient).

    ``problems``: the members' trajectories (:func:`member_problems`; default: ``problem``).
    Returns ``{"J": (M,), "final_position_error": (M,)}``.
    """
    K = as_batch(K, problem.features)
    if K.shape[0] != 1:
        raise ValueError("evaluate_members() takes a single gain")
    problems = list(problems) if problems is not None else [problem]
    J, final = np.empty(members.count), np.empty(members.count)
    for g, idx in members.groups():
        pb, sub = problems[g], members.subset(idx)
        ro = simulate(pb, np.repeat(K, idx.size, axis=0), plant=sub.plant())
        J[idx] = ro.J
        final[idx] = final_position_error(pb, ro.states)
    return {"J": J, "final_position_error": final}


def distribution(J: np.ndarray, final_error: np.ndarray) -> dict:
    """Mean, 95th percentile and worst J, and divergences, of member results (plain floats)."""
    J = np.asarray(J, float)
    return {"members": int(J.size), "mean_J": float(np.mean(J)),
            "p95_J": float(np.percentile(J, 95)), "worst_J": float(np.max(J)),
            "divergences": int(np.sum(~(np.asarray(final_error) <= DIVERGENCE_DISTANCE)))}


def held_out_report(problem: Problem, K, spec: EnsembleSpec, problems=None,
                    trajectory_names=None) -> dict:
    """
    Judge one K on ``spec.held_out`` members of the held-out stream.

    ``problems`` are the trajectories the members are dealt to (default: ``problem``);
    ``trajectory_names`` their names, which the report lists as ``held_out_trajectories``
    (:func:`member_trajectories` with ``held_out``).

    Returns the nominal J (no perturbation), the distribution over held-out members
    (:func:`distribution`), their seed and stream, and the largest spectral radius of the
    nominal loop linearised along the reference (above 1, errors grow):
    :func:`stability.largest_spectral_radius` on a map with a reference, else
    :func:`lower_bound.largest_linearised_spectral_radius`.
    """
    # lower_bound brings scipy.optimize: imported here, so that loading a scenario (which
    # parses EnsembleSpec) stays light for the controller node
    from . import stability  # noqa: PLC0415
    from .lower_bound import largest_linearised_spectral_radius  # noqa: PLC0415

    problems = list(problems) if problems is not None else [problem]
    members = draw_members(spec, problem, spec.held_out, stream=1, problems=problems)
    ev = evaluate_members(problem, K, members, problems)
    report = {"nominal_J": metrics(problem, K)["J"], "seed": spec.seed, "stream": 1}
    report.update(distribution(ev["J"], ev["final_position_error"]))
    gain = as_batch(K, problem.features)[0]
    if stability.applies_to(problem):
        report["spectral_radius"] = max(stability.largest_spectral_radius(pb, gain)
                                        for pb in problems)
    elif problem.latency_compensation == 0.0:
        report["spectral_radius"] = max(largest_linearised_spectral_radius(pb, gain)
                                        for pb in problems)
    else:  # a pose map with a prediction has a loop with memory: not linearised here
        report["spectral_radius"] = None
    if len(problems) > 1 or problems[0] is not problem:
        report["trajectories"] = len(problems)
    if trajectory_names is not None:
        report["held_out_trajectories"] = list(trajectory_names)
    return report
