"""
Load: odometry at 500 Hz into ``lti_controller`` (trigger odom) for 60 s (30,000 messages).

A probe node publishes ``nav_msgs/Odometry`` on a fixed schedule (message ``i`` is due at
``t0 + i / rate``; a late publish does not shift the later ones) through a real DDS
publisher (reliable, depth QUEUE_DEPTH = 50) from the main thread, and receives
the controller's ``TwistStamped`` commands there (``use_stamped``: each command carries
the stamp of the odometry it answers; the probe's reader keeps 1000, so the probe itself
never drops an answer, while the controller's odometry reader keeps ``odom_queue_depth``
= 50 messages, i.e. 100 ms at 500 Hz; with the default 10 (20 ms) scheduling stalls of the
shared machine lost about 0.1 % of the messages).
The controller runs as its own process (the ``lti_controller`` executable, as deployed;
default) or, with ``--controller thread``, in this process on its own executor and
thread. 20 answered warm-up messages precede the measured ones. Both ends of the latency
(publish -> command receipt) are read with ``time.perf_counter`` in this process.

Prints and writes ``bench/results/load.json``:

- sent / received by the controller (thread mode) / answers received by the probe / lost;
- backlog: the largest number of messages sent but not yet answered at any publish
  time, and the delay of the answer to the last message;
- latency p50 / p95 / p99 / max, also of the first and last tenth (no drift);
- CPU time of this process and of the controller process.

``python -m bench.bench_load [--seconds 60] [--rate 500] [--controller process|thread]``
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller.ros.run import default_sigint
from ddmr_lti_controller.tools.fleet import process_cpu_seconds as process_cpu_s

#: gain of the load run: any moderate 2x3 K (the law's cost does not depend on it)
LOAD_K = [-1.0, 0.5, -0.3, -0.8, 0.4, 0.6]
#: bound [s] on the wait for DDS matching and for the last answers
WAIT = 10.0
#: answered warm-up messages (stamped from 0.1 s, before the measured ones from 1 s)
WARMUP_MESSAGES = 20
WARMUP_STAMP0_NS, WARMUP_END_NS = 100_000_000, 1_000_000_000


def _odometry(i: int, rate: float, stamp0_ns: int = 1_000_000_000):
    """
    Odometry number ``i``.

    A slow drift (never a rejected jump), stamped ``stamp0 + i / rate``.
    """
    from ddmr_lti_controller.ros.conversions import odometry_msg

    ns = stamp0_ns + round(i * 1e9 / rate)
    return odometry_msg((0.2 + 2e-5 * i, -0.1 + 1e-5 * i, 0.3 + 1e-5 * i), ns), ns


def percentiles_ms(latency_s: np.ndarray) -> dict:
    if latency_s.size == 0:
        return {k: None for k in ("p50_ms", "p95_ms", "p99_ms", "max_ms")}
    p = np.percentile(latency_s, [50, 95, 99, 100]) * 1e3
    return {"p50_ms": float(p[0]), "p95_ms": float(p[1]), "p99_ms": float(p[2]),
            "max_ms": float(p[3])}


#: Queue depth of the odometry publisher and the controller's reader and command writer
#: [messages]: 100 ms at 500 Hz, to ride out scheduling stalls of the shared 2-core machine
#: (stalls of up to ~50 ms were seen here; depth 10 is 20 ms and lost about 0.1 % of the messages).
QUEUE_DEPTH = 50


def controller_command(namespace: str) -> list:
    """Command line of the ``lti_controller`` executable for the load run."""
    gains = "[" + ", ".join(repr(float(v)) for v in LOAD_K) + "]"
    return [sys.executable, "-m", "ddmr_lti_controller.ros.controller_node", "--ros-args",
            "-r", f"__ns:={namespace}", "-p", "trigger:=odom", "-p", "use_stamped:=true",
            "-p", f"gain_matrix:={gains}", "-p", f"odom_queue_depth:={QUEUE_DEPTH}",
            "--log-level", "warn"]


def stop_process(proc: subprocess.Popen, timeout: float = WAIT) -> None:
    """SIGINT (the node's clean exit), then SIGKILL if it does not end in ``timeout`` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)


def run_load(n_messages: int, rate: float = 500.0, namespace: str | None = None,
             controller: str = "process") -> dict:
    """
    Publish ``n_messages`` odometry messages at ``rate`` [Hz] into a controller; measure.

    ``controller='process'``: the controller runs as its own process (the ``lti_controller``
    executable, as deployed); ``'thread'``: in this process, spun by its own executor on a
    second thread (it then shares the GIL with the probe: any preemption of the thread
    holding the GIL stalls both). Runs in a fresh rclpy context (shut down at the end).
    Returns the figures as a dict (see the module docstring).
    """
    if controller not in ("process", "thread"):
        raise ValueError(f"controller must be 'process' or 'thread', got {controller!r}")
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from ddmr_lti_controller.ros.controller_node import LtiControllerNode
    from ddmr_lti_controller.ros.conversions import stamp_to_ns

    namespace = namespace or f"/bench_load_{os.getpid()}"
    period = 1.0 / rate
    msgs = [_odometry(i, rate) for i in range(n_messages)]  # built before the clock starts
    sent = np.full(n_messages, np.nan)
    received: dict = {}  # stamp ns -> perf_counter at receipt
    duplicates = [0]

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    ctrl = probe = proc = None
    log = tempfile.TemporaryFile()  # the controller process' output (read on failure)
    ctrl_exec = SingleThreadedExecutor(context=context)
    probe_exec = SingleThreadedExecutor(context=context)
    stop = threading.Event()
    spinner = None
    try:
        if controller == "thread":
            ctrl = LtiControllerNode(context=context, namespace=namespace, parameter_overrides=[
                Parameter("gain_matrix", value=LOAD_K), Parameter("trigger", value="odom"),
                Parameter("use_stamped", value=True),
                Parameter("odom_queue_depth", value=QUEUE_DEPTH)])
            ctrl_exec.add_node(ctrl)
        else:
            proc = subprocess.Popen(controller_command(namespace), stdout=log,
                                    stderr=subprocess.STDOUT, preexec_fn=default_sigint,
                                    env=dict(os.environ, PYTHONUNBUFFERED="1"))
        probe = rclpy.create_node("load_probe", namespace=namespace, context=context)
        probe_exec.add_node(probe)
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        pub = probe.create_publisher(Odometry, "odom", qos)

        def on_cmd(msg):
            t = time.perf_counter()
            stamp = stamp_to_ns(msg.header.stamp)
            if stamp in received:
                duplicates[0] += 1
            else:
                received[stamp] = t

        # the probe's own reader is measuring equipment: deep enough never to drop an answer
        cmd_sub = probe.create_subscription(
            TwistStamped, "cmd_vel", on_cmd,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

        if ctrl is not None:
            def spin_controller():
                while not stop.is_set():
                    ctrl_exec.spin_once(timeout_sec=0.05)

            spinner = threading.Thread(target=spin_controller, name="controller_executor",
                                       daemon=True)
            spinner.start()
        deadline = time.monotonic() + 3 * WAIT  # a process: Python start-up + discovery
        while not (pub.get_subscription_count() > 0 and cmd_sub.get_publisher_count() > 0):
            if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
                log.seek(0)
                raise RuntimeError("no DDS match between the probe and the controller; controller "
                                   f"output: {log.read().decode(errors='replace')[-2000:]}")
            probe_exec.spin_once(timeout_sec=0.01)
        # warm-up (not measured): both sides matched and the controller's first callbacks done
        warm = 0
        deadline = time.monotonic() + 3 * WAIT
        while sum(1 for s in received if s < WARMUP_END_NS) < WARMUP_MESSAGES:
            if time.monotonic() > deadline:
                raise RuntimeError("the controller does not answer the warm-up odometry")
            msg, _ = _odometry(warm, rate, stamp0_ns=WARMUP_STAMP0_NS)
            pub.publish(msg)
            warm += 1
            end = time.perf_counter() + 0.01
            while (now := time.perf_counter()) < end:
                probe_exec.spin_once(timeout_sec=end - now)

        cpu0 = time.process_time()
        count0 = ctrl.output.command_count if ctrl is not None else 0  # the warm-up answers
        ctrl_cpu0 = process_cpu_s(proc.pid) if proc is not None else None
        t0 = time.perf_counter()
        for i, (msg, _) in enumerate(msgs):
            due = t0 + i * period
            while (now := time.perf_counter()) < due:
                probe_exec.spin_once(timeout_sec=due - now)
            sent[i] = time.perf_counter()
            pub.publish(msg)
        publish_s = time.perf_counter() - t0
        measured = {ns for _, ns in msgs}

        def lost_any():
            return len(measured.intersection(received)) < n_messages

        deadline = time.monotonic() + WAIT
        while lost_any() and time.monotonic() < deadline:
            probe_exec.spin_once(timeout_sec=0.01)
        cpu_s = time.process_time() - cpu0
        # [s] from the first publish to the last answer (to the give-up if answers are missing)
        active_s = max(max(received.values()), time.perf_counter() if lost_any() else 0.0) - t0
        ctrl_cpu1 = process_cpu_s(proc.pid) if proc is not None else None
        wall_s = time.perf_counter() - t0
        command_count = ctrl.output.command_count - count0 if ctrl is not None else None
    finally:
        stop.set()
        if spinner is not None:
            spinner.join(timeout=WAIT)
        if proc is not None:
            stop_process(proc)
        log.close()
        for executor, node in ((probe_exec, probe), (ctrl_exec, ctrl)):
            if node is not None:
                executor.remove_node(node)
                node.destroy_node()
        probe_exec.shutdown()
        ctrl_exec.shutdown()
        if context.ok():
            rclpy.shutdown(context=context)

    stamps = [ns for _, ns in msgs]
    answered = np.array([s in received for s in stamps])
    recv_t = np.array([received.get(s, np.nan) for s in stamps])
    latency = (recv_t - sent)[answered]
    # backlog: messages sent but not answered, seen at each publish time
    receipts = np.sort(recv_t[answered])
    outstanding = np.arange(1, n_messages + 1) - np.searchsorted(receipts, sent, side="right")
    tenth = max(1, n_messages // 10)
    first, last_tenth = (recv_t - sent)[:tenth], (recv_t - sent)[-tenth:]
    last_delay = float(recv_t[-1] - sent[-1]) if answered[-1] else None
    return {
        "controller": controller, "rate_hz": rate, "sent": n_messages, "publish_s": publish_s,
        "achieved_rate_hz": (n_messages - 1) / publish_s if n_messages > 1 else None,
        # trigger odom: one command per odometry received (known in the thread mode only)
        "controller_received": None if command_count is None else int(command_count),
        "answers_received": int(answered.sum()), "lost": int(n_messages - answered.sum()),
        "duplicate_answers": duplicates[0],
        "backlog_max_messages": int(outstanding.max()),
        "backlog_final_s": last_delay,
        "latency": percentiles_ms(latency),
        "latency_first_tenth": percentiles_ms(first[~np.isnan(first)]),
        "latency_last_tenth": percentiles_ms(last_tenth[~np.isnan(last_tenth)]),
        "wall_s": wall_s, "active_s": active_s, "cpu_s": cpu_s,
        "cpu_percent_of_one_core": 100.0 * cpu_s / active_s,
        "controller_process_cpu_s": ((ctrl_cpu1 - ctrl_cpu0)
                                     if None not in (ctrl_cpu0, ctrl_cpu1) else None),
    }


def print_figures(r: dict, title: str) -> None:
    lat = r["latency"]
    print(f"{title}: {r['sent']} odometry messages at {r['rate_hz']:g} Hz "
          f"in {r['publish_s']:.2f} s "
          f"(achieved {r['achieved_rate_hz']:.1f} Hz)")
    print(f"  controller received {r['controller_received']}, "
          f"answers received {r['answers_received']}, "
          f"lost {r['lost']}, duplicate answers {r['duplicate_answers']}")
    final = "n/a" if r["backlog_final_s"] is None else f"{r['backlog_final_s'] * 1e3:.3f} ms"
    print(f"  backlog: at most {r['backlog_max_messages']} message(s) outstanding; "
          f"last answer {final} after the last odometry")
    print(f"  latency publish -> command: p50 {lat['p50_ms']:.3f} ms, p95 {lat['p95_ms']:.3f} ms, "
          f"p99 {lat['p99_ms']:.3f} ms, max {lat['max_ms']:.3f} ms")
    a, b = r["latency_first_tenth"], r["latency_last_tenth"]
    if a["p50_ms"] is not None and b["p50_ms"] is not None:
        print(f"  first tenth p50/p99 {a['p50_ms']:.3f}/{a['p99_ms']:.3f} ms, "
              f"last tenth p50/p99 {b['p50_ms']:.3f}/{b['p99_ms']:.3f} ms")
    who = "probe + controller" if r["controller"] == "thread" else "probe"
    print(f"  CPU of this process ({who}): {r['cpu_s']:.1f} s in {r['active_s']:.1f} s "
          f"({r['cpu_percent_of_one_core']:.0f} % of one core)")
    if r.get("controller_process_cpu_s") is not None:
        c = r["controller_process_cpu_s"]
        print(f"  CPU of the controller process: {c:.1f} s "
              f"({100.0 * c / r['active_s']:.0f} % of one core, "
              f"{1e6 * c / r['sent']:.0f} us per message)")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(
        description="Odometry at a fixed rate into lti_controller (trigger odom).")
    ap.add_argument("--seconds", type=float, default=60.0, help="duration [s] (default 60)")
    ap.add_argument("--rate", type=float, default=500.0, help="odometry rate [Hz] (default 500)")
    ap.add_argument("--controller", choices=("process", "thread"), default="process",
                    help="controller as its own process (default, as deployed) or a thread here")
    args = ap.parse_args(argv)
    n = max(1, int(round(args.seconds * args.rate)))
    result = run_load(n, args.rate, controller=args.controller)
    out = {"machine": _common.machine(), "ros_domain_id": os.environ.get("ROS_DOMAIN_ID"),
           "seconds": args.seconds, **result}
    print(f"machine: {out['machine']}, load average {os.getloadavg()[0]:.2f} at the end")
    print_figures(result, f"load (controller: {args.controller})")
    out["load_average_1min_end"] = os.getloadavg()[0]
    print("wrote", _common.write_json("load.json", out))
    return out


if __name__ == "__main__":
    main()
