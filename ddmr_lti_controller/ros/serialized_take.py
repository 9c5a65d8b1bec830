"""
Take a subscription's serialised messages without holding Python's GIL.

rclpy's own take (``Subscription.take_message``, also for ``raw=True``) holds the GIL
while rcl copies the message out of the middleware. For a large message that is long:
an 80 MB Path takes about 0.23 s to copy on the reference machine, and every other
thread of the process, the control loop among them, waits that long. Calls through
:mod:`ctypes` release the GIL, so :class:`SerializedTake` calls rcl's
``rcl_take_serialized_message`` that way: the copy runs beside the control loop, and a
message longer than the caller's bound is dropped without ever becoming a Python object.

The subscription is created by rclpy as usual (its name, remapping, QoS and graph entry
stay rclpy's) in a callback group in which rclpy's Python executors never wait on or run
a subscription (:class:`NeverExecuted`), so that only this class takes from it. (The
C++ ``rclpy.experimental.EventsExecutor`` ignores callback groups and takes the messages
itself; the caller then receives them through the subscription's callback instead.)

The structures passed to rcl are rcutils' byte array (``rcutils_uint8_array_t``) and
allocator, whose layouts have been the same in every ROS 2 release; :func:`available`
says whether the libraries could be bound.
"""
from __future__ import annotations

import ctypes
import weakref
from typing import Optional

from rclpy.callback_groups import CallbackGroup
from rclpy.subscription import Subscription

RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401  # nothing to take
MESSAGE_INFO_BYTES = 512  # room for rmw_message_info_t (about 80 bytes in Jazzy)


class NeverExecuted(CallbackGroup):
    """
    A callback group whose subscriptions no Python executor waits on or runs.

    Its other entities (the subscription's QoS event handlers, which rclpy puts in the
    subscription's group) run as in a reentrant group, so that a QoS mismatch is still
    reported.
    """

    def can_execute(self, entity) -> bool:  # noqa: D102 - rclpy's CallbackGroup API
        return not isinstance(entity, Subscription)

    def beginning_execution(self, entity) -> bool:  # noqa: D102
        return not isinstance(entity, Subscription)

    def ending_execution(self, entity) -> None:  # noqa: D102
        pass


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _ErrorString(ctypes.Structure):  # rcutils_error_string_t
    _fields_ = [("str", ctypes.c_char * 1024)]


class _ByteArray(ctypes.Structure):  # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.c_void_p), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


def _bind():
    """Return (librcl, librcutils), the functions used typed; rclpy has loaded both."""
    import rclpy.impl.implementation_singleton  # noqa: F401 - loads librcl, librcutils

    rcl, rcutils = ctypes.CDLL("librcl.so"), ctypes.CDLL("librcutils.so")
    rcutils.rcutils_get_default_allocator.restype = _Allocator
    rcutils.rcutils_get_default_allocator.argtypes = []
    rcutils.rcutils_uint8_array_init.argtypes = [
        ctypes.POINTER(_ByteArray), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
    rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_ByteArray)]
    rcutils.rcutils_get_error_string.restype = _ErrorString
    rcutils.rcutils_get_error_string.argtypes = []
    rcutils.rcutils_reset_error.restype = None
    rcutils.rcutils_reset_error.argtypes = []
    rcl.rcl_take_serialized_message.argtypes = [
        ctypes.c_void_p, ctypes.POINTER(_ByteArray), ctypes.c_void_p, ctypes.c_void_p]
    for function in (rcl.rcl_take_serialized_message, rcutils.rcutils_uint8_array_init,
                     rcutils.rcutils_uint8_array_fini):
        function.restype = ctypes.c_int  # rcl_ret_t, rcutils_ret_t
    return rcl, rcutils


try:
    _RCL, _RCUTILS = _bind()
    _BIND_ERROR = ""
except (OSError, AttributeError) as exc:  # not a Linux rcl build this module knows
    _RCL = _RCUTILS = None
    _BIND_ERROR = f"{type(exc).__name__}: {exc}"


def available() -> str:
    """Return ``""`` if rcl could be bound, else why not (the caller then uses rclpy's take)."""
    return _BIND_ERROR


class SerializedTake:
    """
    Take serialised messages from ``subscription`` outside the GIL (module docstring).

    Use from one thread at a time. The buffer keeps the capacity of the largest message
    kept; after a message longer than ``max_bytes`` it is released, and it is released
    when this object is (or at :meth:`close`). ``max_bytes`` must be below 2**31 - 1:
    the copy into Python takes a C ``int`` length.
    """

    def __init__(self, subscription, max_bytes: int):
        if _RCL is None:
            raise RuntimeError(f"rcl could not be bound: {_BIND_ERROR}")
        if not 0 <= int(max_bytes) < 2**31 - 1:
            raise ValueError(f"max_bytes must be in [0, 2**31 - 1), got {max_bytes}")
        self._sub, self.max_bytes = subscription, int(max_bytes)
        self._info = ctypes.create_string_buffer(MESSAGE_INFO_BYTES)
        self._array = _ByteArray()
        self._allocator = _RCUTILS.rcutils_get_default_allocator()
        self._init()
        self._finalizer = weakref.finalize(self, _release, self._array)

    def _init(self) -> None:
        ret = _RCUTILS.rcutils_uint8_array_init(ctypes.byref(self._array), 0,
                                                ctypes.byref(self._allocator))
        if ret != RCL_RET_OK:
            raise RuntimeError(f"rcutils_uint8_array_init failed ({ret})")

    def take(self) -> Optional[tuple[int, Optional[bytes]]]:
        """
        Take the next message: ``None`` if there is none, else ``(length, data)``.

        ``data`` is the serialised message, or ``None`` if ``length`` [bytes] is over
        ``max_bytes`` (the message is then dropped without a copy into Python; the
        middleware has copied it once already to learn its length).

        Raises
        ------
        RuntimeError
            When rcl fails otherwise than with nothing to take (its error message).
        rclpy._rclpy_pybind11.InvalidHandle
            When the subscription has been destroyed.

        """
        with self._sub.handle:  # the subscription stays alive during the call
            ret = _RCL.rcl_take_serialized_message(self._sub.handle.pointer,
                                                   ctypes.byref(self._array), self._info, None)
        if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if ret != RCL_RET_OK:
            text = _RCUTILS.rcutils_get_error_string().str.decode(errors="replace")
            _RCUTILS.rcutils_reset_error()
            raise RuntimeError(f"rcl_take_serialized_message failed ({ret}): {text}")
        length = int(self._array.buffer_length)
        if length > self.max_bytes:
            self.close()
            self._init()
            return length, None
        return length, ctypes.string_at(self._array.buffer, length)

    def close(self) -> None:
        """Release the buffer (idempotent)."""
        _release(self._array)


def _release(array: _ByteArray) -> None:
    if array.buffer:
        _RCUTILS.rcutils_uint8_array_fini(ctypes.byref(array))
        array.buffer = None
