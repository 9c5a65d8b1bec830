"""
``ddmr-discovery-server``: the Fast DDS discovery server of the venv, ready to run.

::

    ddmr-discovery-server [--address 127.0.0.1] [--port 11811] [--server-id 0]

runs ``fast-discovery-server`` (installed beside the Python of the venv by the pinned
``ros-jazzy-rmw-fastrtps-cpp`` wheels) in the foreground until Ctrl-C. The binary needs
the Fast DDS libraries of the wheels, which are not on the loader's path, so this tool
sets ``LD_LIBRARY_PATH`` to the venv's ``lib`` folder and the wheels' ``*.libs`` folders
first. Every process of the fleet then sets ``ROS_DISCOVERY_SERVER=127.0.0.1:11811``
(and its own ``ROS_DOMAIN_ID``): it discovers the others through the server, with no
multicast, and each participant exchanges discovery data with the server only instead of
with every other participant. ``docs/fleet.md`` says when that pays.
"""
from __future__ import annotations

import argparse
import glob
import ipaddress
import os
import shutil
import subprocess
import sys
import sysconfig
import time

from ..constants import EXIT_BAD_INPUT

SERVER = "fast-discovery-server"
DEFAULT_PORT = 11811
#: What the server prints once it listens.
READY = "Server is running"
#: Longest wait [s] for the server to say it listens.
START_TIMEOUT = 20.0


def server_command(address: str = "127.0.0.1", port: int = DEFAULT_PORT,
                   server_id: int = 0) -> tuple:
    """
    Return ``(argv, env)`` that start the venv's discovery server on ``address:port``.

    Raises
    ------
    FileNotFoundError
        Without ``fast-discovery-server`` beside ``sys.executable``.
    ValueError
        For an address that is not an IP address, or a port or id out of range.

    """
    ipaddress.ip_address(address)  # raises ValueError naming it
    if not 1 <= int(port) <= 65535:
        raise ValueError(f"--port must be 1 to 65535, got {port}")
    if not 0 <= int(server_id) <= 255:
        raise ValueError(f"--server-id must be 0 to 255, got {server_id}")
    exe = os.path.join(os.path.dirname(sys.executable), SERVER)
    if not os.path.isfile(exe):  # a system ROS install has it on PATH
        exe = shutil.which(SERVER) or exe
    if not os.path.isfile(exe):
        raise FileNotFoundError(f"{SERVER} not found beside {sys.executable} or on PATH "
                                "(make venv installs it with ros-jazzy-rmw-fastrtps-cpp)")
    prefix = os.path.dirname(os.path.dirname(exe))
    folders = [os.path.join(prefix, "lib")] + sorted(
        glob.glob(os.path.join(sysconfig.get_paths()["purelib"], "*.libs")))
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        folders + ([env["LD_LIBRARY_PATH"]] if env.get("LD_LIBRARY_PATH") else []))
    return [exe, "-i", str(int(server_id)), "-l", address, "-p", str(int(port))], env


def start_server(address: str = "127.0.0.1", port: int = DEFAULT_PORT, log_path=None):
    """
    Start the server as a child process and return it once it listens.

    Its output goes to ``log_path`` (default: discarded). Raises RuntimeError when it
    ends, or does not say it listens within :data:`START_TIMEOUT` seconds (then, as on
    any exception, the server is killed).
    """
    argv, env = server_command(address, port)
    log_path = log_path or os.devnull
    with open(log_path, "wb") as out:  # the child keeps its own descriptor
        proc = subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise RuntimeError(f"{SERVER} exited with code {proc.returncode} (see "
                                   f"{log_path})")
            if log_path == os.devnull:  # nothing to read: give it a moment
                time.sleep(1.0)
                return proc
            with open(log_path, "rb") as fh:
                if READY in fh.read().decode(errors="replace"):
                    return proc
            time.sleep(0.05)
        raise RuntimeError(f"{SERVER} did not say {READY!r} within {START_TIMEOUT:g} s")
    except BaseException:  # Ctrl-C included: no server is left behind
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        raise


def main(argv=None) -> int:
    """Entry point of ``ddmr-discovery-server``; returns the server's exit code."""
    ap = argparse.ArgumentParser(prog="ddmr-discovery-server", description=(
        "Run the venv's Fast DDS discovery server; clients set "
        "ROS_DISCOVERY_SERVER=ADDRESS:PORT."))
    ap.add_argument("--address", default="127.0.0.1",
                    help="IP address to listen on (default 127.0.0.1: this machine only)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT,
                    help=f"UDP port (default {DEFAULT_PORT})")
    ap.add_argument("--server-id", type=int, default=0,
                    help="position of this server in ROS_DISCOVERY_SERVER (default 0)")
    args = ap.parse_args(argv)
    try:
        command, env = server_command(args.address, args.port, args.server_id)
    except (OSError, ValueError) as exc:
        print(f"ddmr-discovery-server: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"ddmr-discovery-server: clients set ROS_DISCOVERY_SERVER={args.address}:{args.port}",
          flush=True)
    try:
        return subprocess.call(command, env=env)
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
