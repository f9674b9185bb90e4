"""The parameter sets of the node graph, read from ``config/pneutdc.yaml`` or defaults.

The offline simulator, the launcher and the tests use this to get exactly the values the
nodes would declare: ``NODE_PARAMETERS[node]`` are the node's own parameters, and every node
also reads :data:`~pneutdc_plant.config.SHARED_PARAMETERS` (the ``/**`` section).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
from pathlib import Path
import sys
from typing import Any

from pneutdc_actuator.config import COMPENSATOR_NODE_PARAMETERS
from pneutdc_actuator.excitation_config import EXCITATION_NODE_PARAMETERS
from pneutdc_analysis.recording import RECORDER_PARAMETERS
from pneutdc_common.errors import ConfigurationError, PneutdcError
from pneutdc_common.paramspec import (
    ParamSpec,
    apply_overrides,
    check_known,
    load_parameter_file,
)
from pneutdc_common.shared import SHARED_PARAMETERS
from pneutdc_controller.config import ESTIMATOR_NODE_PARAMETERS, TDC_NODE_PARAMETERS
from pneutdc_controller.modal import TABLE_CONTROLLER_NODE_PARAMETERS
from pneutdc_plant.bridge import BRIDGE_PARAMETERS
from pneutdc_plant.config import PLANT_PARAMETERS

__all__ = [
    'CONFIG_FILE',
    'NODE_PARAMETERS',
    'GraphValues',
    'default_config_path',
    'graph_values',
    'parse_set',
    'share_directory',
]

#: Name of the parameter file of the whole graph.
CONFIG_FILE = 'pneutdc.yaml'

#: Each node's own parameters (the shared ones come on top).
NODE_PARAMETERS: dict[str, tuple[ParamSpec, ...]] = {
    'plant_sim': PLANT_PARAMETERS,
    'state_estimator': ESTIMATOR_NODE_PARAMETERS,
    'tdc_controller': TDC_NODE_PARAMETERS,
    'actuator_compensator': COMPENSATOR_NODE_PARAMETERS,
    'valve_excitation': EXCITATION_NODE_PARAMETERS,
    'recorder': RECORDER_PARAMETERS,
    'sensor_bridge': BRIDGE_PARAMETERS,
    # the four-mount table's controller side (structure, knowledge of the top, the modal
    # TDCs): the table_controller node and the offline table simulator (docs/table.md)
    'table_controller': TABLE_CONTROLLER_NODE_PARAMETERS,
}

GraphValues = dict[str, dict[str, Any]]


def share_directory(package: str) -> Path | None:
    """Installed ``share/<package>`` directory: ament index first, then the Python prefix.

    Returns None when neither exists (e.g. running from a source checkout).
    """
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            return Path(get_package_share_directory(package))
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover - ament_index_python ships with rclpy
        pass
    candidate = Path(sys.prefix) / 'share' / package
    return candidate if candidate.is_dir() else None


def default_config_path() -> Path:
    """Where the graph's ``pneutdc.yaml`` is.

    In this order: ``$PNEUTDC_CONFIG``; the ``config/`` directory of a source checkout; the
    installed ``share/pneutdc_bringup/config`` (``pneutdc_bringup`` is the one package that
    installs it; it is looked up by name in the ament index, not imported).
    """
    env = os.environ.get('PNEUTDC_CONFIG')
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[3] / 'config' / CONFIG_FILE
    if checkout.is_file():
        return checkout
    share = share_directory('pneutdc_bringup')
    if share is not None and (share / 'config' / CONFIG_FILE).is_file():
        return share / 'config' / CONFIG_FILE
    raise ConfigurationError(
        f'cannot find {CONFIG_FILE}: set PNEUTDC_CONFIG or run from the source checkout'
    )


def graph_values(
    path: str | Path | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    use_file: bool = True,
) -> GraphValues:
    """Validated parameter values of every node: declarations <- YAML file <- ``overrides``.

    Parameters
    ----------
    path : str or Path, optional
        Parameter file (default :func:`default_config_path`).
    overrides : mapping, optional
        ``{node: {parameter: value}}`` applied last; ``'**'`` applies to the shared ones.
    use_file : bool
        False to start from the declared defaults only.

    Raises
    ------
    ConfigurationError
        For an unknown node or parameter in the file or the overrides.
    ParameterError
        For a value out of range or of the wrong type.
    """
    from_file: dict[str, dict[str, Any]] = {}
    if use_file:
        cfg = Path(path) if path is not None else default_config_path()
        from_file = load_parameter_file(cfg)
        for node in from_file:
            if node != '**' and node not in NODE_PARAMETERS:
                raise ConfigurationError(
                    f'{cfg}: unknown node {node!r} (known: {", ".join(NODE_PARAMETERS)})'
                )
    shared = dict(from_file.get('**', {}))
    overrides = overrides or {}
    shared.update(overrides.get('**', {}))
    check_known('/**', shared, SHARED_PARAMETERS)
    result: GraphValues = {}
    for node, specs in NODE_PARAMETERS.items():
        own = dict(from_file.get(node, {}))
        own.update(overrides.get(node, {}))
        result[node] = apply_overrides(node, SHARED_PARAMETERS + specs, {**shared, **own})
    for node in overrides:
        if node != '**' and node not in NODE_PARAMETERS:
            raise ConfigurationError(f'unknown node {node!r} in overrides')
    return result


def _set_value(item: str, raw: str) -> Any:
    """The value of one ``--set``: YAML, and ``3e4``-style numbers (text to YAML 1.1)."""
    import yaml

    if not raw.strip():
        raise ConfigurationError(f'--set {item}: no value')
    if raw.lstrip().startswith('#') or ' #' in raw or '\t#' in raw:
        # YAML would drop it without a word ('30000 # x' is 30000)
        raise ConfigurationError(
            f'--set {item}: {raw!r} holds a YAML comment (#): give the value alone'
        )
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        raise ConfigurationError(f'--set {item}: {raw!r} is not a value') from None
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    if value is None or isinstance(value, list | dict):
        raise ConfigurationError(f'--set {item}: {raw!r} is not a single value')
    return value


#: QoS policies a ``qos_overrides`` parameter may set, with the values each takes (None: a
#: number, as rclpy reads it).
QOS_POLICIES: dict[str, tuple[str, ...] | None] = {
    'reliability': ('reliable', 'best_effort', 'system_default'),
    'durability': ('volatile', 'transient_local', 'system_default'),
    'history': ('keep_last', 'keep_all', 'system_default'),
    'depth': None,
}


def _qos_override(item: str, param: str, raw: str) -> str | int:
    """The value of ``--set NODE.qos_overrides.TOPIC.publisher|subscription.POLICY=VALUE``.

    The form and the value are checked here; whether the node has that endpoint, the node
    checks at start (it refuses an override that matches none of its topics).
    """
    topic, _, rest = param[len('qos_overrides.') :].rpartition('.')
    topic, _, entity = topic.rpartition('.')
    policy = rest
    if not topic.startswith('/') or entity not in ('publisher', 'subscription'):
        raise ConfigurationError(
            f'--set {item}: a QoS override is qos_overrides./TOPIC.publisher|subscription.POLICY'
        )
    if policy not in QOS_POLICIES:
        raise ConfigurationError(
            f'--set {item}: QoS policy {policy!r}: one of {", ".join(QOS_POLICIES)}'
        )
    choices = QOS_POLICIES[policy]
    if choices is None:
        try:
            depth = int(raw)
        except ValueError:
            depth = -1
        if depth < 0:
            raise ConfigurationError(f'--set {item}: {policy} must be an integer >= 0')
        return depth
    if raw not in choices:
        raise ConfigurationError(f'--set {item}: {policy} must be one of {", ".join(choices)}')
    return raw


def parse_set(
    items: Sequence[str], nodes: Sequence[str] | None = None
) -> dict[str, dict[str, Any]]:
    """``NODE.PARAM=VALUE`` strings -> ``{node: {param: value}}``, every one checked.

    The node must be one of the graph's (``nodes``, default every node of
    :data:`NODE_PARAMETERS`), the parameter declared by it, and the value valid for it (an
    integer for a float parameter is that float; ``3e4`` is a number).

    Raises
    ------
    ConfigurationError
        One line naming the item and what is wrong with it.

    Examples
    --------
    >>> parse_set(['tdc_controller.gain=3e4', 'tdc_controller.enabled=true'])
    {'tdc_controller': {'gain': 30000.0, 'enabled': True}}
    >>> parse_set(['state_estimator.qos_overrides./payload/accel.subscription.depth=10'])
    {'state_estimator': {'qos_overrides./payload/accel.subscription.depth': 10}}
    >>> try:
    ...     parse_set(['tdc_controller.gain=abc'])
    ... except ConfigurationError as exc:
    ...     print(exc)
    --set tdc_controller.gain=abc: parameter 'gain' must be a number Pa s^2/m, got 'abc'
    """
    known = list(nodes) if nodes is not None else list(NODE_PARAMETERS)
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, raw = item.partition('=')
        node, dot, param = key.partition('.')
        if not sep or not dot or not node or not param:
            raise ConfigurationError(f'--set wants NODE.PARAM=VALUE, got {item!r}')
        if not raw.strip():
            raise ConfigurationError(f'--set {item}: no value')
        if node not in known:
            raise ConfigurationError(
                f'--set {item}: no node {node!r} in this graph (nodes: {", ".join(known)})'
            )
        if param.startswith('qos_overrides.'):
            out.setdefault(node, {})[param] = _qos_override(item, param, raw.strip())
            continue
        specs = {s.name: s for s in SHARED_PARAMETERS + NODE_PARAMETERS.get(node, ())}
        if param not in specs:
            import difflib

            close = difflib.get_close_matches(param, sorted(specs), n=3)
            hint = f'; did you mean {", ".join(close)}?' if close else ''
            raise ConfigurationError(f'--set {item}: {node} has no parameter {param!r}{hint}')
        given = _set_value(item, raw)  # (its errors name the item already)
        try:
            value = specs[param].validate(given)
        except PneutdcError as exc:
            raise ConfigurationError(f'--set {item}: {exc}') from None
        out.setdefault(node, {})[param] = value
    return out
