"""
The one rule for numbers that come from outside: files, parameters, messages.

Scenario files, gains files, node parameters and the robot model all check their
numbers here, so "a finite number > 0" means the same everywhere and every
message reads alike (``must be > 0, got -1.0``). Nothing here imports ROS.
"""
from __future__ import annotations

import math

#: Largest magnitude of a number from outside [in its unit: m, s, rad, ...]: beyond it
#: no value is physical here, and J and the controller's arithmetic stay finite.
MAX_MAGNITUDE = 1e10


def number(value, *, positive: bool = False, nonnegative: bool = False, integer: bool = False,
           low=None, high=None, max_magnitude=None):
    """
    Check ``value`` and return it as a float (an int with ``integer``).

    Parameters
    ----------
    value : object
        The candidate. ``bool`` is refused (``True`` is no number of a robot).
    positive, nonnegative : bool
        Require ``> 0`` or ``>= 0``.
    integer : bool
        Require a whole number (``3.0`` is accepted as ``3``).
    low, high : float, optional
        Closed bounds ``low <= value <= high``.
    max_magnitude : float, optional
        Refuse ``|value| > max_magnitude`` (also for huge integers, before any float
        conversion could overflow).

    Raises
    ------
    ValueError
        With the reason, a phrase that follows the name of the value
        (``"must be > 0, got -1.0"``).

    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected a number, got {value!r}")
    if max_magnitude is not None and isinstance(value, int) and abs(value) > max_magnitude:
        raise ValueError(f"magnitude above {max_magnitude:g}, got {str(value)[:30]}...")
    if integer:
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"expected a finite number, got {value!r}")
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f"expected a whole number, got {value!r}")
        value = int(value)
    as_float = float(value)
    if not math.isfinite(as_float):
        raise ValueError(f"expected a finite number, got {value!r}")
    if max_magnitude is not None and abs(as_float) > max_magnitude:
        raise ValueError(f"magnitude above {max_magnitude:g} (not a physical value here), "
                         f"got {value!r}")
    if positive and not as_float > 0:
        raise ValueError(f"must be > 0, got {value!r}")
    if nonnegative and not as_float >= 0:
        raise ValueError(f"must be >= 0, got {value!r}")
    if low is not None and as_float < low:
        raise ValueError(f"must be >= {low}, got {value!r}")
    if high is not None and as_float > high:
        raise ValueError(f"must be <= {high}, got {value!r}")
    return value if integer else as_float


def number_problem(value, **rules):
    """Return the reason why ``value`` breaks ``rules`` (those of :func:`number`), or None."""
    try:
        number(value, **rules)
    except ValueError as exc:
        return str(exc)
    return None


def yaml_error_summary(exc: Exception) -> str:
    """
    Describe a YAML parse error by its kind and position, without quoting the text.

    PyYAML's own message shows the offending line of the document; a node that reports
    errors over a service must not echo a file's contents, so only the problem
    (``"could not find expected ':'"``) and ``line L, column C`` are kept.
    """
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    if problem is None:
        return type(exc).__name__
    where = "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"
    return f"{problem}{where}"
