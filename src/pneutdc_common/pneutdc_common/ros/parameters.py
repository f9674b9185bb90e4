"""ROS 2 parameters from :class:`~pneutdc_common.paramspec.ParamSpec` declarations.

* :func:`declare` turns the declarations into ROS 2 parameters with a
  ``ParameterDescriptor`` (description, unit, range, read-only); an out-of-range value at
  start-up raises :class:`~pneutdc_common.errors.ParameterError` naming the parameter, value
  and range, and a parameter given to the node that it does not declare is refused;
* :class:`LiveParameters` validates a live ``ros2 param set`` against the declaration *and*
  the node's frozen config (cross-parameter rules such as 0 < b < 2 m/Ap), answering with a
  reason, and hands the accepted config to the node.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import sys
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from pneutdc_common.errors import ConfigurationError, ParameterError, PneutdcError
from pneutdc_common.paramspec import ParamSpec

__all__ = [
    'LiveParameters',
    'check_qos_overrides',
    'command_line',
    'command_line_values',
    'declare',
    'given_parameters',
]

#: The process's command line, once :func:`~pneutdc_common.ros.spin.run` started it (empty
#: for a node built in a process of someone else's): the ``-p`` values on it are checked.
command_line: list[str] = []


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    unit = f' [{spec.unit}]' if spec.unit else ''
    desc = ParameterDescriptor(description=f'{spec.description}{unit}', read_only=spec.read_only)
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    elif spec.kind is float and (spec.low is not None or spec.high is not None):
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=float(spec.low if spec.low is not None else -sys.float_info.max),
                to_value=float(spec.high if spec.high is not None else sys.float_info.max),
                step=0.0,
            )
        ]
    elif spec.kind is int and (spec.low is not None or spec.high is not None):
        desc.integer_range = [
            IntegerRange(
                from_value=int(spec.low if spec.low is not None else -(2**63)),
                to_value=int(spec.high if spec.high is not None else 2**63 - 1),
                step=1,
            )
        ]
    return desc


def declare(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; return their validated values.

    Raises
    ------
    ParameterError
        For a value (from a parameter file or ``-p``) outside its range or of the wrong
        type, naming the node, the parameter and the value.
    """
    values: dict[str, Any] = {}
    given = given_parameters(node)
    for spec in specs:
        value = given.get(spec.name)
        try:
            if spec.kind is float and isinstance(value, int) and not isinstance(value, bool):
                # a YAML file or -p writes 30000 for 30000.0: take it as the float it means
                param = node.declare_parameter(
                    spec.name, float(value), _descriptor(spec), ignore_override=True
                )
            else:
                param = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        except ParameterException as exc:
            raise ParameterError(f'{node.get_name()}: parameter {spec.name!r}: {exc}') from None
        try:
            values[spec.name] = spec.validate(param.value)
        except ParameterError as exc:
            raise ParameterError(f'{node.get_name()}: {exc}') from None
    _check_unknown(node, specs)
    _check_minus_p(node, given)
    node.add_pre_set_parameters_callback(_integers_as_floats(specs))
    return values


def _integers_as_floats(
    specs: Sequence[ParamSpec],
) -> Callable[[list[Parameter]], list[Parameter]]:
    """A pre-set callback: an integer set live on a float parameter becomes that float.

    ``ros2 param set /tdc_controller gain 30000`` sends an INTEGER, which rclpy refuses for a
    DOUBLE parameter; a user means 30000.0.
    """
    floats = {s.name for s in specs if s.kind is float}

    def convert(params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            if p.name in floats and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            out.append(p)
        return out

    return convert


def check_qos_overrides(node: Node, pending: Sequence[str] = ()) -> None:
    """Refuse a ``qos_overrides.*`` parameter that would have no effect.

    No publisher or subscription of the node declared it: a misspelt topic, or a policy
    that cannot be set. Call once every publisher and subscription has been created; the
    topics in ``pending`` are subscribed later, their overrides are not judged yet.

    Raises
    ------
    ConfigurationError
        Naming the parameter, its value and the QoS overrides the node has.
    """
    for key, value in given_parameters(node).items():
        later = [t for t in pending if key.startswith(f'qos_overrides.{t}.')]
        if later:  # that topic is subscribed later (once it has a publisher)
            policy = key.removeprefix(f'qos_overrides.{later[0]}.')
            if policy in {f'subscription.{p}' for p in ('history', 'depth', 'reliability')}:
                continue
        if key.startswith('qos_overrides.') and not node.has_parameter(key):
            known = sorted(name for name in node.get_parameters_by_prefix('qos_overrides'))
            choices = ', '.join(f'qos_overrides.{k}' for k in known) or 'none'
            raise ConfigurationError(
                f'{node.get_name()}: QoS override {key} = {value!r} matches no topic of this '
                f'node (its QoS overrides: {choices})'
            )


#: Parameters a node may be given without declaring them: rclpy's own, and the shared
#: ``/**`` section of config/pneutdc.yaml that every node of the graph receives.
_ALWAYS_ALLOWED = (
    'use_sim_time',
    'start_type_description_service',
    'sample_rate',
    'static_pressure',
)


def given_parameters(node: Node) -> dict[str, Any]:
    """Every parameter value given to ``node`` from outside: parameter files and ``-p``.

    What rcl parsed from the command line for this node (wildcards and the node's own
    sections resolved), through the node handle, as rclpy does when it declares parameters.
    """
    with node.handle:
        overrides = node.handle.get_parameters(Parameter)
    return {name: param.value for name, param in overrides.items()}


def command_line_values(args: Sequence[str], node_name: str) -> dict[str, tuple[str, Any]]:
    """The ``-p``/``--param`` assignments of ``args`` that apply to ``node_name``.

    Returns
    -------
    dict
        Parameter name -> (the text given, its value as rcl reads it: YAML).
    """
    import yaml

    out: dict[str, tuple[str, Any]] = {}
    in_ros_args = False
    it = iter(args)
    for arg in it:
        if arg == '--ros-args':
            in_ros_args = True
        elif arg == '--':
            in_ros_args = False
        elif in_ros_args and arg in ('-p', '--param'):
            text = next(it, '')
            name, sep, value = text.partition(':=')
            if not sep:
                continue
            target, colon, param = name.rpartition(':')
            if colon and target.lstrip('/').split('/')[-1] != node_name:
                continue
            try:
                out[param or name] = (text, yaml.safe_load(value))
            except yaml.YAMLError:
                out[param or name] = (text, value)
    return out


def _check_minus_p(node: Node, given: dict[str, Any]) -> None:
    """Refuse a ``-p`` that a parameter file's node section overrode (a value ignored).

    rclpy ranks the sections of all parameter files and of ``-p`` by where each section name
    first appears, and ``-p`` goes into ``/**``: after a file with a ``/**`` section, that
    file's later ``/**/<node>`` section beats every ``-p``. ROS says nothing; pneutdc names it.
    """
    for name, (text, value) in command_line_values(command_line, node.get_name()).items():
        if name not in given or _same(given[name], value):
            continue
        raise ConfigurationError(
            f'{node.get_name()}: -p {text} is overridden by a parameter file ({name} = '
            f"{given[name]!r}): a file's node section beats -p once a '/**' section came "
            'before it; put the node sections first, or set the value in the file'
        )


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return float(a) == float(b)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def _check_unknown(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Refuse parameters given to the node (file or ``-p``) that it does not declare.

    ROS 2 silently ignores them, so a misspelt ``gian: 20000`` would leave the default gain
    in place; pneutdc names the key, the node and the closest declared names instead.
    """
    import difflib

    declared = {s.name for s in specs}
    for key in given_parameters(node):
        if key in declared or key in _ALWAYS_ALLOWED or key.startswith('qos_overrides.'):
            continue
        close = difflib.get_close_matches(key, sorted(declared), n=3)
        hint = f'; did you mean {", ".join(close)}?' if close else ''
        raise ConfigurationError(
            f'{node.get_name()}: unknown parameter {key!r}{hint} '
            f'(declared: {", ".join(sorted(declared))})'
        )


class LiveParameters:
    """Validate and apply live parameter changes against the declarations and a config.

    Parameters
    ----------
    node : Node
        The node whose parameters are watched.
    specs : sequence of ParamSpec
        Declarations (types, ranges, read-only).
    values : dict
        Current values (updated in place when a change is accepted).
    build : callable
        ``build(values) -> config``; raises ParameterError for a combination that is not
        allowed. Its message becomes the ``reason`` the caller of ``ros2 param set`` sees.
    apply : callable
        ``apply(config)`` called with the new config once a change is accepted.
    """

    def __init__(
        self,
        node: Node,
        specs: Sequence[ParamSpec],
        values: dict[str, Any],
        build: Callable[[Mapping[str, Any]], Any],
        apply: Callable[[Any], None],
    ) -> None:
        self._specs = {s.name: s for s in specs}
        self._values = values
        self._build = build
        self._apply = apply
        self._pending: Any = None
        self.rejected = 0
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        self._pending = None
        if not any(p.name in self._specs for p in params):
            return SetParametersResult(successful=True)  # rclpy's own (e.g. a QoS override)
        trial = dict(self._values)
        try:
            for p in params:
                spec = self._specs.get(p.name)
                if spec is None:
                    continue  # e.g. use_sim_time: rclpy's own
                trial[p.name] = spec.validate(p.value)
            config = self._build(trial)
        except (ParameterError, PneutdcError, ValueError) as exc:
            self.rejected += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (trial, config)
        return SetParametersResult(successful=True)

    def _commit(self, params: list[Parameter]) -> None:
        if self._pending is None:
            return
        trial, config = self._pending
        self._pending = None
        self._values.update(trial)
        self._apply(config)
