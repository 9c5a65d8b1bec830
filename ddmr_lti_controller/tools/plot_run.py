"""
``ddmr-plot``: draw a run recorded by ``ddmr-record``.

::

    ddmr-plot RUN [-o run.png] [--controller lti_controller]

reads the bag ``RUN`` (the directory, or its ``.mcap`` file) with the rosbags reader and
draws two panels: the driven path (``odom``) against the reference in force (the last
``<controller>/desired_path``, else ``<controller>/reference``) in the odom frame [m],
and the position error ``<controller>/tracking_error`` [m] over the time of the run [s].
No ROS is needed: the messages are read with the Jazzy type store of rosbags.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from ..constants import EXIT_BAD_INPUT
from ..model import yaw_from_quaternion


class RunError(ValueError):
    """The bag cannot be read, or holds nothing to draw."""


def bag_directory(path: str) -> str:
    """Return the bag directory of ``path`` (a bag directory, or the MCAP file in one)."""
    if os.path.isfile(path) and path.endswith(".mcap"):
        folder = os.path.dirname(os.path.abspath(path))
        if os.path.isfile(os.path.join(folder, "metadata.yaml")):
            return folder
        raise RunError(f"{path}: no metadata.yaml beside it (not a rosbag2 bag's file)")
    if os.path.isdir(path) and os.path.isfile(os.path.join(path, "metadata.yaml")):
        return path
    raise RunError(f"{path}: not a bag written by ddmr-record (a directory with "
                   "metadata.yaml and an .mcap file)")


def _seconds(stamp) -> float:
    """Return a ``builtin_interfaces/Time`` in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def _planar(pose) -> tuple:
    """Return ``(x [m], y [m], yaw [rad])`` of a ``geometry_msgs/Pose``."""
    o = pose.orientation
    return pose.position.x, pose.position.y, yaw_from_quaternion(o.x, o.y, o.z, o.w)


def read_run(path: str, controller: str = "lti_controller") -> dict:
    """
    Return the recorded topics as arrays, keyed by their name without the namespace.

    ``odom``: ``(t [s] from the first stamp, x, y, yaw)``; ``odom_start``: that first
    stamp [s]; ``odom_received``: when each was received [s] (the recorder's clock);
    ``tracking_error``: ``(t [s] received, from the first, e [m])``;
    ``odometry_error``: ``(t [s] from the reference's first stamp, e [m])``, the odometry
    against the reference at its stamp (None without a reference);
    ``reference`` (the last desired path, else the last reference) and ``driven_path``
    (the ``driven_pose`` messages): ``(stamp [s], x, y, yaw)`` of their poses, or None;
    ``cmd``: ``(t [s] received, stamp [s] (NaN for a Twist), v [m/s], omega [rad/s])``;
    ``gains``: the text of the last ``~/gains``, or None.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    folder = bag_directory(path)
    store = get_typestore(Stores.ROS2_JAZZY)
    odom, error, cmd, paths, gains, driven = [], [], [], {}, None, []
    try:
        with AnyReader([Path(folder)], default_typestore=store) as reader:
            for conn, stamp, raw in reader.messages():
                parts = conn.topic.rsplit("/", 2)
                leaf = parts[-1]
                if leaf not in ("odom", "cmd_vel") and (len(parts) < 3
                                                        or parts[-2] != controller):
                    continue  # another controller's topic
                msg = reader.deserialize(raw, conn.msgtype)
                if leaf == "odom":
                    odom.append((_seconds(msg.header.stamp), *_planar(msg.pose.pose),
                                 stamp * 1e-9))
                elif leaf == "tracking_error":
                    error.append((stamp * 1e-9, msg.data))
                elif leaf == "cmd_vel":
                    twist = getattr(msg, "twist", msg)
                    head = getattr(msg, "header", None)
                    cmd.append((stamp * 1e-9, np.nan if head is None else _seconds(head.stamp),
                                twist.linear.x, twist.angular.z))
                elif leaf == "driven_pose":
                    driven.append((_seconds(msg.header.stamp), *_planar(msg.pose)))
                elif leaf in ("desired_path", "reference"):
                    paths[leaf] = np.array([(_seconds(p.header.stamp), *_planar(p.pose))
                                            for p in msg.poses]).reshape(-1, 4)
                elif leaf == "gains":
                    gains = msg.data
    except Exception as exc:  # noqa: BLE001 - rosbags' errors, said with the file
        raise RunError(f"{path}: cannot read the bag: {type(exc).__name__}: {exc}") from None
    if not odom:
        raise RunError(f"{path}: no odom messages recorded")
    odom_a = np.array(sorted(odom))
    t0 = odom_a[0, 0]
    reference = paths.get("desired_path", paths.get("reference"))
    err = np.array(error).reshape(-1, 2)
    first_received = err[0, 0] if err.size else 0.0
    against = None  # the odometry against the reference at its stamp: [t from its start, e]
    if reference is not None and reference.shape[0] >= 2:
        t = odom_a[:, 0]
        on = (t >= reference[0, 0]) & (t <= reference[-1, 0])
        if np.any(on):
            rx = np.interp(t[on], reference[:, 0], reference[:, 1])
            ry = np.interp(t[on], reference[:, 0], reference[:, 2])
            against = np.column_stack([t[on] - reference[0, 0],
                                       np.hypot(odom_a[on, 1] - rx, odom_a[on, 2] - ry)])
    return {"odometry_error": against, "odom_received": odom_a[:, 4],
            "odom": np.column_stack([odom_a[:, 0] - t0, odom_a[:, 1:4]]), "odom_start": t0,
            "tracking_error": np.column_stack([err[:, 0] - first_received, err[:, 1]]),
            "cmd": np.array(cmd).reshape(-1, 4), "reference": reference,
            "driven_path": np.array(driven).reshape(-1, 4) if driven else None, "gains": gains}


def plot_run(run: dict, out: str, title: str = "") -> None:
    """Write the PNG of :func:`read_run`'s ``run`` to ``out`` (atomically)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ae) = plt.subplots(1, 2, figsize=(11, 4.8))
    if run["reference"] is not None and len(run["reference"]):
        ax.plot(run["reference"][:, 1], run["reference"][:, 2], "--", color="0.4",
                label="reference in force")
    odom = run["odom"]
    ax.plot(odom[:, 1], odom[:, 2], color="C0", label="driven (odom)")
    ax.plot(odom[0, 1], odom[0, 2], "o", color="C0", label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("path in the odom frame")
    err, label = run["odometry_error"], "time from the reference's first stamp [s]"
    if err is None or not err.size:  # no reference: the controller's own, as received
        err, label = run["tracking_error"], "time from the first tracking_error received [s]"
    if err.size:
        ae.plot(err[:, 0], 1e3 * err[:, 1], color="C3")
        ae.set_title(f"position error: final {1e3 * err[-1, 1]:.1f} mm, "
                     f"max {1e3 * np.max(err[:, 1]):.1f} mm")
    else:
        ae.set_title("no reference and no tracking_error recorded")
    ae.set_xlabel(label)
    ae.set_ylabel("position error [mm]")
    ae.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    tmp = f"{out}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as fh:  # never a half-written PNG: temp file, sync, rename
            fig.savefig(fh, format="png", dpi=110)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def main(argv=None) -> int:
    """Entry point of ``ddmr-plot``; returns the exit code."""
    ap = argparse.ArgumentParser(prog="ddmr-plot", description=(
        "Draw a run recorded by ddmr-record: the driven path against the reference, and "
        "the position error over time."))
    ap.add_argument("run", help="the bag directory written by ddmr-record, or its .mcap file")
    ap.add_argument("-o", "--output", default="run.png", help="PNG to write (default run.png)")
    ap.add_argument("--controller", default="lti_controller",
                    help="the controller's node name (default lti_controller)")
    args = ap.parse_args(argv)
    try:
        run = read_run(args.run, args.controller)
        plot_run(run, args.output, title=os.path.basename(os.path.normpath(args.run)))
    except RunError as exc:
        print(f"ddmr-plot: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"ddmr-plot: cannot write {args.output}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"ddmr-plot: wrote {args.output} ({len(run['odom'])} odometry messages)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
