"""
The robot profiles of ``config/robots/``, run the way ``ros2 run`` starts them.

Each profile (the e-puck2 behind its driver, the Webots e-puck behind diff_drive_controller,
the paper's robot) ships a scenario, the gains synthesised from it, a simulator file that
makes ``epuck_sim`` present itself as that robot, and a controller file. Checked here:

* the four files describe one robot, one period, and the header of the shipped gains says
  what the shipped K really gives on its held-out robots and trajectories (recomputed);
* per profile, as processes from the shipped files: the simulator playing the robot (in
  real time), the controller, ``ddmr-reference`` publishing a Path and ``ddmr-record``
  recording the run. The robot must follow the offline prediction of that loop within
  :data:`PREDICTION_BOUND` (module constant, justified there);
* a recorded lockstep run, read back with the rosbags reader, is the offline rollout;
* what the tools refuse: an unwritable or existing bag, a file that is no bag, and a
  controller given the gains of another robot.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("rosbags")

from ddmr_lti_controller.ensemble import held_out_report, member_problems  # noqa: E402
from ddmr_lti_controller.gains import load_gains  # noqa: E402
from ddmr_lti_controller.rollout import Plant, Problem, simulate  # noqa: E402
from ddmr_lti_controller.scenario import load_scenario  # noqa: E402
from ddmr_lti_controller.tools.plot_run import read_run  # noqa: E402
from ddmr_lti_controller.trajectory import Samples  # noqa: E402
from ddmr_sim.simulator import encoder_phase  # noqa: E402
from helpers import REPO  # noqa: E402
import numpy_oracle as oracle  # noqa: E402
from ros_helpers import START_WAIT, exe, ros_env, run_tool, start, stop_cleanly  # noqa: E402

PROFILES = ("epuck2", "webots_epuck", "paper")
ROBOTS = os.path.join(REPO, "config", "robots")
#: Seconds of the Path each real-time run tracks (a few time constants of each loop). The
#: run must end with its position error below 0.2 x its start offset: the paper's loop
#: (h = 0.4 s) predicts, over the phases [0, h) of its start, at most 0.198 x after 16 s
#: (a run that followed its prediction ended 0.4 mm above that bound) and 0.121 x after 24 s.
RUN_SECONDS = {"epuck2": 12.0, "webots_epuck": 8.0, "paper": 24.0}
#: Largest distance [m] of the driven robot from the offline prediction of its loop. The
#: prediction takes the run's own phase (the stamp of the first command after the Path's
#: start) and the simulator's plant effects; what it cannot know is the real-time timing:
#: ticks a few ms late, an answer that misses a tick on a loaded machine, and for the
#: paper's timer law an odometry 0-20 ms old. Unloaded, the e-puck2 run follows it to
#: 0.5 mm; each tick missed on a loaded machine moves the robot by at most
#: v h = 0.08 m/s x 0.064 s = 5 mm before the contracting loop (spectral radius <= 0.978)
#: takes it back, so 2 cm holds for four missed ticks in a row while a wrong K, model or
#: message would be off by the size of the start offset (5-7 cm) or more.
PREDICTION_BOUND = 0.02
#: The log format reference_received() reads the time of a line from (rcutils' default).
LOG_FORMAT = "[{severity}] [{time}] [{name}]: {message}"
#: The paper profile's timer law: a command acts this long after its odometry [s] in the
#: prediction (0.02 s of the simulator's latency, plus on average half a tick to the
#: timer and half a tick to the next simulator tick).
TIMER_LATENCY = 0.04


def profile_file(profile: str, name: str) -> str:
    return os.path.join(ROBOTS, profile, name)


def parameters(profile: str, node: str) -> dict:
    with open(profile_file(profile, f"{node}.yaml"), encoding="utf-8") as fh:
        return yaml.safe_load(fh)[f"/**/{node}"]["ros__parameters"]


# --------------------------------------------------------------------------- the files

@pytest.mark.parametrize("profile", PROFILES)
def test_the_files_of_a_profile_describe_one_robot(profile):
    sc = load_scenario(profile_file(profile, "scenario.yaml"))
    gains = load_gains(profile_file(profile, "gains.yaml"))
    sim, ctl = parameters(profile, "epuck_sim"), parameters(profile, "lti_controller")
    robot = (sc.robot.wheel_radius, sc.robot.wheel_base, sc.robot.max_wheel_speed)
    for where, params in (("gains", gains.parameters()), ("epuck_sim", sim),
                          ("lti_controller", ctl)):
        assert (params["wheel_radius"], params["wheel_base"], params["max_wheel_speed"]) \
            == robot, where
    assert gains.control_period == sc.control_period == ctl["control_period"] \
        == sim["control_period"]
    assert ctl["gains_file"] == f"package://ddmr_lti_controller/config/robots/{profile}/gains.yaml"
    assert ctl["reference_topic"] is True
    assert sim["initial_pose"] == list(sc.initial_pose)
    assert 0.0 < sim["actuation_latency"] <= sc.control_period  # one loop of the robot
    if profile != "paper":  # the driver's loop is the control period
        assert sim["rate"] == pytest.approx(1.0 / sc.control_period)
        assert ctl["trigger"] == "odom"
    assert ctl["use_stamped"] is sim["use_stamped"] is (profile == "webots_epuck")


@pytest.mark.parametrize("profile", PROFILES)
def test_the_shipped_gains_header_is_what_the_shipped_k_gives(profile):
    """The command that made the file, and its held-out figures, recomputed from K."""
    sc = load_scenario(profile_file(profile, "scenario.yaml"))
    path = profile_file(profile, "gains.yaml")
    gains = load_gains(path)
    with open(path, encoding="utf-8") as fh:
        header = [line[2:].rstrip("\n") for line in fh if line.startswith("# ")]
    made_by = (f"made by: ddmr-synthesize config/robots/{profile}/scenario.yaml -o "
               f"config/robots/{profile}/gains.yaml")
    assert any(h == made_by or h.startswith(made_by + " ") for h in header), header
    spec = sc.ensemble_for()
    assert spec.held_out_trajectories > 0 and spec.random_trajectories > 0
    problem = Problem.from_scenario(sc)
    from ddmr_lti_controller.ensemble import member_trajectories
    names = [name for name, _ in member_trajectories(sc, held_out=True)]
    report = held_out_report(problem, gains.K, spec, member_problems(sc, problem, True), names)
    line = next(h for h in header if h.startswith("ensemble:"))
    assert (f"held-out {report['members']}: mean {report['mean_J']:.6g}, p95 "
            f"{report['p95_J']:.6g}, worst {report['worst_J']:.6g}, "
            f"{report['divergences']} diverged") in line
    assert report["divergences"] == 0
    assert [h[len("held-out trajectory "):] for h in header
            if h.startswith("held-out trajectory ")] == names
    # none of them is one the synthesis trained on
    t = np.linspace(0.0, sc.duration, 7)
    trained = [tr.pose(t) for _, tr in member_trajectories(sc)]
    for _, tr in member_trajectories(sc, held_out=True):
        assert all(np.max(np.abs(tr.pose(t) - p)) > 1e-3 for p in trained)


# ------------------------------------------------------------------- the offline prediction

def predicted_states(profile: str, phase: float, seconds: float) -> tuple:
    """
    Return ``(h, states (N+1, 3))`` of the offline loop the profile's run should drive.

    The shipped K from the simulator's initial pose, the reference ``phase`` [s] ahead of
    the scenario's (sampled every 5 ms), the simulator's latency and encoders.
    """
    sc = load_scenario(profile_file(profile, "scenario.yaml"))
    sim = parameters(profile, "epuck_sim")
    h = sc.control_period
    n = int(round(seconds / h))
    t = np.arange(0.0, seconds + 2 * h, 0.005)
    pose = sc.trajectory.pose(t + phase)
    shifted = Samples(tuple(t), tuple(pose[:, 0]), tuple(pose[:, 1]), tuple(pose[:, 2]))
    pb = Problem.from_scenario(sc.with_changes(trajectory=shifted, duration=n * h,
                                               initial_pose=np.array(sim["initial_pose"])))
    latency = TIMER_LATENCY if parameters(profile, "lti_controller")["trigger"] == "timer" \
        else sim["actuation_latency"]
    counts = float(sim["encoder_resolution"])
    plant = Plant(actuation_latency=np.array([min(latency, h)]),
                  encoder_resolution=np.array([counts]) if counts else None,
                  encoder_phase=encoder_phase(sim.get("seed", 0))[None] if counts else None)
    return h, simulate(pb, load_gains(profile_file(profile, "gains.yaml")).K,
                       plant=plant).states[0]


@pytest.mark.parametrize("profile", PROFILES)
def test_a_profile_tracks_a_path_in_real_time_as_predicted(profile, tmp_path, home, procs):
    """Simulator, controller, reference and recorder as processes from the shipped files."""
    ns = f"/profile_{profile}_{os.getpid()}"
    env = ros_env(home, RCUTILS_CONSOLE_OUTPUT_FORMAT=LOG_FORMAT)
    seconds, start_in = RUN_SECONDS[profile], 3.0
    sim = start(procs, tmp_path, "epuck_sim", "--ros-args", "--params-file",
                profile_file(profile, "epuck_sim.yaml"), "-r", f"__ns:={ns}", env=env)
    ctl = start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                profile_file(profile, "lti_controller.yaml"), "-r", f"__ns:={ns}", env=env)
    sim.wait_for("ready")
    ctl.wait_for("ready")
    run = record_a_path(procs, tmp_path, env, ns, profile, seconds, start_in, (ctl, sim))
    assert "made by: ddmr-synthesize" in run["gains"] and "gain_matrix" in run["gains"]
    reference, driven = run["reference"], run["driven_path"]
    assert reference is not None and driven is not None
    start_s = reference[0, 0]
    # the law tracks from the first odometry after the start that came after the Path did
    # (on a loaded machine discovery may deliver it after its start)
    law_from = max(start_s, reference_received(ctl))
    used = driven[driven[:, 0] >= law_from - 1e-6]  # the poses the law ran on
    assert used.shape[0] >= 0.9 * seconds / load_scenario(
        profile_file(profile, "scenario.yaml")).control_period
    phase = used[0, 0] - start_s
    h, X = predicted_states(profile, phase, seconds)
    t = used[:, 0] - start_s - phase
    inside = t <= seconds
    times = np.arange(X.shape[0]) * h
    px, py = np.interp(t[inside], times, X[:, 0]), np.interp(t[inside], times, X[:, 1])
    deviation = np.hypot(used[inside, 1] - px, used[inside, 2] - py)
    assert np.max(deviation) <= PREDICTION_BOUND, (profile, float(np.max(deviation)))
    offset = np.hypot(*(used[0, 1:3] - reference[0, 1:3]))
    assert offset > 2.5 * PREDICTION_BOUND  # the start is off: a loop that does nothing fails
    final_error = np.hypot(*(used[inside][-1, 1:3] - np.array(
        [np.interp(used[inside][-1, 0], reference[:, 0], reference[:, k]) for k in (1, 2)])))
    assert final_error < 0.2 * offset, (profile, final_error, offset)


def record_a_path(procs, tmp_path, env, ns, profile, seconds, start_in, nodes) -> dict:
    """
    Record the robot of ``ns`` while ``ddmr-reference`` sends the profile's Path.

    ``ddmr-record`` first, then the Path (``seconds`` long, from ``start_in`` s on); the
    recorder is stopped 1.5 s after the Path's last stamp, then the reference and
    ``nodes``, each checked to end cleanly. Returns :func:`read_run` of the bag.
    """
    bag = tmp_path / "run"
    rec = start(procs, tmp_path, "ddmr-record", "-o", bag, "--ros-args", "-r", f"__ns:={ns}",
                env=env)
    rec.wait_for("recording into")
    rec.wait_for("cmd_vel recorded as")
    ref = start(procs, tmp_path, "ddmr-reference", profile_file(profile, "scenario.yaml"),
                "--duration", str(seconds), "--start-in", str(start_in),
                "--ros-args", "-r", f"__ns:={ns}", env=env)
    record_past_the_path(ref, rec)
    for p in (ref,) + tuple(nodes):
        stop_cleanly(p)
    return read_run(str(bag))


def record_past_the_path(ref, rec) -> None:
    """Stop ``rec`` (Ctrl-C) 1.5 s after the last stamp of the Path ``ref`` published."""
    import time
    out = ref.wait_for("published")
    end = float(out.split(" s to ", 1)[1].split(" s", 1)[0])  # the node clock: system time
    deadline = time.monotonic() + (end - time.time()) + 1.5
    assert end - time.time() < 600.0, out
    while time.monotonic() < deadline:
        time.sleep(0.1)
        assert rec.proc.poll() is None, rec.output()[-3000:]
    stop_cleanly(rec)


def reference_received(ctl) -> float:
    """When the controller took its ~/reference [s]: the stamp of the log line that says so."""
    for line in ctl.output().splitlines():
        if "~/reference:" in line and "poses from" in line:
            return float(line.split("[")[2].split("]")[0])
    raise AssertionError(f"the controller never took the Path:\n{ctl.output()[-2000:]}")


@pytest.mark.parametrize("trigger", ["odom", "timer"])
def test_the_controller_survives_a_driver_with_late_jittery_odometry(trigger, tmp_path, home,
                                                                     procs):
    """
    The e-puck2 driver double: odometry every 64 +- 10 ms, each 0-64 ms late.

    The simulator plays it (``odom_period_jitter``, ``odom_delay``), and is checked to: its
    odometry stamps come 54-74 ms apart and arrive 0-64 ms after them. The controller, on
    either trigger, predicts the latest odometry to the instant of each command; the robot
    tracks the e-puck2 circle to within 1 cm once the start offset has decayed (unloaded:
    1.1-1.3 mm on both triggers) and ends within 5 mm of the reference.
    """
    ns = f"/jitter_{trigger}_{os.getpid()}"
    env = ros_env(home, RCUTILS_CONSOLE_OUTPUT_FORMAT=LOG_FORMAT)
    seconds, start_in = 12.0, 4.0
    sim = start(procs, tmp_path, "epuck_sim", "--ros-args", "--params-file",
                profile_file("epuck2", "epuck_sim.yaml"), "-r", f"__ns:={ns}",
                "-p", "odom_period_jitter:=0.01", "-p", "odom_delay:=[0.0, 0.064]", env=env)
    ctl = start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                profile_file("epuck2", "lti_controller.yaml"), "-r", f"__ns:={ns}",
                "-p", f"trigger:={trigger}", env=env)
    sim.wait_for("ready")
    ctl.wait_for("ready")
    run = record_a_path(procs, tmp_path, env, ns, "epuck2", seconds, start_in, (ctl, sim))
    stamps = run["odom"][:, 0] + run["odom_start"]
    gaps = np.diff(stamps)
    assert 0.054 - 1e-3 <= np.median(gaps) <= 0.074 + 1e-3 and np.ptp(gaps) > 0.01, gaps
    late = run["odom_received"] - stamps
    # really late (the simulator's stamps follow the steady clock, the recorder's the system
    # clock: a few ms apart at most)
    assert np.min(late) >= -0.005 and np.percentile(late, 90) > 0.03, late
    error = run["odometry_error"]
    settled = error[:, 0] >= max(0.0, reference_received(ctl) - run["reference"][0, 0]) + 6.0
    assert settled.sum() > 40
    assert np.max(error[settled, 1]) < 0.01, np.max(error[settled, 1])
    assert error[-1, 1] < 0.005, error[-1, 1]


# ---------------------------------------------------------------------- recording

def test_a_recorded_lockstep_run_is_the_offline_rollout(ros_context, tmp_path, home, procs):
    """
    The e-puck2 profile in lockstep on its scenario, recorded by ``ddmr-record``.

    Read back with the rosbags reader, the bag holds the offline rollout of that loop (the
    one-loop latency and the 1000-count encoders of the profile's simulator): each
    odometry message is the encoders' pose the offline law saw, each command the twist of
    the offline wheel speeds, to 1e-6; the reference, the tracking error and the gains
    with their header are there; ``ddmr-plot`` draws it.
    """
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from ddmr_lti_controller import step_model as sm
    from ros_helpers import spin_until

    profile = "epuck2"
    ns = f"/record_{os.getpid()}"
    env = ros_env(home)
    # nine times the profile's horizon (4500 steps, some 15 s): the loop runs as fast as it
    # can, and a participant that joins the running loop can be found seconds late (its
    # first announcements lost on a busy loopback): the recorder then misses the first
    # steps (a quarter of the run at most is asserted)
    with open(profile_file(profile, "scenario.yaml"), encoding="utf-8") as fh:
        text = fh.read()
    assert "\nduration: 32.0\n" in text
    scenario = str(tmp_path / "epuck2_long.yaml")
    with open(scenario, "w", encoding="utf-8") as fh:
        fh.write(text.replace("\nduration: 32.0\n", "\nduration: 288.0\n"))
    sc = load_scenario(scenario)
    h, N = sc.control_period, sc.n_steps
    bag = tmp_path / "lockstep"
    sim = start(procs, tmp_path, "epuck_sim", "--ros-args", "--params-file",
                profile_file(profile, "epuck_sim.yaml"), "-r", f"__ns:={ns}",
                "-p", "lockstep:=true", "-p", "use_stamped:=true", env=env)
    sim.wait_for("ready")
    rec = start(procs, tmp_path, "ddmr-record", "-o", bag, "--cmd-type", "stamped",
                "--ros-args", "-r", f"__ns:={ns}", env=env)
    # the simulator re-publishes its first odometry until a command comes: the recorder has
    # found it before the controller that starts the loop exists
    rec.wait_for(f"first message on {ns}/odom")
    probe = rclpy.create_node("record_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)
    last = [-1]

    def on_odom(msg):
        last[0] = max(last[0], round((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                                     / (h * 1e9)))

    probe.create_subscription(Odometry, f"{ns}/odom", on_odom,
                              QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    try:
        ctl = start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                    profile_file(profile, "lti_controller.yaml"), "-r", f"__ns:={ns}",
                    "-p", "use_stamped:=true", "-p", "reference_topic:=false",
                    "-p", f"scenario_file:={scenario}", env=env)
        assert spin_until(executor, lambda: last[0] > N, START_WAIT + 180.0), last[0]
    finally:
        executor.remove_node(probe)
        probe.destroy_node()
        executor.shutdown()
    stop_cleanly(ctl)
    stop_cleanly(sim)
    stop_cleanly(rec)
    run = read_run(str(bag))
    odom = run["odom"]
    stamp = odom[:, 0] + run["odom_start"]
    k = np.round(stamp / h).astype(int)
    assert np.all(np.abs(stamp - k * h) < 1e-6)
    keep = k < N
    # the loop runs as fast as it can: steps the recorder missed while it found a publisher
    assert keep.sum() > N // 4, keep.sum()
    gains = load_gains(profile_file(profile, "gains.yaml"))
    pb = Problem.from_scenario(sc)
    ro = simulate(pb, gains.K, plant=Plant(actuation_latency=np.array([h]),
                                           encoder_resolution=np.array([1000.0]),
                                           encoder_phase=encoder_phase(0)[None]))
    seen = ro.observed[0]  # the encoders' odometry the law saw, the simulator's odometry
    np.testing.assert_allclose(odom[keep, 1:3], seen[k[keep], :2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(oracle.wrap_angle(odom[keep, 3] - seen[k[keep], 2]), 0.0,
                               atol=1e-6)
    cmd = run["cmd"]
    kc = np.round(cmd[:, 1] / h).astype(int)
    on = (kc >= 0) & (kc < N)
    assert on.sum() > N // 4
    r, base = gains.robot.wheel_radius, gains.robot.wheel_base
    twist = np.array([sm.wheels_to_twist(u[0], u[1], r, base) for u in ro.inputs[0]])
    np.testing.assert_allclose(cmd[on, 2:4], twist[kc[on]], rtol=0, atol=1e-9)
    # the tracking error, one per command, in order: each is an offline |o_k - r_k| (their
    # spacing is ~1e-5 m, far above the 1e-9 asked), and they come in the order of k
    err = run["tracking_error"][:, 1]
    assert err.size > N // 4
    offline = np.hypot(*(seen[:, :2] - pb.reference[:N, :2]).T)
    within = err[: N // 4]
    nearest = np.array([int(np.argmin(np.abs(offline - e))) for e in within])
    np.testing.assert_allclose(within, offline[nearest], rtol=0, atol=1e-9)
    # in order (the initial odometry, re-published until the first command arrives, may be
    # answered more than once), and most of them distinct steps
    assert np.all(np.diff(nearest) >= 0), nearest
    assert np.unique(nearest).size > N // 8, np.unique(nearest).size
    assert "gain_matrix" in run["gains"] and "made by: ddmr-synthesize" in run["gains"]
    desired = run["reference"]  # the scenario's trajectory from the first odometry's stamp
    assert desired is not None and desired[-1, 0] - desired[0, 0] == pytest.approx(sc.duration)
    np.testing.assert_allclose(desired[:, 1:3],
                               sc.trajectory.pose(desired[:, 0] - desired[0, 0])[:, :2],
                               rtol=0, atol=1e-9)
    png = tmp_path / "run.png"
    plotted = run_tool([exe("ddmr-plot"), bag, "-o", png], env)
    assert plotted.returncode == 0, plotted.stderr
    assert png.stat().st_size > 10_000


# ------------------------------------------------------------------------- bad input

def test_the_recorder_refuses_a_bag_it_cannot_write_and_the_plotter_a_non_bag(tmp_path, home):
    env = ros_env(home)
    existing = tmp_path / "exists"
    existing.mkdir()
    for target, says in ((tmp_path / "no" / "such" / "folder" / "run", "does not exist"),
                         (existing, "exists")):
        got = run_tool([exe("ddmr-record"), "-o", target, "--duration", "1"], env)
        assert got.returncode == 2 and says in got.stderr, got.stderr
        assert not os.path.exists(str(target) + ".partial")
    locked = tmp_path / "locked"
    locked.mkdir()
    os.chmod(locked, 0o500)
    try:
        if not os.access(locked, os.W_OK):  # (root writes anywhere)
            got = run_tool([exe("ddmr-record"), "-o", locked / "run", "--duration", "1"], env)
            assert got.returncode == 2 and "not writable" in got.stderr, got.stderr
    finally:
        os.chmod(locked, 0o700)
    not_a_bag = tmp_path / "notes.mcap"
    not_a_bag.write_text("hello")
    for target in (not_a_bag, existing, tmp_path / "missing"):
        got = run_tool([exe("ddmr-plot"), target, "-o", tmp_path / "x.png"], env)
        assert got.returncode == 2 and "ddmr-plot:" in got.stderr, got.stderr
        assert not (tmp_path / "x.png").exists()


def test_a_profile_controller_refuses_the_gains_of_another_robot(tmp_path, home, procs):
    """The e-puck2's controller file with the Webots gains: no start, both values named."""
    ns = f"/wrong_gains_{os.getpid()}"
    ctl = start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                profile_file("epuck2", "lti_controller.yaml"), "-r", f"__ns:={ns}", "-p",
                "gains_file:=package://ddmr_lti_controller/config/robots/webots_epuck/gains.yaml",
                env=ros_env(home))
    assert ctl.proc.wait(timeout=START_WAIT) == 2
    out = ctl.output()
    assert "wheel_base" in out and "0.05694" in out and "0.05685" in out, out[-2000:]
