"""
``ddmr-trigger``: call a ``std_srvs/Trigger`` service, for installs without the ``ros2`` CLI.

::

    ddmr-trigger /gain_synthesis/synthesize [--timeout 120] [--resend S] [--ros-args ...]

does what ``ros2 service call /gain_synthesis/synthesize std_srvs/srv/Trigger`` does:
waits for the service (at most ``--timeout`` seconds), calls it once, prints the
answer's ``success`` and ``message`` and exits 0 when ``success`` is true, 1 when it
is false, 2 when the service did not answer in time. A relative service name
resolves in the namespace given by ``--ros-args -r __ns:=/robot_1``.

``--resend S`` sends the request again when ``S`` seconds pass without an answer. Use it
only for idempotent services such as ``reload_gains``: a server that has just appeared
may not see this client's response reader yet and then drops its reply ("failed to send
response (timeout)" in its log), which no longer wait brings back. A synthesis is not
re-sent by default: a second request while the first runs is answered ``busy``.
"""
from __future__ import annotations

import argparse
import sys
import time

from ..constants import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK

EXIT_REFUSED = EXIT_FAILED  # the service answered success: false
EXIT_UNREACHABLE = EXIT_BAD_INPUT  # no such service, or no answer in time


def call_trigger(service: str, timeout: float, args=None,
                 resend: float = 0.0) -> tuple[int, str]:
    """
    Call ``service``; return ``(exit code, text to print)``.

    ``resend`` > 0 [s]: send the request again after that long without an answer.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    context = rclpy.Context()
    rclpy.init(args=args, context=context)
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node("ddmr_trigger", context=context, start_parameter_services=False)
    executor.add_node(node)
    client = node.create_client(Trigger, service)
    try:
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return EXIT_UNREACHABLE, (f"ddmr-trigger: service {client.srv_name} not available "
                                          f"within {timeout:g} s")
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(Trigger.Request())
        sent = time.monotonic()
        while not future.done():
            now = time.monotonic()
            if now > deadline:
                return EXIT_UNREACHABLE, (f"ddmr-trigger: {client.srv_name} did not answer within "
                                          f"{timeout:g} s")
            if resend > 0.0 and now - sent > resend:
                client.remove_pending_request(future)
                future, sent = client.call_async(Trigger.Request()), now
            executor.spin_once(timeout_sec=0.05)
        reply = future.result()
        text = f"success: {str(bool(reply.success)).lower()}\nmessage: {reply.message}"
        return (EXIT_OK if reply.success else EXIT_REFUSED), text
    finally:
        node.destroy_client(client)
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        context.try_shutdown()


def main(argv=None) -> int:
    """Entry point of ``ddmr-trigger``; returns the exit code."""
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="ddmr-trigger", description=(
        "Call a std_srvs/Trigger service once and print its answer (what `ros2 service call "
        "NAME std_srvs/srv/Trigger` does)."))
    ap.add_argument("service", help="service name, e.g. /gain_synthesis/synthesize")
    ap.add_argument("--timeout", type=float, default=120.0,
                    help="longest wait [s] for the service and its answer (default 120)")
    ap.add_argument("--resend", type=float, default=0.0, metavar="S",
                    help="send the request again after S seconds without an answer; only for "
                         "idempotent services such as reload_gains (default 0: never)")
    args = ap.parse_args(remove_ros_args(["ddmr-trigger"] + argv)[1:])
    if not args.timeout > 0:
        print("ddmr-trigger: --timeout must be > 0", file=sys.stderr)
        return EXIT_UNREACHABLE
    if not args.resend >= 0:
        print("ddmr-trigger: --resend must be >= 0", file=sys.stderr)
        return EXIT_UNREACHABLE
    code, text = call_trigger(args.service, args.timeout, args=["ddmr-trigger"] + argv,
                              resend=args.resend)
    print(text, file=sys.stdout if code != EXIT_UNREACHABLE else sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
