"""Shared set-up of the benchmarks: loopback-only DDS, paths, result files."""
import json
import os
import platform
import sys

# DDS never leaves this machine, whatever the caller's environment says.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "43")
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIOS = os.path.join(ROOT, "config", "scenarios")
RESULTS = os.path.join(ROOT, "bench", "results")
sys.path.insert(0, ROOT)


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def write_json(name: str, data) -> str:
    from ddmr_lti_controller.gains_file import atomic_write_text
    path = os.path.join(RESULTS, name)
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    return path


def write_text(name: str, text: str) -> str:
    from ddmr_lti_controller.gains_file import atomic_write_text
    path = os.path.join(RESULTS, name)
    atomic_write_text(path, text)
    return path
