"""
No client on the DDS domain makes a node write, or probe, a file its operator did not choose.

The nodes (``gain_synthesis`` and ``lti_controller``) run in one context, spun by a
MultiThreadedExecutor in a thread; the *remote* client is another participant in its own
context, which reaches them only through DDS (the standard parameter services and the
Trigger services). Every file of the temporary tree is snapshotted (path, kind, bytes)
before and after, so "no other file touched" is checked, not assumed.
"""
from __future__ import annotations

import os
import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains, load_gains, write_gains  # noqa: E402
from ddmr_lti_controller.ros.controller_node import LtiControllerNode  # noqa: E402
from ddmr_lti_controller.ros.synthesis_node import GainSynthesisNode  # noqa: E402
from helpers import write_scenario  # noqa: E402
from ros_helpers import K_A, ROBOT, WAIT, spin_until  # noqa: E402

SYNTH_WAIT = 60.0  # bound [s] for one synthesis on a loaded machine
SECRET = "TOKEN-4f1c: root:x:0:0:root:/root:/bin/bash"


def snapshot(root) -> dict:
    """Return ``{relative path: ('link', target) or ('file', bytes)}`` of everything in root."""
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = os.path.join(folder, name)
            rel = os.path.relpath(path, root)
            if os.path.islink(path):
                out[rel] = ("link", os.readlink(path))
            elif os.path.isfile(path):
                out[rel] = ("file", open(path, "rb").read())
            else:
                out[rel] = ("dir", None)
    return out


class Site:
    """The operator's nodes (context A, spun in a thread) and a remote client (context B)."""

    def __init__(self, tmp_path):
        self.root = tmp_path
        robot = tmp_path / "robot"
        robot.mkdir()
        elsewhere = tmp_path / "elsewhere"
        elsewhere.mkdir()
        self.gains = str(robot / "gains.yaml")
        write_gains(self.gains, Gains(K_A, Features(), "clip", ROBOT, 0.4), header="K_A")
        self.scenario = write_scenario(robot, duration=12.0, n_starts=2)
        self.victim = str(elsewhere / "victim.yaml")
        with open(self.victim, "w", encoding="utf-8") as fh:
            fh.write("precious: true\n")
        self.secret = str(elsewhere / "secret.yaml")
        with open(self.secret, "w", encoding="utf-8") as fh:
            fh.write(SECRET + "\n")
        self.ctx_nodes, self.ctx_remote = rclpy.Context(), rclpy.Context()
        rclpy.init(context=self.ctx_nodes)
        rclpy.init(context=self.ctx_remote)
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.ctx_nodes)
        self.nodes = []
        self.remote_exec = SingleThreadedExecutor(context=self.ctx_remote)
        self.remote = rclpy.create_node("intruder", context=self.ctx_remote,
                                        start_parameter_services=False)
        self.remote_exec.add_node(self.remote)
        self._thread = None

    def start(self):
        self.controller = LtiControllerNode(context=self.ctx_nodes, parameter_overrides=[
            Parameter("gains_file", value=self.gains)])
        self.synthesis = GainSynthesisNode(context=self.ctx_nodes, parameter_overrides=[
            Parameter("gains_file", value=self.gains),
            Parameter("scenario_file", value=self.scenario)])
        for node in (self.controller, self.synthesis):
            self.nodes.append(node)
            self.executor.add_node(node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()
        return self

    def call(self, srv_type, name, request, timeout=WAIT):
        """Call a service from the remote participant; every wait bounded."""
        client = self.remote.create_client(srv_type, name)
        try:
            assert spin_until(self.remote_exec, client.service_is_ready, WAIT), name
            future = client.call_async(request)
            assert spin_until(self.remote_exec, future.done, timeout), f"{name}: no answer"
            return future.result()
        finally:
            self.remote.destroy_client(client)

    def set_string(self, node: str, name: str, value: str):
        request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=value))])
        return self.call(SetParameters, f"/{node}/set_parameters", request).results[0]

    def trigger(self, name, timeout=WAIT):
        return self.call(Trigger, name, Trigger.Request(), timeout)

    def close(self):
        self.executor.shutdown()
        if self._thread is not None:
            self._thread.join(WAIT)
        for node in reversed(self.nodes):
            node.destroy_node()
        self.remote_exec.remove_node(self.remote)
        self.remote.destroy_node()
        self.remote_exec.shutdown()
        for ctx in (self.ctx_remote, self.ctx_nodes):
            if ctx.ok():
                rclpy.shutdown(context=ctx)


@pytest.fixture
def site(tmp_path):
    s = Site(tmp_path)
    try:
        yield s.start()
    finally:
        s.close()


@pytest.mark.parametrize("node,name", [("gain_synthesis", "gains_file"),
                                       ("gain_synthesis", "scenario_file"),
                                       ("lti_controller", "gains_file"),
                                       ("lti_controller", "scenario_file")])
def test_remote_set_parameters_on_a_path_is_rejected_with_a_reason(site, node, name):
    local = site.synthesis if node == "gain_synthesis" else site.controller
    before = local.get_parameter(name).value
    result = site.set_string(node, name, site.victim)
    assert not result.successful
    assert "read-only" in result.reason and name in result.reason, result.reason
    assert local.get_parameter(name).value == before


def test_synthesis_and_reload_after_a_rejected_change_touch_only_the_gains_file(site):
    assert not site.set_string("gain_synthesis", "gains_file", site.victim).successful
    assert not site.set_string("lti_controller", "gains_file", site.secret).successful
    before = snapshot(site.root)
    reply = site.trigger("/gain_synthesis/synthesize", SYNTH_WAIT)
    assert reply.success, reply.message
    reload = site.trigger("/lti_controller/reload_gains")
    assert reload.success, reload.message
    after = snapshot(site.root)
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
    assert changed == [os.path.join("robot", "gains.yaml")], changed
    np.testing.assert_array_equal(site.controller.K, load_gains(site.gains).K)
    assert not np.array_equal(site.controller.K, K_A)


def test_a_link_out_of_the_gains_folder_is_refused_for_reading_and_writing(site):
    os.unlink(site.gains)
    os.symlink(os.path.join("..", "elsewhere", "secret.yaml"), site.gains)
    before = snapshot(site.root)
    reload = site.trigger("/lti_controller/reload_gains")
    assert not reload.success
    assert reload.message.startswith("gains_file:") and "symbolic link" in reload.message
    assert "TOKEN-4f1c" not in reload.message and "root:x" not in reload.message
    np.testing.assert_array_equal(site.controller.K, K_A)  # the K in force stays
    reply = site.trigger("/gain_synthesis/synthesize", SYNTH_WAIT)
    assert not reply.success
    assert reply.message.startswith("gains_file:") and "symbolic link" in reply.message
    assert snapshot(site.root) == before  # nothing written, the link left as it was


def test_a_link_within_the_folder_is_followed(site):
    sibling = os.path.join(os.path.dirname(site.gains), "gains_v2.yaml")
    os.replace(site.gains, sibling)
    os.symlink("gains_v2.yaml", site.gains)
    reload = site.trigger("/lti_controller/reload_gains")
    assert reload.success, reload.message


def test_a_reload_error_names_the_parameter_and_the_kind_not_the_text(site):
    with open(site.gains, "w", encoding="utf-8") as fh:
        fh.write(f"lti_controller: {{ros__parameters: [{SECRET}\n")
    reload = site.trigger("/lti_controller/reload_gains")
    assert not reload.success
    assert reload.message.startswith("gains_file ") and "malformed YAML" in reload.message
    assert "line" in reload.message and "column" in reload.message
    assert "TOKEN-4f1c" not in reload.message and "root:x" not in reload.message


def test_a_scenario_link_out_of_its_folder_is_refused(site):
    os.unlink(site.scenario)
    os.symlink(site.secret, site.scenario)
    before = snapshot(site.root)
    reply = site.trigger("/gain_synthesis/synthesize", SYNTH_WAIT)
    assert not reply.success
    assert reply.message.startswith("scenario_file:") and "symbolic link" in reply.message
    assert "TOKEN-4f1c" not in reply.message
    assert snapshot(site.root) == before
