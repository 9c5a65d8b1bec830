"""Gains file: round trip, every rejection, atomic replacement under SIGKILL."""
import fcntl
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import yaml
import pytest

from ddmr_lti_controller.features import Features
from ddmr_lti_controller.gains import (Gains, GainsFileError, dump_parameters,
                                       load_gains, remove_stale_temp_files,
                                       validate_gain_vector, write_gains)
from ddmr_lti_controller.model import RobotParams


def make_gains(K=None, features=Features("pose"), feedforward=None):
    K = np.arange(2 * features.dim, dtype=float).reshape(2, features.dim) / 7 if K is None else K
    return Gains(np.asarray(K, float), features, "clip", RobotParams(), 0.4,
                 feedforward or features.default_feedforward)


@pytest.mark.parametrize("features,feedforward", [
    (Features("pose"), None), (Features("pose_affine"), "twist"),
    (Features("pose", ("x", "y")), None),
    (Features("tracking_error"), "arc"), (Features("tracking_error_kanayama"), "twist")])
def test_round_trip_is_exact(tmp_path, features, feedforward):
    g = make_gains(features=features, feedforward=feedforward)
    path = tmp_path / "gains.yaml"
    write_gains(str(path), g, header="test")
    back = load_gains(str(path))
    np.testing.assert_array_equal(back.K, g.K)
    assert back.features == features and back.saturation == "clip" and back.robot == RobotParams()
    assert back.feedforward == g.feedforward
    assert "ros__parameters" in path.read_text()


def test_feedforward_defaults_to_the_features_and_is_validated(tmp_path):
    path = tmp_path / "g.yaml"
    for kind, default in (("pose", "none"), ("tracking_error", "arc")):
        path.write_text(f"/**/lti_controller: {{ros__parameters: {{features: {kind}, "
                        f"gain_matrix: [1, 2, 3, 4, 5, 6]}}}}\n")
        assert load_gains(str(path)).feedforward == default  # a file without the key
    path.write_text("/**/lti_controller: {ros__parameters: {features: pose, feedforward: fast, "
                    "gain_matrix: [1, 2, 3, 4, 5, 6]}}\n")
    with pytest.raises(GainsFileError, match="feedforward must be one of"):
        load_gains(str(path))
    g = make_gains(features=Features("tracking_error"))
    assert g.mismatches(g.features, g.robot, 0.4, "arc") == []
    assert g.mismatches(g.features, g.robot, 0.4, "twist") == ["feedforward arc (running: twist)"]


def test_written_for_any_node_name_and_namespace(tmp_path):
    """
    The section key is /**: the file applies to whichever controller is given it.

    A node's own section (``/**/<node>``), where a hand-written file has several, wins.
    """
    g = make_gains()
    path = tmp_path / "g.yaml"
    write_gains(str(path), g)
    assert yaml.safe_load(path.read_text()).keys() == {"/**"}
    for name in ("lti_controller", "ctrl", "/robot_1/robot_controller"):
        np.testing.assert_array_equal(load_gains(str(path), node_name=name).K, g.K)
    other = make_gains(K=np.ones((2, 3)))
    path.write_text(path.read_text() + dump_parameters(
        {"/**/ctrl": {"ros__parameters": other.parameters()}}))
    np.testing.assert_array_equal(load_gains(str(path), node_name="ctrl").K, other.K)
    np.testing.assert_array_equal(load_gains(str(path)).K, g.K)  # the /** section


def test_stale_temp_files_of_killed_writers_are_removed(tmp_path):
    """A killed writer's temp file goes at the next write; a live writer's and links stay."""
    path = tmp_path / "gains.yaml"
    write_gains(str(path), make_gains())
    stale = tmp_path / f".gains.yaml.{'ab' * 6}.tmp"
    stale.write_text("half a fi")
    live = tmp_path / f".gains.yaml.{'cd' * 6}.tmp"
    live.write_text("being written")
    link = tmp_path / f".gains.yaml.{'ef' * 6}.tmp"
    link.symlink_to(stale)
    unrelated = tmp_path / ".other.yaml.abababababab.tmp"
    unrelated.write_text("x")
    young = tmp_path / f".gains.yaml.{'12' * 6}.tmp"
    old = time.time() - 10.0
    for p in (stale, live, unrelated):
        os.utime(p, (old, old))
    holder = os.open(live, os.O_RDONLY)
    try:
        fcntl.flock(holder, fcntl.LOCK_EX)  # a writer that is still alive holds its lock
        young.write_text("just created, its writer has not locked it yet")
        assert remove_stale_temp_files(str(path)) == [str(stale)]
        write_gains(str(path), make_gains(K=np.ones((2, 3))))
    finally:
        os.close(holder)
    assert not stale.exists() and live.exists() and link.is_symlink() and unrelated.exists()
    assert young.exists()
    np.testing.assert_array_equal(load_gains(str(path)).K, np.ones((2, 3)))
    os.utime(live, (old, old))  # its writer is gone now
    assert remove_stale_temp_files(str(path)) == [str(live)]


def test_file_mode_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        write_gains(str(tmp_path / "a.yaml"), make_gains())
    finally:
        os.umask(old)
    assert (tmp_path / "a.yaml").stat().st_mode & 0o777 == 0o640
    os.umask(0o022)
    try:
        write_gains(str(tmp_path / "b.yaml"), make_gains())
    finally:
        os.umask(old)
    assert (tmp_path / "b.yaml").stat().st_mode & 0o777 == 0o644


def test_validate_gain_vector_reasons():
    with pytest.raises(ValueError, match="has 5 values; features 'pose' .* need 6"):
        validate_gain_vector([1, 2, 3, 4, 5], Features("pose"))
    with pytest.raises(ValueError, match=r"gain_matrix\[2\] is nan"):
        validate_gain_vector([1, 2, float("nan"), 4, 5, 6], Features("pose"))
    assert validate_gain_vector(range(8), Features("pose_affine")).shape == (2, 4)


@pytest.mark.parametrize("text,reason", [
    ("lti_controller: {ros__parameters: {gain_matrix: [1, 2\n", "malformed YAML"),
    ("- 1\n", "expected a mapping"),
    ("node_a: {ros__parameters: {}}\nnode_b: {ros__parameters: {}}\n",
     "no '/\\*\\*:' or '/\\*\\*/lti_controller:' ros__parameters section"),
    ("lti_controller: {ros__parameters: {features: pose}}\n", "missing key"),
    ("lti_controller: {ros__parameters: {features: pose, gain_matrix: [1, 2, 3]}}\n",
     "has 3 values"),
    ("lti_controller: {ros__parameters: {features: pose, gain_matrix: [1, 2, 3, 4, 5, .nan]}}\n",
     "must be finite"),
    ("lti_controller: {ros__parameters: {features: cubic, gain_matrix: [1, 2, 3, 4, 5, 6]}}\n",
     "features must be"),
    ("lti_controller: {ros__parameters: {features: pose, gain_matrix: [1, 2, 3, 4, 5, 6], "
     "max_wheel_speed: -1}}\n",
     "max_wheel_speed must be >= 0.001, got -1"),
])
def test_bad_files_are_rejected_with_reason(tmp_path, text, reason):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(GainsFileError, match=reason):
        load_gains(str(path))


def test_missing_file(tmp_path):
    with pytest.raises(GainsFileError, match="cannot read"):
        load_gains(str(tmp_path / "nope.yaml"))


def test_non_finite_gain_is_never_written(tmp_path):
    path = tmp_path / "g.yaml"
    write_gains(str(path), make_gains())
    before = path.read_bytes()
    bad = make_gains(K=np.array([[1.0, np.inf, 0.0], [0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="finite"):
        write_gains(str(path), bad)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["g.yaml"]  # no temp file left behind


WRITER = textwrap.dedent("""
    import sys, numpy as np
    from ddmr_lti_controller.features import Features
    from ddmr_lti_controller.gains import Gains, write_gains
    from ddmr_lti_controller.model import RobotParams
    path = sys.argv[1]
    i = 0
    print("ready", flush=True)
    while True:
        i += 1
        K = np.full((2, 3), float(i))
        # a long header makes every write take several syscalls
        write_gains(path, Gains(K, Features("pose"), "clip", RobotParams(), 0.4),
                    header="x" * 200000)
""")


def test_killed_writer_never_leaves_a_corrupt_file(tmp_path):
    path = tmp_path / "gains.yaml"
    write_gains(str(path), make_gains(K=np.zeros((2, 3))))
    for delay in (0.05, 0.13, 0.21, 0.37):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        g = load_gains(str(path))  # always a complete, valid file
        assert np.all(g.K == g.K[0, 0])
    left = sorted(tmp_path.glob(".gains.yaml.*.tmp"))  # what the killed writers left
    old = time.time() - 10.0
    for tmp in left:
        os.utime(tmp, (old, old))
    assert remove_stale_temp_files(str(path)) == [str(t) for t in left]
    assert not list(tmp_path.glob(".gains.yaml.*.tmp"))
