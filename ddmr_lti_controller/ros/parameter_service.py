"""
The parameter services of every node, with each request checked before it is used.

rclpy's own :class:`rclpy.parameter_service.ParameterService` turns every
``rcl_interfaces/Parameter`` of a ``set_parameters`` request into a
:class:`rclpy.parameter.Parameter` *outside* its ``try``: a request whose
``ParameterValue.type`` is not a parameter type (42, say) raises ``ValueError`` out of
the service callback, through the executor, and ended the node (rclpy 7.1.6). Any client
on the domain could stop a robot with one message.

:class:`GuardedParameterService` serves the same six services with the same types,
names and QoS, so ``ros2 param`` and every client work unchanged, and checks a request
before any work is done for it:

* at most :data:`MAX_PARAMETERS` parameters per set request and :data:`MAX_NAMES` names
  per get / describe / get-types / list request;
* a name of at most :data:`MAX_NAME_LENGTH` characters;
* a known ``ParameterValue.type``, and a value of at most :data:`MAX_ARRAY_LENGTH`
  elements or :data:`MAX_STRING_LENGTH` characters (no parameter of these nodes is
  larger);
* at most :data:`MAX_CHANGE_RATE` set requests per second (:class:`ChangeRate`, a token
  bucket of :data:`MAX_CHANGE_BURST`; one token per request, whatever it sets, so that
  ``ros2 param load`` of a whole file is one request); a request beyond that is refused at
  once, before any callback runs. The controller's ``~/reload_gains`` takes its tokens
  from the same bucket. An applied change costs the node its callbacks and a
  ``/parameter_events`` message: a stream of 1,000 valid changes per second delayed the
  controller's timers by up to 0.35-0.95 s, a stream of refused ones by 0.06 s;
* and it answers every request: whatever goes wrong while a value is applied becomes a
  ``successful: false`` result with the reason, logged, never an exception.

The node's own on-set callback then judges the value (:mod:`.params`). The request itself
is deserialised by rclpy before this code sees it; its size is bounded only by the
middleware (see the threat model in ``docs/safety.md``).
"""
from __future__ import annotations

import time

from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService

from .throttle import Throttled

#: Parameters in one set / set-atomically request (the nodes declare fewer than 40).
MAX_PARAMETERS = 64
#: Names in one get / describe / get-types request, prefixes in one list request.
MAX_NAMES = 256
#: Characters of a parameter name.
MAX_NAME_LENGTH = 256
#: Elements of an array value.
MAX_ARRAY_LENGTH = 1024
#: Characters of a string value, and of each string of a string array.
MAX_STRING_LENGTH = 4096
#: Minimum interval [s] between two warnings about refused requests.
WARN_THROTTLE = 1.0
#: Sustained rate [1/s] of set requests from outside that may change parameters.
MAX_CHANGE_RATE = 20.0
#: Set requests that may come at once before :data:`MAX_CHANGE_RATE` applies.
MAX_CHANGE_BURST = 20

_ARRAY_FIELDS = {
    ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
    ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
}
_KNOWN_TYPES = {t.value for t in Parameter.Type}


def parameter_problem(msg) -> str | None:
    """
    Return why an ``rcl_interfaces/Parameter`` message cannot be applied, or None.

    Checks the name's length, the type code and the value's size; the value itself is
    for the node's on-set callback to judge.
    """
    name = msg.name
    if len(name) > MAX_NAME_LENGTH:
        return f"parameter name of {len(name)} characters, longer than {MAX_NAME_LENGTH}"
    kind = msg.value.type
    if kind not in _KNOWN_TYPES:
        return f"parameter {name!r}: {kind} is not a ParameterValue type"
    if kind == ParameterType.PARAMETER_STRING and len(msg.value.string_value) > MAX_STRING_LENGTH:
        return (f"parameter {name!r}: a string of {len(msg.value.string_value)} characters, "
                f"longer than {MAX_STRING_LENGTH}")
    field = _ARRAY_FIELDS.get(kind)
    if field is not None:
        values = getattr(msg.value, field)
        if len(values) > MAX_ARRAY_LENGTH:
            return (f"parameter {name!r}: an array of {len(values)} elements, more than "
                    f"{MAX_ARRAY_LENGTH}")
        if kind == ParameterType.PARAMETER_STRING_ARRAY and any(
                len(s) > MAX_STRING_LENGTH for s in values):
            return f"parameter {name!r}: a string longer than {MAX_STRING_LENGTH} characters"
    return None


class GuardedParameterService(ParameterService):
    """The six parameter services of ``node`` with bounded, always-answered requests."""

    def __init__(self, node, rate: "ChangeRate"):
        super().__init__(node)
        self._warn = Throttled(node.get_logger(), WARN_THROTTLE)
        self._warn_rate = Throttled(node.get_logger(), WARN_THROTTLE)
        self._rate = rate

    def _refused(self, reason: str) -> SetParametersResult:
        self._warn(f"parameter request refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def _over_rate(self):
        """Return the refusal of a request over the change rate, or None (a token taken)."""
        if self._rate.take():
            return None
        reason = self._rate.refusal("parameter change")
        self._warn_rate(f"parameter request refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def _apply(self, messages) -> SetParametersResult:
        """Check, convert and apply ``messages`` as one atomic change."""
        for msg in messages:
            reason = parameter_problem(msg)
            if reason is not None:
                return self._refused(reason)
        try:
            params = [Parameter.from_parameter_msg(msg) for msg in messages]
            return self._get_node().set_parameters_atomically(params)
        except Exception as exc:  # noqa: BLE001 - a request never ends the node
            return self._refused(f"{type(exc).__name__}: {str(exc)[:300]}")

    def _set_parameters_callback(self, request, response):
        if len(request.parameters) > MAX_PARAMETERS:
            refused = self._refused(f"{len(request.parameters)} parameters in one request, "
                                    f"more than {MAX_PARAMETERS}")
            response.results = [refused] + [SetParametersResult(successful=False)] * (
                len(request.parameters) - 1)  # the reason once: no reply larger than asked
            return response
        over = self._over_rate()
        if over is not None:
            response.results = [over] + [SetParametersResult(successful=False)] * (
                len(request.parameters) - 1)
            return response
        response.results = [self._apply([msg]) for msg in request.parameters]
        return response

    def _set_parameters_atomically_callback(self, request, response):
        if len(request.parameters) > MAX_PARAMETERS:
            response.result = self._refused(f"{len(request.parameters)} parameters in one "
                                            f"request, more than {MAX_PARAMETERS}")
            return response
        response.result = self._over_rate() or self._apply(request.parameters)
        return response

    def _bounded(self, names, callback, request, response):
        """Answer an empty response to a request naming too many or too long names."""
        if len(names) > MAX_NAMES or any(len(n) > MAX_NAME_LENGTH for n in names):
            self._warn(f"parameter request of {len(names)} names refused (at most "
                       f"{MAX_NAMES} names of {MAX_NAME_LENGTH} characters)")
            return response
        try:
            return callback(request, response)
        except Exception as exc:  # noqa: BLE001 - a request never ends the node
            self._warn(f"parameter request failed: {type(exc).__name__}: {str(exc)[:300]}")
            return type(response)()

    def _describe_parameters_callback(self, request, response):
        return self._bounded(request.names, super()._describe_parameters_callback, request,
                             response)

    def _get_parameters_callback(self, request, response):
        return self._bounded(request.names, super()._get_parameters_callback, request,
                             response)

    def _get_parameter_types_callback(self, request, response):
        return self._bounded(request.names, super()._get_parameter_types_callback, request,
                             response)

    def _list_parameters_callback(self, request, response):
        return self._bounded(request.prefixes, super()._list_parameters_callback, request,
                             response)


class ChangeRate:
    """
    The token bucket of the requests from outside that change a node's state.

    :data:`MAX_CHANGE_BURST` requests at once, :data:`MAX_CHANGE_RATE` per second
    sustained; :meth:`take` returns False when none is left.
    """

    def __init__(self, rate: float = MAX_CHANGE_RATE, burst: int = MAX_CHANGE_BURST):
        self.rate, self.burst = float(rate), float(burst)
        self._tokens, self._refilled = self.burst, time.monotonic()

    def take(self) -> bool:
        """Take a token (False: none left; nothing taken)."""
        now = time.monotonic()
        self._tokens = min(self.burst, self._tokens + (now - self._refilled) * self.rate)
        self._refilled = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def refusal(self, what: str) -> str:
        """Return the reason given to a request over the rate."""
        return (f"more than {self.rate:g} {what} requests per second; not applied, try again "
                "later")


def start_parameter_services(node, rate: ChangeRate) -> GuardedParameterService:
    """
    Serve ``node``'s parameters through :class:`GuardedParameterService`, limited by ``rate``.

    ``node`` must have been created with ``start_parameter_services=False``.
    """
    node._parameter_service = GuardedParameterService(node, rate)
    return node._parameter_service
