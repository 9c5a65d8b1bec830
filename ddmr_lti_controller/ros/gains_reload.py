"""
The controller's ``~/reload_gains`` service (std_srvs/Trigger): re-read ``gains_file``.

The file must be made for the features, observation, feed-forward, robot and control
period the node runs (:func:`ddmr_lti_controller.gains.load_compatible_gains`); its K,
saturation and speed limit are then applied as one atomic parameter change, which the
node's on-set callback validates. Any refusal names the reason, and the K in force stays.

``gains_file`` is read-only, so a reload reads the file the node was started with, and a
symbolic link put in its place that leads out of its folder is refused
(:func:`resources.confined_path`). The answer names ``gains_file`` and the kind of
failure; a YAML error gives its position, never the text around it.
"""
from __future__ import annotations

from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ..gains import GainsFileError, load_compatible_gains
from ..resources import ResourceError, resolve_confined

#: Parameters a reload may change at runtime (the rest must match the running node).
RELOADED = ("gain_matrix", "saturation", "max_wheel_speed")


class GainsReload:
    """
    The service of ``node``.

    ``running()`` gives the running (features, robot, period, feed-forward, compensation).
    """

    def __init__(self, node, running):
        self._node, self._running = node, running
        self._srv = node.create_service(Trigger, "~/reload_gains", self._on_request)

    def reload(self) -> tuple[bool, str]:
        """Re-read ``gains_file`` and apply it; return ``(success, message)``."""
        node = self._node
        path = str(node.get_parameter("gains_file").value)
        if not path:
            return False, "gains_file is not set"
        try:
            gains = load_compatible_gains(resolve_confined(path, "gains_file"), node.get_name(),
                                          *self._running())
        except ResourceError as exc:  # already names the parameter
            return False, f"{exc}; the previous K stays in force"
        except GainsFileError as exc:
            return False, f"gains_file {exc}; the previous K stays in force"
        result = node.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in gains.parameters().items()
             if name in RELOADED])
        if not result.successful:
            return False, f"{path}: rejected: {result.reason}; the previous K stays in force"
        node.gains_loaded(f"gains_file {path}")  # its header describes the K in force again
        return True, f"loaded K = {node.core.K.tolist()} from {path}"

    def _on_request(self, request, response):
        rate = getattr(self._node, "change_rate", None)
        if rate is not None and not rate.take():  # re-reading and applying the file costs
            response.success, response.message = False, rate.refusal("reload_gains")
            return response
        response.success, response.message = self.reload()
        log = self._node.get_logger()
        if response.success:  # (rclpy wants one severity per call site)
            log.info(f"reload_gains: {response.message}")
        else:
            log.warning(f"reload_gains failed: {response.message}")
        return response
