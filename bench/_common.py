"""Shared set-up of the benchmarks: loopback-only DDS, paths, result files."""
import json
import os
import platform

from ddmr_lti_controller.gains import atomic_write_text
from ddmr_lti_controller.ros.environment import configure_environment

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# DDS never leaves this machine, whatever the caller's environment says (before rclpy).
configure_environment(domain_id="43", force_localhost=True)
os.environ.setdefault("MPLBACKEND", "Agg")

SCENARIOS = os.path.join(ROOT, "config", "scenarios")
RESULTS = os.path.join(ROOT, "bench", "results")


def machine() -> str:
    """Return the machine, cores and Python version, for the result files."""
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def write_json(name: str, data) -> str:
    """Write ``bench/results/<name>`` atomically; return its path."""
    path = os.path.join(RESULTS, name)
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    return path


def write_text(name: str, text: str) -> str:
    """Write ``bench/results/<name>`` atomically; return its path."""
    path = os.path.join(RESULTS, name)
    atomic_write_text(path, text)
    return path
