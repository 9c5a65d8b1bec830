"""
Real-time timing margin: many robot pairs on this machine, with and without the keep-alive.

``--robots`` (default 10) pairs of ``epuck_sim`` + ``lti_controller`` processes, each pair
in its own namespace, beside ``--hogs`` (default 2) busy-loop processes that keep both
cores loaded, started from the shipped parameter files (real-time simulator at
50 Hz with ``cmd_timeout`` 0.5 s, controller on ``trigger: timer`` at 0.4 s), run for
``--seconds`` (default 30) of wall time, twice in one run:

- ``keepalive``: the shipped ``cmd_keepalive_period`` 0.1 s (the command in force is
  re-published between two control updates);
- ``no_keepalive``: ``-p cmd_keepalive_period:=0.0`` (one message per control period, as
  before the keep-alive existed).

A probe in this process records the arrival time of every ``cmd_vel`` message of every
robot. Reported per configuration: the largest gap between two commands of one robot
(probe clock; it includes the probe's own scheduling delay), how many gaps exceeded the
simulator's ``cmd_timeout``, how many times a simulator actually stopped its robot
(its "commands are stale" warning), and the late ticks the simulators reported. The
ratio of the worst gaps compares the two in one run.

Writes ``bench/results/realtime.json``.

``python -m bench.bench_realtime [--robots 10] [--seconds 30] [--hogs 2]``
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller.ros.run import default_sigint

BIN = os.path.dirname(sys.executable)
PARAMS = os.path.join(_common.ROOT, "config", "params")
CMD_TIMEOUT = 0.5  # [s] the shipped epuck_sim cmd_timeout
WAIT = 120.0       # [s] bound for the processes to start and match


def start(argv, env, log):
    """Start a node as a terminal would (SIGINT at its default even in a background job)."""
    return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True, preexec_fn=default_sigint)


def stop(procs):
    """SIGINT to every node at once, then SIGKILL what has not ended 30 s later."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 30.0
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def run(config: str, robots: int, seconds: float, home: str, tag: str) -> dict:
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    env = dict(os.environ, HOME=home, ROS_HOME=os.path.join(home, ".ros"), PYTHONUNBUFFERED="1",
               RCUTILS_LOGGING_BUFFERED_STREAM="0")
    extra = ["-p", "cmd_keepalive_period:=0.0"] if config == "no_keepalive" else []
    names = [f"/rt_{tag}_{config}_{i}" for i in range(robots)]
    logs = {ns: (tempfile.TemporaryFile(), tempfile.TemporaryFile()) for ns in names}
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    probe = rclpy.create_node("realtime_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    arrivals = {ns: [] for ns in names}
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    for ns in names:
        probe.create_subscription(Twist, f"{ns}/cmd_vel",
                                  lambda _m, ns=ns: arrivals[ns].append(time.perf_counter()), qos)
    procs = []
    try:
        for i, ns in enumerate(names):
            sim_log, ctrl_log = logs[ns]
            procs.append(start([os.path.join(BIN, "epuck_sim"), "--ros-args", "--params-file",
                                os.path.join(PARAMS, "epuck_sim.yaml"), "-r", f"__ns:={ns}",
                                "-p", f"initial_pose:=[-1.5, {0.1 * i!r}, 0.0]"], env, sim_log))
            procs.append(start([os.path.join(BIN, "lti_controller"), "--ros-args", "--params-file",
                                os.path.join(PARAMS, "lti_controller.yaml"), "-r", f"__ns:={ns}",
                                *extra], env, ctrl_log))
        deadline = time.monotonic() + WAIT
        while not all(len(a) >= 3 for a in arrivals.values()):
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise RuntimeError(f"{config}: the robots did not all start "
                                   f"({sum(len(a) >= 3 for a in arrivals.values())}/{robots})")
            executor.spin_once(timeout_sec=0.05)
        for a in arrivals.values():
            a.clear()
        window = {ns: (logs[ns][0].tell(),) for ns in names}  # simulator output before the window
        t0 = time.perf_counter()
        load0 = os.getloadavg()[0]
        while time.perf_counter() - t0 < seconds:
            executor.spin_once(timeout_sec=0.05)
        load1 = os.getloadavg()[0]
        window = {ns: (window[ns][0], logs[ns][0].tell()) for ns in names}  # ... and after it
    finally:
        stop(procs)
        executor.remove_node(probe)
        probe.destroy_node()
        executor.shutdown()
        context.try_shutdown()
    gaps = {ns: np.diff(np.asarray(a)) for ns, a in arrivals.items()}
    stale, late = {}, {}
    for ns, (sim_log, ctrl_log) in logs.items():
        begin, end = window[ns]  # only what the simulator said during the measured window
        sim_log.seek(begin)
        text = sim_log.read(end - begin).decode(errors="replace")
        stale[ns] = text.count("commands are stale")
        late[ns] = text.count("real-time tick")  # throttled: at most one warning per 5 s
        sim_log.close()
        ctrl_log.close()
    worst = {ns: float(g.max()) if g.size else float("nan") for ns, g in gaps.items()}
    all_gaps = np.concatenate([g for g in gaps.values() if g.size])
    return {"config": config, "robots": robots, "seconds": seconds,
            "commands_received": int(sum(len(a) for a in arrivals.values())),
            "gap_max_s": float(np.max(all_gaps)), "gap_p99_s": float(np.percentile(all_gaps, 99)),
            "gap_p50_s": float(np.percentile(all_gaps, 50)),
            "gaps_over_cmd_timeout": int(np.sum(all_gaps > CMD_TIMEOUT)),
            "robots_with_gap_over_cmd_timeout": int(sum(v > CMD_TIMEOUT for v in worst.values())),
            "simulator_stops": int(sum(stale.values())),
            "robots_stopped": int(sum(v > 0 for v in stale.values())),
            "late_tick_warnings": int(sum(late.values())),
            "worst_gap_per_robot_s": worst, "load_average_1min": [load0, load1]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="Timing margin of many real-time robot pairs.")
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--hogs", type=int, default=2,
                    help="busy-loop processes beside the robots (default 2: both cores loaded)")
    args = ap.parse_args(argv)
    print(f"machine: {_common.machine()}, ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}")
    with tempfile.TemporaryDirectory(prefix="bench_rt_") as home:
        gains = os.path.join(home, ".ros", "ddmr_lti_controller", "epuck_line_gains.yaml")
        subprocess.run([os.path.join(BIN, "ddmr-synthesize"),
                        os.path.join(_common.SCENARIOS, "epuck_line.yaml"), "-o", gains,
                        "--quiet"],
                       check=True, stdout=subprocess.DEVNULL)
        hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                for _ in range(args.hogs)]
        try:
            results = [run(c, args.robots, args.seconds, home, str(os.getpid()))
                       for c in ("keepalive", "no_keepalive")]
        finally:
            for hog in hogs:
                hog.kill()
                hog.wait()
    for r in results:
        print(f"{r['config']:13s}: {r['robots']} pairs for {r['seconds']:g} s, "
              f"{r['commands_received']} commands; "
              f"gap between commands p50 {r['gap_p50_s'] * 1e3:.0f} ms, "
              f"p99 {r['gap_p99_s'] * 1e3:.0f} ms, max {r['gap_max_s'] * 1e3:.0f} ms; "
              f"{r['gaps_over_cmd_timeout']} gap(s) > cmd_timeout {CMD_TIMEOUT} s on "
              f"{r['robots_with_gap_over_cmd_timeout']} robot(s); simulators stopped "
              f"{r['simulator_stops']} time(s) ({r['robots_stopped']} robot(s)); "
              f"late-tick warnings {r['late_tick_warnings']}; "
              f"load {r['load_average_1min'][1]:.1f}")
    ka, nk = results
    ratio = nk["gap_max_s"] / ka["gap_max_s"]
    print(f"worst gap without / with the keep-alive: {ratio:.2f}x; margin to cmd_timeout with it: "
          f"{(CMD_TIMEOUT - ka['gap_max_s']) * 1e3:.0f} ms, without: "
          f"{(CMD_TIMEOUT - nk['gap_max_s']) * 1e3:.0f} ms")
    out = {"machine": _common.machine(), "cmd_timeout_s": CMD_TIMEOUT, "busy_loops": args.hogs,
           "results": results,
           "worst_gap_ratio_without_over_with": ratio}
    print("wrote", _common.write_json("realtime.json", out))
    return out


if __name__ == "__main__":
    main()
