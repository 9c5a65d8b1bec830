"""
In-process tests of the ``gain_synthesis`` node with a running ``lti_controller``.

Both nodes and a probe share one MultiThreadedExecutor (the synthesize callback waits
for its worker thread while the executor keeps serving the controller) in a fresh
context; every wait is bounded. The scenario is a shortened copy (12 s, 30 steps) of
the paper scenario, so a synthesis takes a fraction of a second.
"""
from __future__ import annotations

import json
import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains, load_gains, write_gains  # noqa: E402
from ddmr_lti_controller.ros import synthesis_node  # noqa: E402
from ddmr_lti_controller.ros.synthesis_node import GainSynthesisNode  # noqa: E402
from ddmr_lti_controller.synthesis import SynthesisError  # noqa: E402
from helpers import write_scenario  # noqa: E402
from ros_helpers import (K_A, ROBOT, WAIT, ControllerHarness, expected_u, odom_msg,  # noqa: E402
                         spin_until)

SYNTH_WAIT = 60.0  # bound [s] for one synthesis on a loaded machine
SERVICE = "/gain_synthesis/synthesize"


@pytest.fixture
def setup(ros_context, tmp_path):
    """Harness with a MultiThreadedExecutor, a gains file holding K_A, a scenario file."""
    h = ControllerHarness(ros_context, MultiThreadedExecutor(num_threads=4, context=ros_context))
    gains_path = str(tmp_path / "gains.yaml")
    write_gains(gains_path, Gains(K_A, Features(), "clip", ROBOT, 0.4), header="initial K_A")
    scenario = write_scenario(tmp_path, duration=12.0, n_starts=2)
    try:
        yield h, gains_path, scenario
    finally:
        h.close()


def start_synthesis(h: ControllerHarness, node_name: str = "gain_synthesis",
                    **params) -> GainSynthesisNode:
    node = GainSynthesisNode(context=h.context, node_name=node_name,
                             parameter_overrides=[Parameter(k, value=v)
                                                  for k, v in params.items()])
    h.add(node)
    return node


def test_synthesize_rewrites_file_and_running_controller_uses_new_K(setup):
    h, gains_path, scenario = setup
    ctrl = h.start(gains_file=gains_path)
    np.testing.assert_array_equal(ctrl.K, K_A)
    synth = start_synthesis(h, scenario_file=scenario, gains_file=gains_path, method="lbfgs")

    reply = h.call(Trigger, SERVICE, Trigger.Request(), timeout=SYNTH_WAIT)
    assert reply.success, reply.message
    summary = json.loads(reply.message)  # the ddmr-synthesize --json summary
    assert summary["method"] == "lbfgs" and summary["gains_file"] == gains_path
    assert np.isfinite(summary["J"]) and summary["J"] < summary["initial_J"]
    K_new = np.array(summary["K"])
    assert K_new.shape == (2, 3) and not np.allclose(K_new, K_A)
    np.testing.assert_array_equal(load_gains(gains_path).K, K_new)
    # the controller was told before the answer came back
    assert synth.last_reload is not None and synth.last_reload[0][1], synth.last_reload
    assert summary["reload"] == [{"controller": "lti_controller", "success": True,
                                  "message": synth.last_reload[0][2]}]
    np.testing.assert_array_equal(ctrl.K, K_new)
    q = (-1.2, 0.3, 0.4)
    u, _ = h.exchange(odom_msg(*q))
    np.testing.assert_allclose(u, expected_u(K_new, q), atol=1e-12)
    # a freshly started controller loads the new K from the file
    fresh = h.start(node_name="lti_controller_fresh", gains_file=gains_path)
    np.testing.assert_array_equal(fresh.K, K_new)


def test_second_call_while_running_answers_busy(setup, monkeypatch):
    h, gains_path, scenario = setup
    started, release = threading.Event(), threading.Event()
    real = synthesis_node.run_synthesis

    def slow_run_synthesis(*args, **kwargs):
        started.set()
        release.wait(SYNTH_WAIT)  # bounded
        return real(*args, **kwargs)

    monkeypatch.setattr(synthesis_node, "run_synthesis", slow_run_synthesis)
    synth = start_synthesis(h, scenario_file=scenario, gains_file=gains_path,
                            controller_nodes=["no_such_controller"], reload_timeout=0.2)
    client = h.probe.create_client(Trigger, SERVICE)
    try:
        assert spin_until(h.executor, client.service_is_ready, WAIT)
        first = client.call_async(Trigger.Request())
        assert spin_until(h.executor, started.is_set, WAIT), "synthesis did not start"
        assert synth.busy
        second = h.call(Trigger, SERVICE, Trigger.Request())
        assert second.success is False and second.message == "busy"
        release.set()
        assert spin_until(h.executor, first.done, SYNTH_WAIT)
        assert first.result().success, first.result().message
        assert not synth.busy
        # no controller running: the file is written anyway, the notification failed softly
        assert synth.last_reload is not None and not synth.last_reload[0][1]
        assert not np.allclose(load_gains(gains_path).K, K_A)
    finally:
        release.set()
        h.probe.destroy_client(client)


def test_failing_synthesis_leaves_file_byte_identical(setup, tmp_path, monkeypatch):
    h, gains_path, scenario = setup
    ctrl = h.start(gains_file=gains_path)
    before = open(gains_path, "rb").read()
    bad_scenario = tmp_path / "bad.yaml"
    bad_scenario.write_text(open(scenario).read().replace("duration: 12.0", "duration: -1.0"))
    synth = start_synthesis(h, scenario_file=str(bad_scenario), gains_file=gains_path)

    reply = h.call(Trigger, SERVICE, Trigger.Request(), timeout=SYNTH_WAIT)
    assert not reply.success and reply.message.startswith("scenario_file: scenario error")
    assert "duration" in reply.message
    # scenario_file is read-only: another node for another file
    missing = start_synthesis(h, "gain_synthesis_missing",
                              scenario_file=str(tmp_path / "missing.yaml"), gains_file=gains_path)
    reply = h.call(Trigger, "/gain_synthesis_missing/synthesize", Trigger.Request(),
                   timeout=SYNTH_WAIT)
    assert not reply.success and "cannot read" in reply.message

    def diverging(*args, **kwargs):
        raise SynthesisError("synthesis produced a gain whose cost is not finite")

    monkeypatch.setattr(synthesis_node, "run_synthesis", diverging)
    good = start_synthesis(h, "gain_synthesis_good", scenario_file=scenario, gains_file=gains_path)
    reply = h.call(Trigger, "/gain_synthesis_good/synthesize", Trigger.Request(),
                   timeout=SYNTH_WAIT)
    assert not reply.success and "not finite" in reply.message

    assert open(gains_path, "rb").read() == before
    np.testing.assert_array_equal(ctrl.K, K_A)
    for node in (synth, missing, good):
        assert node.last_reload is None  # the controller was never asked to reload
        assert not node.busy


@pytest.mark.parametrize("name,value", [("method", "newton"), ("n_starts", -1),
                                        ("controller_nodes", [""]),
                                        ("controller_nodes", ["a b"]), ("reload_timeout", 0.0)])
def test_invalid_parameters_rejected(ros_context, name, value):
    with pytest.raises(InvalidParameterValueException) as info:
        GainSynthesisNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])
    assert name in str(info.value)
    node = GainSynthesisNode(context=ros_context)
    try:
        old = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason
        assert node.get_parameter(name).value == old
    finally:
        node.destroy_node()
