"""
Keep DDS on this machine: the one place that sets the discovery environment.

Imported by the tests' ``conftest.py``, the benchmarks and ``ddmr-demo`` *before*
rclpy, so it must not import rclpy itself. Without ``ROS_AUTOMATIC_DISCOVERY_RANGE``
set to ``LOCALHOST``, Fast DDS discovery sends multicast on the network interfaces.
"""
from __future__ import annotations

import os

#: ROS_DOMAIN_ID used when the environment does not set one.
DEFAULT_DOMAIN_ID = "42"


def configure_environment(environ=os.environ, domain_id: str = DEFAULT_DOMAIN_ID,
                          force_localhost: bool = False) -> dict:
    """
    Set the discovery range to LOCALHOST and a domain id, where they are unset.

    Parameters
    ----------
    environ : mutable mapping
        The environment to change (default: this process's).
    domain_id : str
        ``ROS_DOMAIN_ID`` to use when none is set.
    force_localhost : bool
        Set LOCALHOST even over another value (tests and benchmarks: DDS must never
        leave loopback here, whatever the caller's shell says).

    Returns
    -------
    dict
        The two variables as they are now.

    """
    if force_localhost:
        environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    environ.setdefault("ROS_DOMAIN_ID", str(domain_id))
    return {k: environ[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}
