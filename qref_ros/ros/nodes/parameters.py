"""
Declared ROS parameters from one table per node: descriptor, range, choices, validation.

A bad value is refused with one line naming the parameter, the value and what is allowed:
at start (the node exits with code 2) and at run time (the set is refused, the node stays up).

Besides type and range, a parameter's name says what its text must be, checked at start
before anything is created (``start_checks``): ``*_topic`` a valid ROS topic name (``*_topics``
a list of them), ``*_file`` a file that can be written (its directory exists and is
writable), and ``bag`` (with ``overwrite``) a bag directory that can be created, or replaced
when it is a bag and ``overwrite`` is true.
"""
from __future__ import annotations

from dataclasses import dataclass
import difflib
import math
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from qref_ros.checks import output_file, Refusal, refuse, show
from qref_ros.core.algorithms import ALGORITHMS, DEFAULT_ALGORITHM, OPTIONS
from qref_ros.core.models import MODELS, PARAMETERS
from qref_ros.ros import topics
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import NameValidationException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.validate_topic_name import validate_topic_name

EMPTY_LIST = 'ROS reads an empty list as no value'


@dataclass(frozen=True)
class Spec:
    """One parameter: default (its type is the parameter's type), meaning and what is allowed."""

    name: str
    default: Any
    description: str
    read_only: bool = True
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    """True when ``low`` itself is not allowed (e.g. dt > 0)."""
    choices: Tuple[str, ...] = ()
    high_open: bool = False
    """True when ``high`` itself is not allowed (e.g. half_angle < π)."""
    lengths: Tuple[int, ...] = ()
    """A number that may also be a list of one of these lengths (a value per axis)."""

    def allowed(self) -> str:
        """Human-readable rule, as used in the error messages."""
        kind = _type_name(self.default)
        if self.choices:
            return 'must be one of ' + ', '.join(self.choices)
        per = (' or a list of ' + ' or '.join(str(n) for n in self.lengths) + ' such values'
               if self.lengths else '')
        if self.low is not None or self.high is not None:
            low = '-inf' if self.low is None else f'{self.low:g}'
            high = 'inf' if self.high is None else f'{self.high:g}'
            bracket = '(' if self.low_open else '['
            closing = ')' if self.high_open else ']'
            return f'must be {_article(kind)} {kind} in {bracket}{low}, {high}{closing}{per}'
        return f'must be {_article(kind)} {kind}{per}'

    def check(self, value: Any) -> Optional[Refusal]:
        """Return the refusal of ``value``, or None when it is allowed."""
        if value is None:  # Type.NOT_SET: what rcl makes of `-p name:=[]`
            return refuse(self.name, [], f'{self.allowed()} ({EMPTY_LIST})')
        refused = refuse(self.name, value, self.allowed())
        if self.lengths and isinstance(value, list):
            one = Spec(self.name, self.default, self.description, low=self.low, high=self.high,
                       low_open=self.low_open, high_open=self.high_open)
            if len(value) not in self.lengths or any(one.check(v) for v in value):
                return refused
            return None
        expected = type(self.default)
        if isinstance(self.default, list):
            element = type(self.default[0])
            if not isinstance(value, list) or not all(
                    isinstance(x, element) and not isinstance(x, bool) for x in value):
                return refused
            return None
        if isinstance(value, bool) != (expected is bool) or not isinstance(value, expected):
            if not (expected is float and isinstance(value, int) and not isinstance(value, bool)):
                return refused
        if expected is float and not math.isfinite(float(value)):
            return refuse(self.name, value, f'{self.allowed()} (finite)')
        if self.choices and value not in self.choices:
            return refused
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return refused
        if self.high is not None and (value > self.high
                                      or (self.high_open and value == self.high)):
            return refused
        return None

    def descriptor(self) -> ParameterDescriptor:
        """Return the ParameterDescriptor with description, range and read-only flag."""
        # dynamic_typing: rclpy's own type check would refuse a wrong type before our check
        # with a reason naming neither the parameter nor the value; ``check`` refuses it.
        descriptor = ParameterDescriptor(description=self.description, read_only=self.read_only,
                                         dynamic_typing=True)
        if self.choices:
            descriptor.additional_constraints = self.allowed()
        if isinstance(self.default, float) and (self.low is not None or self.high is not None):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=-1e308 if self.low is None else float(self.low),
                to_value=1e308 if self.high is None else float(self.high), step=0.0)]
        if (isinstance(self.default, int) and not isinstance(self.default, bool)
                and (self.low is not None or self.high is not None)):
            descriptor.integer_range = [IntegerRange(
                from_value=-2 ** 63 if self.low is None else int(self.low),
                to_value=2 ** 63 - 1 if self.high is None else int(self.high), step=1)]
        return descriptor


def _type_name(value: Any) -> str:
    """ROS parameter type name of a Python default value."""
    if isinstance(value, list):
        return 'list of ' + _type_name(value[0]) + 's'
    return {bool: 'bool', int: 'integer', float: 'double', str: 'string'}[type(value)]


def _article(word: str) -> str:
    return 'an' if word[0] in 'aeiou' else 'a'


def topic_problem(name: str, node_name: str = 'node', namespace: str = '/') -> Optional[str]:
    """Tell why ``name`` is no valid ROS topic name (as the node would expand it), or None."""
    try:
        validate_topic_name(name)
        validate_full_topic_name(expand_topic_name(name, node_name, namespace))
    except NameValidationException as error:
        reason = str(error).splitlines()[0].split(': ', 1)[-1].rstrip(':')
        return f'not a valid ROS topic name: {reason}'
    except ValueError as error:  # e.g. an unknown substitution such as {foo}
        return 'not a valid ROS topic name: ' + str(error).split(', at ')[0].split(': ', 1)[-1]
    return None


def start_checks(values: Dict[str, Any], node_name: str = 'node',
                 namespace: str = '/') -> Optional[Refusal]:
    """Return why the declared ``values`` cannot start a node (names, paths), or None."""
    for name, value in values.items():
        if name.endswith('_topic') and value:
            problem = topic_problem(value, node_name, namespace)
            if problem:
                return refuse(name, value, problem)
        if name.endswith('_topics') and isinstance(value, list):
            for item in value:
                problem = topic_problem(item, node_name, namespace)
                if problem:
                    return refuse(name, value, f'{show(item)} is {problem}')
        if name.endswith('_file') and value:
            try:
                output_file(name, value)
            except Refusal as refused:
                return refused
    if values.get('bag'):
        from qref_ros.bag.writer import refusal

        return refusal('bag', values['bag'], bool(values.get('overwrite')),
                       '-p overwrite:=true')
    return None


def declare(node: Node, specs: Sequence[Spec],
            on_change: Optional[Callable[[Dict[str, Any]], None]] = None) -> Dict[str, Any]:
    """
    Declare every parameter of ``specs`` and return their values.

    Overrides are checked before declaration so that a bad one gives our one-line reason
    (a Refusal); then the values together (``start_checks``: topic names, output files,
    the bag directory); afterwards a set at run time is refused with the same reason.
    Accepted changes of writable parameters are passed to ``on_change``.
    """
    table = {spec.name: spec for spec in specs}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in specs:
        if spec.name in overrides:
            reason = spec.check(overrides[spec.name].value)
            if reason:
                raise reason

    def validate(parameters: List[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            spec = table.get(parameter.name)
            if spec is None:
                continue
            reason = spec.check(parameter.value)
            if reason:
                return SetParametersResult(successful=False, reason=str(reason))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(validate)
    values: Dict[str, Any] = {}
    for spec in specs:
        declared = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        value = declared.value
        if isinstance(spec.default, float):  # a double, or a list of them (a value per axis)
            value = ([float(v) for v in value] if spec.lengths and not isinstance(
                value, (int, float)) else float(value))
        values[spec.name] = value
    reason = start_checks(values, node.get_name(), node.get_namespace())
    if reason:
        raise reason
    if on_change is not None:
        def changed(parameters: List[Parameter]) -> None:
            updates = {p.name: p.value for p in parameters if p.name in table}
            if updates:
                on_change(updates)
        node.add_post_set_parameters_callback(changed)
    for line in undeclared(overrides, table):
        node.get_logger().warn(line)
    return values


BUILTIN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service',
                                'qos_overrides'})
"""Parameters rclpy itself takes; never warned about."""


def undeclared(overrides: Dict[str, Any], table: Dict[str, Spec]) -> List[str]:
    """Return one warning per given parameter this node does not have (a typo, say)."""
    lines = []
    for name in sorted(overrides):
        if name in table or name.split('.')[0] in BUILTIN_PARAMETERS:
            continue
        close = difflib.get_close_matches(name, list(table), n=1)
        hint = f' (did you mean {close[0]}?)' if close else ''
        lines.append(f'parameter {name} is not a parameter of this node and is ignored{hint}')
    return lines


def configuration_line(values: Dict[str, Any], names: Sequence[str]) -> str:
    """Return the values of ``names`` as one ``name=value`` line for the start-up log."""
    return ', '.join(f'{name}={values[name]!r}' for name in names if name in values)


def qos_specs(depth: int = topics.QOS_DEPTH) -> List[Spec]:
    """Return the QoS parameters every pipeline node has."""
    return [
        Spec('qos_reliability', topics.QOS_RELIABILITY,
             'reliable (default; matches every consumer) or best_effort (sensor-data style)',
             choices=('reliable', 'best_effort')),
        Spec('qos_depth', depth, 'KEEP_LAST history depth of publishers and subscriptions',
             low=1, high=100000),
        Spec('poll_period', 0.0, "take the subscriptions' messages every this many s instead "
             'of waking per message (0 = per message; real time: 0.01 saves most of the CPU)',
             low=0.0, high=60.0),
    ]


def model_specs() -> List[Spec]:
    """Return the reference-model parameters, generated from the model registry."""
    specs = [Spec('model', 'precession', 'reference model: ' + '; '.join(
        f'{e.name} ({e.description})' for e in MODELS.values()), choices=tuple(MODELS))]
    for p in PARAMETERS.values():
        users = '/'.join(e.name for e in MODELS.values() if p.name in e.parameter_names)
        unit = f', {p.unit}' if p.unit else ''
        specs.append(Spec(p.name, p.default, f'{users}: {p.description}{unit}',
                          low=None if p.low == -math.inf else p.low,
                          high=None if p.high == math.inf else p.high,
                          low_open=p.low_open, high_open=p.high_open))
    return specs


def algorithm_specs() -> List[Spec]:
    """Return the attitude-algorithm parameters, generated from the algorithm registry."""
    return [Spec('algorithm', DEFAULT_ALGORITHM, 'attitude algorithm: ' + '; '.join(
        f'{name} ({spec.description})' for name, spec in ALGORITHMS.items()),
        choices=tuple(ALGORITHMS)),
        Spec('normalize', bool(OPTIONS['normalize']),
             'renormalise the attitude after each update (the paper does not)')]
