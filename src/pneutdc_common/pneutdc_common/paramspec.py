"""Declarations of node parameters, kept free of ROS so models, nodes and YAML share them.

A node declares each of its :class:`ParamSpec` as a ROS 2 parameter (with a
``ParameterDescriptor`` built from the spec); the offline simulator reads the same names from
the same YAML file. ``config/pneutdc.yaml`` mirrors the declarations, and a test checks that.
Cross-parameter rules (such as ``0 < b < 2 m/Ap``) live in the frozen config dataclasses
built from the values, so a node and the simulator refuse the same configurations.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
import difflib
import math
from pathlib import Path
from typing import Any

from pneutdc_common.errors import ConfigurationError, ParameterError

__all__ = [
    'ParamSpec',
    'apply_overrides',
    'check_known',
    'defaults',
    'load_parameter_file',
    'node_parameters',
    'spec_table',
]

Scalar = bool | int | float | str


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Parameters
    ----------
    name : str
        Parameter name, as in the YAML file and on the ROS parameter server.
    default : bool, int, float or str
        Default value; its Python type is the parameter's type.
    description : str
        What the parameter is, shown by ``ros2 param describe``.
    unit : str
        SI unit of the value (empty for dimensionless or text).
    low, high : float, optional
        Inclusive range for numbers (``None``: unbounded on that side).
    choices : tuple of str, optional
        Allowed values of a string parameter.
    read_only : bool
        True when the value can only be set at start-up (for example the sample rate).
    """

    name: str
    default: Scalar
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False

    @property
    def kind(self) -> type:
        """Python type of the parameter (bool, int, float or str)."""
        return type(self.default)

    def validate(self, value: Any) -> Scalar:
        """Return ``value`` coerced to the parameter's type, or raise ParameterError.

        Integers are accepted for float parameters (YAML writes ``35000`` for 35000.0).
        """
        kind = self.kind
        where = f'parameter {self.name!r}'
        unit = f' {self.unit}' if self.unit else ''
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f'{where} must be true or false, got {value!r}')
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f'{where} must be text, got {value!r}')
            if self.choices and value not in self.choices:
                raise ParameterError(
                    f'{where} must be one of {", ".join(self.choices)}, got {value!r}'
                )
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f'{where} must be a number{unit}, got {value!r}')
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ParameterError(f'{where} must be a whole number{unit}, got {value!r}')
            number: int | float = int(value)
        else:
            number = float(value)
            if not math.isfinite(number):
                raise ParameterError(f'{where} must be finite, got {value!r}')
        if self.low is not None and number < self.low:
            raise ParameterError(f'{where} must be >= {self.low:g}{unit}, got {number!r}')
        if self.high is not None and number > self.high:
            raise ParameterError(f'{where} must be <= {self.high:g}{unit}, got {number!r}')
        return number


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Scalar]:
    """Return ``{name: default}`` for the given specs."""
    return {spec.name: spec.default for spec in specs}


def check_known(node: str, values: Mapping[str, Any], specs: Sequence[ParamSpec]) -> None:
    """Raise ConfigurationError for a key that is not a declared parameter of ``node``.

    The message names the key, the node and the closest declared names.
    """
    names = [spec.name for spec in specs]
    for key in values:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=3)
            hint = f'; did you mean {", ".join(close)}?' if close else ''
            raise ConfigurationError(
                f'unknown parameter {key!r} for node {node!r}{hint} '
                f'(declared: {", ".join(sorted(names))})'
            )


def apply_overrides(
    node: str, specs: Sequence[ParamSpec], overrides: Mapping[str, Any] | None = None
) -> dict[str, Scalar]:
    """Return the defaults of ``specs`` updated with validated ``overrides``.

    Raises
    ------
    ConfigurationError
        For a key that is not declared.
    ParameterError
        For a value of the wrong type or out of range.
    """
    values = defaults(specs)
    if overrides:
        check_known(node, overrides, specs)
        by_name = {spec.name: spec for spec in specs}
        for key, value in overrides.items():
            values[key] = by_name[key].validate(value)
    return values


def load_parameter_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 parameter YAML file into ``{node_name: {parameter: value}}``.

    Accepts the ``<node>: {ros__parameters: {...}}`` layout of ``ros2 run --params-file``,
    including a leading namespace path (``/ns/node``) and the ``/**`` wildcard.

    Raises
    ------
    ConfigurationError
        If the file is missing, is not YAML, or does not have that layout.
    """
    import yaml  # local import: only configuration loading needs PyYAML

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigurationError(f'cannot read parameter file {path}: {exc.strerror}') from None
    except UnicodeDecodeError:
        raise ConfigurationError(f'parameter file {path}: not a text (UTF-8) YAML file') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ConfigurationError(
            f'parameter file {path} is not valid YAML: {problem}{where}'
        ) from None
    if data is None:
        return {}  # only comments: nothing set
    if not isinstance(data, dict):
        raise ConfigurationError(f'parameter file {path} must map node names to parameters')
    result: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            raise ConfigurationError(
                f'parameter file {path}: entry {node!r} needs a "ros__parameters:" mapping'
            )
        params = body['ros__parameters'] or {}
        if not isinstance(params, dict):
            raise ConfigurationError(f'parameter file {path}: {node}.ros__parameters is not a map')
        result[str(node).rsplit('/', 1)[-1] or '**'] = dict(params)
    return result


def node_parameters(file_values: Mapping[str, Mapping[str, Any]], node: str) -> dict[str, Any]:
    """Merge the ``**`` wildcard section and the ``node`` section of a loaded parameter file."""
    merged: dict[str, Any] = {}
    merged.update(file_values.get('**', {}))
    merged.update(file_values.get(node, {}))
    return merged


def spec_table(specs: Sequence[ParamSpec]) -> str:
    """Return a Markdown table of the specs (the parameter tables of the docs)."""
    lines = ['| parameter | default | unit | range | description |', '|---|---|---|---|---|']
    for spec in specs:
        if spec.choices:
            span = ' \\| '.join(spec.choices)
        elif spec.low is not None or spec.high is not None:
            low = '-inf' if spec.low is None else f'{spec.low:g}'
            high = 'inf' if spec.high is None else f'{spec.high:g}'
            span = f'[{low}, {high}]'
        else:
            span = ''
        ro = ' (read-only)' if spec.read_only else ''
        lines.append(
            f'| `{spec.name}` | `{spec.default}` | {spec.unit} | {span} | {spec.description}{ro} |'
        )
    return '\n'.join(lines)
