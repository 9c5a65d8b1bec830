"""
Hostile input: what a client on the domain can do to the nodes, measured under load.

Every node runs as its own process from its shipped parameter file (as ``ros2 run`` starts
it); the hostile client is this process, or flooder processes it starts. Four attacks:

1. **Paths** into ``lti_controller`` (``reference_topic``, the shipped real-time timer
   trigger, odometry at 50 Hz from a monitor process): a 100,000-pose Path, a 100,001-pose
   one (over ``max_reference_poses``, refused by its pose count) and a 1,000,000-pose one
   (80 MB, refused by its size). Measured: the time from publish to the controller's log
   line that took or refused it (the log's own stamp, the same system clock), and the
   longest gap between two ``cmd_vel`` messages around it (the command period is 0.4 s
   with a keep-alive every 0.1 s, so 0.1 s is the gap of an undisturbed loop).
2. **cmd_vel flood** into ``epuck_sim`` (real time, 50 Hz): FLOODERS processes publish a
   serialised Twist as fast as they can for FLOOD_S seconds; measured: the rate they
   reached and the longest gap between two odometry messages (by the simulator's stamps
   and by receipt here), against the same window without a flood.
3. **50 simultaneous ``~/synthesize`` calls** (50 clients with the default QoS, one call
   each, sent at once) to ``gain_synthesis`` on a short scenario (16 starts): the time
   until the last answer, and how many answers.
4. **A parameter request stream** (SetParameters of ``kanayama_gains`` at 1,000/s from one
   client, then GetParameters) into ``lti_controller``: answered / sent, the sustained
   answer rate, and the longest ``cmd_vel`` gap meanwhile.

Writes ``bench/results/hostile.json`` and ``hostile.md``. Goals (issue "One message must
not stop a robot"): 100,000 poses taken in < 1 s with no command gap > 0.2 s; a Path over
the limit refused in < 0.1 s before deserialisation; no odometry gap > 0.1 s under a
60,000 msg/s flood; 50 simultaneous calls answered within 2 s.

``python -m bench.bench_hostile [--quick]``
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from bench.bench_load import process_cpu_s, stop_process
from ddmr_lti_controller.constants import NS_PER_S
from ddmr_lti_controller.ros.run import default_sigint

BIN = os.path.dirname(sys.executable)
PARAMS = os.path.join(_common.ROOT, "config", "params")
WAIT = 60.0  # bound [s] of every wait
FLOODERS = 3
FLOOD_S = 5.0
LOG_STAMP = re.compile(r"\[(\d+)\.(\d+)\] \[[^\]]+\]: (.*)")

FLOODER = """
import os, sys, time
import rclpy
from geometry_msgs.msg import Twist
from ddmr_lti_controller.ros.qos import reliable_qos
rclpy.init()
node = rclpy.create_node("flooder")
pub = node.create_publisher(Twist, sys.argv[1], reliable_qos())
from rclpy.serialization import serialize_message
msg = Twist(); msg.linear.x = 0.01
msg = serialize_message(msg)  # published as bytes: no conversion per message
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.01)
print("ready", flush=True)
sys.stdin.readline()
raw = pub._Publisher__publisher.publish_raw  # rclpy's own call, without its per-call checks
sent, end = 0, time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    for _ in range(100):
        raw(msg)
    sent += 100
print(sent, flush=True)
node.destroy_node()
rclpy.shutdown()
"""


class Process:
    """A node process with its output in a temporary file."""

    def __init__(self, argv, tag: str, stdin=None):
        self.log = tempfile.NamedTemporaryFile(prefix=f"hostile_{tag}_", suffix=".log",
                                               delete=False)
        self.proc = subprocess.Popen(argv, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=stdin, env=dict(os.environ, PYTHONUNBUFFERED="1",
                                                           RCUTILS_LOGGING_BUFFERED_STREAM="0"),
                                     preexec_fn=default_sigint)

    def output(self) -> str:
        with open(self.log.name, encoding="utf-8", errors="replace") as fh:
            return fh.read()

    def wait_for(self, text: str, timeout: float = WAIT) -> str:
        deadline = time.monotonic() + timeout
        while text not in self.output():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"no {text!r}:\n{self.output()[-2000:]}")
            time.sleep(0.01)
        return self.output()

    def log_stamp_ns(self, text: str, timeout: float = WAIT):
        """ROS-clock stamp [ns] of the first log line that contains ``text``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.output().splitlines():
                m = LOG_STAMP.search(line)
                if m and text in m.group(3):
                    return int(m.group(1)) * NS_PER_S + int(m.group(2).ljust(9, "0")[:9])
            time.sleep(0.005)
        raise RuntimeError(f"no log line with {text!r}:\n{self.output()[-2000:]}")

    def stop(self):
        stop_process(self.proc)
        os.unlink(self.log.name)


def node_process(name: str, ns: str, *overrides, tag: str = "") -> Process:
    argv = [os.path.join(BIN, name), "--ros-args", "--params-file",
            os.path.join(PARAMS, f"{name}.yaml"), "-r", f"__ns:={ns}"]
    for value in overrides:
        argv += ["-p", value]
    p = Process(argv, tag or name)
    p.wait_for("ready")
    return p


def max_gap(times, start: float, end: float) -> float:
    """Longest interval [s] between consecutive times in [start, end] (edges included)."""
    t = np.asarray([x for x in times if start <= x <= end], float)
    if t.size == 0:
        return end - start
    return float(np.max(np.diff(np.concatenate([[start], t, [end]]))))


MONITOR = """
import json, sys, threading, time
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from ddmr_lti_controller.ros import conversions as cv
from ddmr_lti_controller.ros.qos import reliable_qos
ns, pose = sys.argv[1], tuple(float(v) for v in sys.argv[2:5])
rclpy.init()
node = rclpy.create_node("hostile_monitor")
times = []
node.create_subscription(Twist, ns + "/cmd_vel", lambda m: times.append(time.monotonic()),
                         reliable_qos(100))
pub = node.create_publisher(Odometry, ns + "/odom", reliable_qos())
clock = node.get_clock()
node.create_timer(0.02, lambda: pub.publish(cv.odometry_msg(pose, clock.now().nanoseconds)))
executor = SingleThreadedExecutor()
executor.add_node(node)
running = threading.Event()
running.set()
def spin():
    while running.is_set():
        executor.spin_once(timeout_sec=0.005)
spinner = threading.Thread(target=spin)
spinner.start()
print("ready", flush=True)
for line in sys.stdin:  # "times": the receipt times so far, one JSON line
    print(json.dumps(list(times)), flush=True)
running.clear()
spinner.join()
executor.shutdown()
node.destroy_node()
rclpy.try_shutdown()
"""


class Monitor:
    """
    The robot's side of a controller, in a process of its own.

    Publishes odometry at 50 Hz (a fixed pose, stamped with the node clock) and records
    the receipt times (``time.monotonic()``, the system's one monotonic clock) of the
    controller's ``cmd_vel``. A process, not a thread of the bench: the hostile client's
    own work here (rclpy holds the GIL while it publishes or takes a large message)
    would otherwise pause the monitor and count as the controller's gap.
    """

    def __init__(self, ns: str, pose=(0.2, -0.1, 0.3)):
        self._proc = subprocess.Popen(
            [sys.executable, "-c", MONITOR, ns, *(repr(v) for v in pose)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"), preexec_fn=default_sigint)
        if self._proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the monitor did not start")

    @property
    def cmd_times(self) -> list:
        """Receipt times [s] of every ``cmd_vel`` so far."""
        self._proc.stdin.write("times\n")
        self._proc.stdin.flush()
        return json.loads(self._proc.stdout.readline())

    def wait_for_commands(self, n: int = 10) -> None:
        deadline = time.monotonic() + WAIT
        while len(self.cmd_times) < n:
            if time.monotonic() > deadline:
                raise RuntimeError("no commands from the controller")
            time.sleep(0.01)

    def max_gap(self, start: float, end: float) -> float:
        return max_gap(self.cmd_times, start, end)

    def close(self) -> None:
        self._proc.stdin.close()
        try:
            self._proc.wait(timeout=WAIT)
        except subprocess.TimeoutExpired:
            stop_process(self._proc)


# ------------------------------------------------------------------------- 1. Paths

def tracking_gains(folder: str) -> str:
    from ddmr_lti_controller import kanayama as kan
    from ddmr_lti_controller.features import Features
    from ddmr_lti_controller.gains import Gains, write_gains
    from ddmr_lti_controller.model import RobotParams

    path = os.path.join(folder, "tracking_gains.yaml")
    robot = RobotParams()
    K = kan.kanayama_gain_matrix([1.4, 450.0, 29.7], robot)
    write_gains(path, Gains(K, Features("tracking_error_kanayama"), "clip", robot, 0.4, "arc"))
    return path


def path_bytes(n: int, t0_ns: int, distinct: bool = True) -> bytes:
    """Return a straight Path of ``n`` poses (0.02 m/s along x, 0.1 s apart), serialised."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import serialize_message

    from ddmr_lti_controller.ros import conversions as cv

    msg = Path()
    msg.header.frame_id = "odom"
    msg.header.stamp = cv.ns_to_stamp(t0_ns)
    if distinct:
        poses = []
        for k in range(n):
            ps = PoseStamped()
            ps.header.stamp = cv.ns_to_stamp(t0_ns + k * 100_000_000)
            ps.pose.position.x = 0.002 * k
            ps.pose.orientation.w = 1.0
            poses.append(ps)
        msg.poses = poses
    else:  # one pose repeated: only its size matters (refused before it is read)
        ps = PoseStamped()
        ps.header.frame_id = "odom"
        ps.pose.orientation.w = 1.0
        msg.poses = [ps] * n
    return serialize_message(msg)


def bench_paths(ctx, tmp: str, n_taken: int) -> dict:
    import rclpy
    from nav_msgs.msg import Path
    from rclpy.executors import SingleThreadedExecutor

    from ddmr_lti_controller.ros.qos import latched_qos

    ns = f"/bench_hostile_path_{os.getpid()}"
    cases = [("taken", n_taken, True, f"~/reference: {n_taken} poses"),
             ("over the pose limit", n_taken + 1, True, "more than max_poses"),
             ("over the size limit (10x)", 10 * n_taken, False,
              "more than a Path of max_reference_poses")]
    t0_ns = time.time_ns() + 60 * NS_PER_S  # the Paths start within the next minute
    data = {label: path_bytes(n, t0_ns, distinct) for label, n, distinct, _ in cases}
    ctrl = node_process("lti_controller", ns, f"gains_file:={tracking_gains(tmp)}",
                        "reference_topic:=true", f"max_reference_poses:={n_taken}")
    monitor = Monitor(ns)
    node = rclpy.create_node("hostile_path_client", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    path_pub = node.create_publisher(Path, f"{ns}/lti_controller/reference", latched_qos())
    # the same bytes to a raw reader of this process: how long DDS itself takes to deliver
    delivered: list = []
    if os.environ.get("BENCH_HOSTILE_NO_RAW_READER") is None:
        node.create_subscription(Path, f"{ns}/lti_controller/reference",
                                 lambda b: delivered.append(time.monotonic()), latched_qos(),
                                 raw=True)
    clock = node.get_clock()
    deadline = time.monotonic() + WAIT
    while path_pub.get_subscription_count() < 2:
        if time.monotonic() > deadline:
            raise RuntimeError("no match:\n" + ctrl.output()[-2000:])
        executor.spin_once(timeout_sec=0.01)
    monitor.wait_for_commands()
    time.sleep(2.0)
    baseline = monitor.max_gap(time.monotonic() - 1.5, time.monotonic())
    rows = []
    for label, n, _, text in cases:
        time.sleep(1.0)
        seen = len(delivered)
        t_pub_mono, t_pub_ns = time.monotonic(), clock.now().nanoseconds
        path_pub.publish(data[label])
        end = time.monotonic() + WAIT
        while len(delivered) == seen and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.002)
        delivery = delivered[-1] - t_pub_mono if len(delivered) > seen else None
        stamp_ns = ctrl.log_stamp_ns(text)
        time.sleep(1.0)
        gap = monitor.max_gap(t_pub_mono - 0.5, time.monotonic())
        row = {"case": label, "poses": n, "bytes": len(data[label]),
               "publish_to_log_s": (stamp_ns - t_pub_ns) / 1e9, "dds_delivery_s": delivery,
               "max_command_gap_s": gap}
        rows.append(row)
        print(f"paths: {label:26s} {n:>9,} poses {len(data[label]) / 1e6:6.2f} MB: "
              f"{row['publish_to_log_s']:.3f} s to the log line (DDS delivery to a raw reader "
              f"here {delivery:.3f} s), longest cmd_vel gap {gap:.3f} s", flush=True)
    cpu = process_cpu_s(ctrl.proc.pid)
    holds = ctrl.output().count("no valid odometry for more than")
    monitor.close()
    executor.remove_node(node)
    node.destroy_node()
    executor.shutdown()
    ctrl.stop()
    return {"rows": rows, "baseline_max_command_gap_s": baseline, "controller_cpu_s": cpu,
            "odometry_timeouts": holds}


# ------------------------------------------------------------------------- 2. flood

def bench_flood(ctx, seconds: float, flooders: int) -> dict:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor

    from ddmr_lti_controller.ros.qos import reliable_qos

    ns = f"/bench_hostile_flood_{os.getpid()}"
    sim = node_process("epuck_sim", ns)
    node = rclpy.create_node("hostile_flood_monitor", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    odom: list = []  # (receipt time.monotonic() [s], stamp [s]) of every odometry message
    node.create_subscription(Odometry, f"{ns}/odom", lambda m: odom.append(
        (time.monotonic(), m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)),
        reliable_qos(1000))
    spinning = threading.Event()
    spinning.set()

    def spin() -> None:  # the monitor never pauses, whatever the main thread does
        while spinning.is_set():
            executor.spin_once(timeout_sec=0.005)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    def window(t0: float, t1: float) -> dict:
        """Odometry in [t0, t1] (receipt times): rate, longest gap by stamp and by receipt."""
        got = [(r, s) for r, s in list(odom) if t0 <= r <= t1]
        stamps = np.array([s for _, s in got])
        return {"odom_rate_hz": len(got) / (t1 - t0),
                "max_odom_gap_s": float(np.max(np.diff(stamps))) if stamps.size > 1 else None,
                "max_receipt_gap_s": max_gap([r for r, _ in got], t0, t1)}

    time.sleep(2.0)
    t0 = time.monotonic()
    time.sleep(seconds)
    quiet = window(t0, time.monotonic())
    procs = [Process([sys.executable, "-c", FLOODER, f"{ns}/cmd_vel", str(seconds)],
                     f"flooder{i}", stdin=subprocess.PIPE) for i in range(flooders)]
    for p in procs:
        p.wait_for("ready")
    cpu0 = process_cpu_s(sim.proc.pid)
    for p in procs:
        p.proc.stdin.write(b"go\n")
        p.proc.stdin.flush()
    t0 = time.monotonic()
    time.sleep(seconds)
    t1 = time.monotonic()
    cpu1 = process_cpu_s(sim.proc.pid)
    sent = 0
    for p in procs:
        p.proc.wait(timeout=WAIT)
        sent += int(p.output().split()[-1])
        os.unlink(p.log.name)
    flooded = dict(window(t0, t1), flood_rate_msg_s=sent / seconds, flooders=flooders,
                   sim_cpu_share=None if cpu0 is None else (cpu1 - cpu0) / (t1 - t0))
    print(f"flood: {sent / seconds:,.0f} Twist/s from {flooders} processes: longest odometry gap "
          f"{flooded['max_odom_gap_s'] * 1e3:.1f} ms by stamp, "
          f"{flooded['max_receipt_gap_s'] * 1e3:.1f} ms by receipt "
          f"({flooded['odom_rate_hz']:.1f} Hz); without a flood "
          f"{quiet['max_odom_gap_s'] * 1e3:.1f} ms, {quiet['max_receipt_gap_s'] * 1e3:.1f} ms "
          f"({quiet['odom_rate_hz']:.1f} Hz)", flush=True)
    spinning.clear()
    spinner.join(timeout=WAIT)
    executor.remove_node(node)
    node.destroy_node()
    executor.shutdown()
    sim.stop()
    return {"quiet": quiet, "flooded": flooded}


# ------------------------------------------------------------------------- 3. synthesize

def bench_synthesize(ctx, tmp: str, callers: int) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    import yaml

    with open(os.path.join(_common.SCENARIOS, "epuck_line.yaml"), encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    doc.setdefault("synthesis", {})["n_starts"] = 16  # the paper scenario, 16 starts
    scenario = os.path.join(tmp, "scenario.yaml")
    with open(scenario, "w", encoding="utf-8") as fh:
        yaml.safe_dump(doc, fh)
    from ddmr_lti_controller.features import Features
    from ddmr_lti_controller.gains import Gains, write_gains
    from ddmr_lti_controller.model import RobotParams

    gains = os.path.join(tmp, "gains.yaml")  # the controller that the synthesis notifies
    write_gains(gains, Gains(np.array([[-1.0, 0.5, -0.3], [-0.8, 0.4, 0.6]]), Features(),
                             "clip", RobotParams(), 0.4))
    ns = f"/bench_hostile_synth_{os.getpid()}"
    ctrl = node_process("lti_controller", ns, f"gains_file:={gains}")
    synth = node_process("gain_synthesis", ns, f"scenario_file:={scenario}",
                         f"gains_file:={gains}")
    node = rclpy.create_node("hostile_synth_client", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    clients = [node.create_client(Trigger, f"{ns}/gain_synthesis/synthesize")
               for _ in range(callers)]
    deadline = time.monotonic() + WAIT
    while not all(c.service_is_ready() for c in clients) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    t0 = time.monotonic()
    futures = [c.call_async(Trigger.Request()) for c in clients]
    done_at: dict = {}
    deadline = t0 + WAIT
    while len(done_at) < callers and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.002)
        for i, f in enumerate(futures):
            if f.done() and i not in done_at:
                done_at[i] = time.monotonic() - t0
    replies = [f.result() for f in futures if f.done()]
    out = {"callers": callers, "answered": len(replies),
           "succeeded": sum(r.success for r in replies),
           "busy": sum((not r.success) and r.message == "busy" for r in replies),
           "last_answer_s": max(done_at.values()) if done_at else None,
           "last_busy_answer_s": max((done_at[i] for i, f in enumerate(futures)
                                      if i in done_at and not f.result().success), default=None)}
    print(f"synthesize: {out['answered']} of {callers} answered ({out['succeeded']} synthesised, "
          f"{out['busy']} busy); last answer after {out['last_answer_s']:.3f} s, last busy after "
          f"{out['last_busy_answer_s']:.3f} s", flush=True)
    out["reloaded"] = "reloaded" in synth.output()
    executor.remove_node(node)
    node.destroy_node()
    executor.shutdown()
    synth.stop()
    ctrl.stop()
    return out


# ------------------------------------------------------------------------- 4. parameters

def bench_parameters(ctx, rate: float, seconds: float) -> dict:
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile

    ns = f"/bench_hostile_params_{os.getpid()}"
    ctrl = node_process("lti_controller", ns, "gains_file:=''",
                        "gain_matrix:=[-1.0, 0.5, -0.3, -0.8, 0.4, 0.6]")
    monitor = Monitor(ns)
    node = rclpy.create_node("hostile_param_client", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    monitor.wait_for_commands()
    results = {}
    for kind, srv, request in (
            ("set", SetParameters, SetParameters.Request(parameters=[Parameter(
                name="kanayama_gains", value=ParameterValue(type=8, double_array_value=[
                    1.4, 450.0, 29.7]))])),
            ("get", GetParameters, GetParameters.Request(names=["kanayama_gains"]))):
        # a deep reply queue: a reply the client itself drops is not the node's loss
        client = node.create_client(srv, f"{ns}/lti_controller/{kind}_parameters",
                                    qos_profile=QoSProfile(depth=10_000))
        deadline = time.monotonic() + WAIT
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise RuntimeError("no service:\n" + ctrl.output()[-2000:])
            executor.spin_once(timeout_sec=0.01)
        time.sleep(1.0)
        futures, n, answers = [], int(rate * seconds), []
        holds0 = ctrl.output().count("no valid odometry for more than")
        t0 = time.monotonic()
        for i in range(n):  # request i is due at t0 + i / rate
            while time.monotonic() < t0 + i / rate:
                executor.spin_once(timeout_sec=0.0)
            futures.append(client.call_async(request))
            futures[-1].add_done_callback(lambda _: answers.append(time.monotonic()))
        t_sent = time.monotonic()
        deadline = t_sent + 5.0
        while not all(f.done() for f in futures) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        answered = sum(f.done() for f in futures)
        results[kind] = {"sent": n, "answered": answered, "send_rate_hz": n / (t_sent - t0),
                         "answered_while_sending": sum(t <= t_sent for t in answers),
                         "answer_rate_hz": sum(t <= t_sent for t in answers) / (t_sent - t0),
                         "max_command_gap_s": monitor.max_gap(t0, t_sent),
                         "odometry_timeouts": ctrl.output().count(
                             "no valid odometry for more than") - holds0}
        print(f"parameters: {kind} {answered} of {n} answered, sent at "
              f"{n / (t_sent - t0):.0f}/s; longest cmd_vel gap meanwhile "
              f"{results[kind]['max_command_gap_s']:.3f} s", flush=True)
        node.destroy_client(client)
    monitor.close()
    executor.remove_node(node)
    node.destroy_node()
    executor.shutdown()
    ctrl.stop()
    return results


def markdown(result: dict) -> str:
    p, f, s, q = result["paths"], result["flood"], result["synthesize"], result["parameters"]
    lines = ["# Hostile input (`bench/bench_hostile.py`)", "",
             f"Machine: {result['machine']}. Every node a process from its shipped parameter "
             "file; the client a separate participant.", "",
             "## Paths into `lti_controller` (real time, h = 0.4 s, keep-alive 0.1 s)", "",
             "| Path | poses | MB | publish → log line | DDS delivery alone | "
             "longest cmd_vel gap |", "|---|---|---|---|---|---|"]
    for r in p["rows"]:
        lines.append(f"| {r['case']} | {r['poses']:,} | {r['bytes'] / 1e6:.2f} | "
                     f"{r['publish_to_log_s']:.3f} s | {r['dds_delivery_s']:.3f} s | "
                     f"{r['max_command_gap_s']:.3f} s |")
    lines += ["", "Undisturbed loop: longest cmd_vel gap "
              f"{p['baseline_max_command_gap_s']:.3f} s.",
              "", "## cmd_vel flood into `epuck_sim` (real time, 50 Hz)", "",
              "| | flood [msg/s] | odometry [Hz] | longest gap by stamp | by receipt |",
              "|---|---|---|---|---|",
              f"| no flood | 0 | {f['quiet']['odom_rate_hz']:.1f} | "
              f"{f['quiet']['max_odom_gap_s'] * 1e3:.1f} ms | "
              f"{f['quiet']['max_receipt_gap_s'] * 1e3:.1f} ms |",
              f"| {f['flooded']['flooders']} flooder processes | "
              f"{f['flooded']['flood_rate_msg_s']:,.0f} | {f['flooded']['odom_rate_hz']:.1f} | "
              f"{f['flooded']['max_odom_gap_s'] * 1e3:.1f} ms | "
              f"{f['flooded']['max_receipt_gap_s'] * 1e3:.1f} ms |", "",
              "By stamp: the simulator's own tick times; by receipt: as this process took them.",
              "",
              f"## {s['callers']} simultaneous `~/synthesize` calls", "",
              f"{s['answered']} of {s['callers']} answered ({s['succeeded']} synthesised, "
              f"{s['busy']} busy); the last busy answer after {s['last_busy_answer_s']:.3f} s, "
              f"the last answer after {s['last_answer_s']:.3f} s.", "",
              "## Parameter requests into `lti_controller` (one client)", "",
              "| request | sent | sent at | answered | answered while sending | "
              "longest cmd_vel gap |",
              "|---|---|---|---|---|---|"]
    for kind, r in q.items():
        lines.append(f"| {kind}_parameters | {r['sent']} | {r['send_rate_hz']:.0f}/s | "
                     f"{r['answered']} | {r['answer_rate_hz']:.0f}/s | "
                     f"{r['max_command_gap_s']:.3f} s |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="smaller runs (a smoke test)")
    args = ap.parse_args(argv)
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=[])
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = {"machine": _common.machine(),
                      "paths": bench_paths(ctx, tmp, 10_000 if args.quick else 100_000),
                      "flood": bench_flood(ctx, 2.0 if args.quick else FLOOD_S, FLOODERS),
                      "synthesize": bench_synthesize(ctx, tmp, 50),
                      "parameters": bench_parameters(ctx, 1000.0, 1.0 if args.quick else 5.0)}
    finally:
        ctx.try_shutdown()
    if not args.quick:
        _common.write_json("hostile.json", result)
        _common.write_text("hostile.md", markdown(result))
    else:
        print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
