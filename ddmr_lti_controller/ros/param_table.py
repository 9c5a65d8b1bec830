"""
The machinery of the parameter tables, and the name rules they share.

One :class:`Param` per parameter, one :class:`ParamTable` per node.

Every parameter is one :class:`Param`: its default, description, read-only flag and
rules (a numeric range, a set of choices, an array length, an extra check). From
that one definition come

* the :class:`rcl_interfaces.msg.ParameterDescriptor` the node declares it with (the
  range as ``floating_point_range``/``integer_range``, choices and array rules as
  ``additional_constraints``, the read-only flag);
* the check that the node's on-set callback runs at start and at runtime (a rejected
  value keeps the old one, the reason names the parameter);
* the row of the node's table in ``docs/nodes.md`` (:meth:`ParamTable.markdown`).

The tables themselves are :mod:`.params`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidNamespaceException
from rclpy.parameter import Parameter
from rclpy.validate_namespace import validate_namespace

from ..validation import number_problem

#: Markdown markers around each node's table.
BEGIN, END = "<!-- parameters:{node} -->", "<!-- /parameters -->"


#: Longest frame id or node name [characters].
MAX_NAME_LENGTH = 128
#: The characters of a frame id (tf2 and REP 105 names: letters, digits, ``_ / . -``).
_FRAME_RE = re.compile(r"[A-Za-z0-9_./-]+")
#: The characters of a node name as ``controller_nodes`` takes it (ROS names, ``~``).
_NODE_RE = re.compile(r"[A-Za-z0-9_/~]+")


def _name_problem(value, pattern, what: str) -> Optional[str]:
    text = str(value)
    if len(text) > MAX_NAME_LENGTH:
        return f"must be at most {MAX_NAME_LENGTH} characters, got {len(text)}"
    if not pattern.fullmatch(text):
        return f"must be a non-empty {what}, got {text[:40]!r}"
    return None


def frame_name(value) -> Optional[str]:
    """Frame ids: 1 to :data:`MAX_NAME_LENGTH` characters of ``A-Z a-z 0-9 _ / . -``."""
    return _name_problem(value, _FRAME_RE, "frame id of letters, digits and _ / . -")


def node_name(value) -> Optional[str]:
    """Node names: 1 to :data:`MAX_NAME_LENGTH` characters of ``A-Z a-z 0-9 _ / ~``."""
    return _name_problem(value, _NODE_RE, "node name of letters, digits and _ / ~")


def path_value(value) -> Optional[str]:
    """Return a file path parameter: no NUL or newline (empty means: not set)."""
    if any(c in str(value) for c in "\0\n"):
        return f"must be a file path, got {value!r}"
    return None


#: Most controllers one synthesis node notifies.
MAX_CONTROLLER_NODES = 64


def _list_problem(value, most: int, what: str, entry: Callable) -> Optional[str]:
    """Why a list of 1 to ``most`` ``what`` fails, naming the first bad entry, or None."""
    names = list(value)
    if not names:
        return f"must name at least one {what}"
    if len(names) > most:
        return f"must name at most {most} {what}s, got {len(names)}"
    for name in names:
        reason = entry(name)
        if reason is not None:
            return f"entry {name[:40]!r} {reason}"
    return None


def node_names(value) -> Optional[str]:
    """Return a non-empty list of node names."""
    return _list_problem(value, MAX_CONTROLLER_NODES, "node", node_name)


#: Most robots one fleet process hosts.
MAX_ROBOTS = 256


def absolute_namespace(name: str) -> Optional[str]:
    """Why ``name`` is no absolute namespace of rcl's rules (``/robot_7``), or None."""
    try:
        ok = 0 < len(name) <= MAX_NAME_LENGTH and name.startswith("/") and name != "/"
        ok = ok and validate_namespace(name)  # rcl's rules: raises with the reason
    except InvalidNamespaceException as exc:
        ok, why = False, str(exc).split("\n")[0]
    else:
        why = f"1 to {MAX_NAME_LENGTH} characters, not the root"
    return None if ok else f"must be an absolute namespace such as /robot_7 ({why})"


def namespaces_problem(value) -> Optional[str]:
    """``robots``: 1 to :data:`MAX_ROBOTS` distinct absolute namespaces."""
    reason = _list_problem(value, MAX_ROBOTS, "robot namespace", absolute_namespace)
    if reason is not None:
        return reason
    names = list(value)
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        return f"names a namespace more than once: {twice[:5]}"
    return None


@dataclass(frozen=True)
class Param:
    """
    One parameter of a node.

    Attributes
    ----------
    name : str
    default : object
        The default value, or a :class:`rclpy.parameter.Parameter.Type`: then the
        parameter is declared with that type and is not set unless an override sets it.
    description : str
    read_only : bool
        Cannot change while the node runs.
    range : tuple (low, high) or None
        Closed range of a number, or of every element of a number array.
    choices : tuple of str or None
        The allowed strings.
    length : int or None
        Exact length of an array.
    check : callable or None
        Extra rule, ``check(value) -> reason or None``.
    constraint : str or None
        Words for a rule the fields above do not express (in the descriptor and docs/nodes.md).
    ceiling : bool
        A limit that protects the robot: at runtime it may be lowered, never raised above
        the value the node started with.

    """

    name: str
    default: object
    description: str
    read_only: bool = False
    range: Optional[tuple] = None
    choices: Optional[tuple] = None
    length: Optional[int] = None
    check: Optional[Callable] = None
    constraint: Optional[str] = None
    ceiling: bool = False

    @property
    def is_array(self) -> bool:
        return isinstance(self.default, (list, tuple)) or self.default in (
            Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY,
            Parameter.Type.INTEGER_ARRAY)

    @property
    def is_integer(self) -> bool:
        return isinstance(self.default, int) and not isinstance(self.default, bool)

    def rules(self) -> str:
        """Return the rules in words (docs/nodes.md column, ``additional_constraints``)."""
        parts = []
        if self.choices:
            parts.append("one of: " + ", ".join(self.choices))
        if self.range is not None:
            low, high = self.range
            span = f"[{low:g}, {high:g}]" if not self.is_integer else f"[{low}, {high}]"
            parts.append(("every entry in " if self.is_array else "") + span)
        if self.length is not None:
            parts.append(f"exactly {self.length} numbers")
        if self.constraint:
            parts.append(self.constraint)
        if self.ceiling:
            parts.append("at runtime at most its value at start")
        return "; ".join(parts)

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.range is not None and not self.is_array:
            low, high = self.range
            if self.is_integer:
                desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                   step=1)]
            else:
                desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                to_value=float(high), step=0.0)]
        text = self.rules()
        if text and (self.is_array or self.choices or self.constraint or self.ceiling):
            desc.additional_constraints = text
        return desc

    def problem(self, value) -> Optional[str]:
        """Why ``value`` is not acceptable (a phrase after the name), or None."""
        if value is None:
            return None  # not set (only allowed where the default is a type)
        if self.choices is not None and value not in self.choices:
            return f"must be one of {list(self.choices)}, got {value!r}"
        if self.is_array and not isinstance(value, str):
            values = list(value)
            if self.length is not None and len(values) != self.length:
                return f"must have exactly {self.length} values, got {len(values)}: {values}"
            if self.range is not None:
                for i, v in enumerate(values):
                    reason = number_problem(v, low=self.range[0], high=self.range[1])
                    if reason is not None:
                        return f"[{i}] {reason}"
        elif self.range is not None:
            reason = number_problem(value, low=self.range[0], high=self.range[1],
                                    integer=self.is_integer)
            if reason is not None:
                return reason
        return self.check(value) if self.check is not None else None

    def default_text(self) -> str:
        if isinstance(self.default, Parameter.Type):
            return "(not set)"
        return f"`{self.default!r}`"


class ParamTable:
    """The parameters of one node, in declaration order."""

    def __init__(self, node: str, params: list):
        self.node = node
        self.params = {p.name: p for p in params}

    def __getitem__(self, name: str) -> Param:
        return self.params[name]

    def __iter__(self):
        return iter(self.params.values())

    def declare(self, node, names=None, values: Optional[dict] = None, fixed=()) -> None:
        """
        Declare ``names`` (default: all not yet declared) on ``node``.

        ``values`` replace defaults; a name in ``fixed`` takes its value from ``values``
        even over a ``-p``/``--params-file`` override (e.g. a gains file's K).
        """
        values = values or {}
        for name in (names if names is not None else list(self.params)):
            if node.has_parameter(name):
                continue
            p = self.params[name]
            node.declare_parameter(name, values.get(name, p.default), p.descriptor(),
                                   ignore_override=name in fixed)

    def validate(self, params, special: Optional[Callable] = None,
                 start: Optional[dict] = None) -> SetParametersResult:
        """
        Return the on-set-parameters verdict for ``params`` (rclpy Parameter objects).

        ``special(param)`` may judge a parameter itself: a reason rejects it, ``""``
        accepts it, None leaves it to the table's rules. ``start`` holds the values at
        start of the :attr:`Param.ceiling` limits (empty while the node declares them).
        """
        for param in params:
            verdict = special(param) if special is not None else None
            if verdict is None and param.name in self.params:
                rule = self.params[param.name]
                reason = rule.problem(param.value)
                if reason is None and rule.ceiling and start and param.name in start \
                        and param.value > start[param.name]:
                    reason = (f"may be lowered at runtime, not raised above its value at start "
                              f"({start[param.name]}), got {param.value!r}")
                verdict = None if reason is None else (
                    reason if reason.startswith(param.name) else f"{param.name} {reason}")
            if verdict:
                return SetParametersResult(successful=False, reason=verdict)
        return SetParametersResult(successful=True)

    def values(self, node) -> dict:
        """Name -> current value of every declared parameter of the table (None: not set)."""
        out = {}
        for name in self.params:
            p = node.get_parameter_or(name, None)
            out[name] = None if p is None else p.value
        return out

    def markdown(self) -> str:
        """Return the Markdown table of this node (docs/nodes.md)."""
        rows = ["| parameter | default | rules | read-only | description |",
                "|---|---|---|---|---|"]
        for p in self:
            rows.append(f"| `{p.name}` | {p.default_text()} | {p.rules()} | "
                        f"{'yes' if p.read_only else ''} | {p.description} |")
        return "\n".join(rows)


def with_tables(text: str, tables) -> str:
    """``text`` (Markdown) with each table of ``tables`` between its markers regenerated."""
    for table in tables:
        begin = BEGIN.format(node=table.node)
        start = text.index(begin) + len(begin)
        stop = text.index(END, start)
        text = text[:start] + "\n" + table.markdown() + "\n" + text[stop:]
    return text
