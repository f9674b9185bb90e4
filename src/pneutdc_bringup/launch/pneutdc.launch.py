"""ROS 2 launch file of the pneutdc node graph, for labs that build with colcon.

Use it in a colcon workspace of a full ROS 2 Jazzy installation (one that has ``ros2 launch``,
``launch`` and ``launch_ros``)::

    colcon build && . install/setup.sh
    ros2 launch pneutdc_bringup pneutdc.launch.py mode:=active duration:=60 record:=runs/bag

It starts ``plant_sim`` (or ``sensor_bridge`` with ``rig:=true``), ``state_estimator``,
``tdc_controller``, ``actuator_compensator`` and, with ``record:=<bag dir>``, the
``recorder``. Every node gets ``parameters=[<share>/pneutdc_bringup/config/pneutdc.yaml,
<overrides>]``; the overrides come from the launch arguments:

=================  =========================================================================
``mode``           ``passive`` | ``active`` (default): ``tdc_controller`` ``enabled``
``clock_mode``     ``lockstep`` (default) | ``realtime``: ``plant_sim`` ``clock_mode``
``duration``       simulated seconds, then the plant stops and the launch shuts down
                   ('' keeps the parameter file's value)
``rig``            ``true``: ``sensor_bridge`` to the real DAQ instead of ``plant_sim``
``record``         bag directory for the ``recorder`` ('' records nothing)
``storage``        ``mcap`` (default) | ``sqlite3``: the recorder's storage plugin
``namespace``      namespace of every node ('' for none)
``params_file``    parameter YAML (default: the installed ``config/pneutdc.yaml``)
=================  =========================================================================

When the plant (or the sensor bridge) exits, the whole launch shuts down, as
``pneutdc-launch`` does. A pip-installed pneutdc has no ``ros2 launch`` (``launch`` and
``launch_ros`` are not on PyPI): there ``pneutdc-launch`` is the equivalent, with the same
options (``pneutdc-launch --mode active --clock lockstep --duration 60 --record ...``).
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch_ros.actions import Node

from pneutdc_bringup.launcher import CHAIN, NODE_ENVIRONMENT, reliable_inputs

#: Launch arguments: name -> (default, description, choices or None).
ARGUMENTS: dict[str, tuple[str, str, list[str] | None]] = {
    'mode': ('active', 'passive: TDC off at start; active: TDC on', ['passive', 'active']),
    'clock_mode': (
        'lockstep',
        'plant_sim clock: lockstep (deterministic, publishes /clock) or realtime (1 kHz wall)',
        ['lockstep', 'realtime'],
    ),
    'duration': ('', "plant_sim duration [s] ('' keeps the parameter file's value)", None),
    'rig': (
        'false',
        'true: sensor_bridge to the real rig instead of plant_sim',
        ['true', 'false'],
    ),
    'record': ('', "bag directory for the recorder ('' records nothing)", None),
    'storage': ('mcap', 'rosbag2 storage plugin of the recorder', ['mcap', 'sqlite3']),
    'namespace': ('', "namespace of every node ('' for none)", None),
    'params_file': (
        '',
        "parameter YAML ('' = <share>/pneutdc_bringup/config/pneutdc.yaml)",
        None,
    ),
}


def default_params_file() -> str:
    """The installed ``share/pneutdc_bringup/config/pneutdc.yaml``."""
    share = get_package_share_directory('pneutdc_bringup')
    return os.path.join(share, 'config', 'pneutdc.yaml')


def _node(package: str, executable: str, params_file: str, overrides: dict, ns: str, **kw):
    kwargs = {
        'package': package,
        'executable': executable,
        'name': executable,
        'parameters': [params_file, overrides],
        'output': 'screen',
        'additional_env': dict(NODE_ENVIRONMENT),  # one BLAS thread (see the launcher)
        **kw,
    }
    if ns:
        kwargs['namespace'] = ns
    return Node(**kwargs)


def launch_setup(context, *args, **kwargs) -> list:
    """Build the node actions from the launch arguments (run by ``OpaqueFunction``)."""
    cfg = context.launch_configurations
    ns = cfg.get('namespace', '').strip('/')
    params = cfg.get('params_file', '') or default_params_file()
    shutdown = Shutdown(reason='the plant finished')
    rig = cfg.get('rig', 'false').lower() == 'true'
    lockstep = not rig and cfg.get('clock_mode', 'lockstep') == 'lockstep'
    # the plant side is ours (plant_sim, sensor_bridge: reliable), so the chain's sensor
    # inputs are reliable too; in lockstep the plant waits for the chain to be active
    chain = {node: dict(values) for node, values in reliable_inputs(ns).items()}
    chain.setdefault('tdc_controller', {})['enabled'] = cfg.get('mode', 'active') == 'active'
    if rig:
        source = _node('pneutdc_plant', 'sensor_bridge', params, {}, ns, on_exit=shutdown)
    else:
        plant: dict = {'clock_mode': cfg.get('clock_mode', 'lockstep')}
        if cfg.get('duration', ''):
            plant['duration'] = float(cfg['duration'])
        if lockstep:
            plant['wait_for_active'] = ','.join(CHAIN)
            for node in CHAIN:
                chain.setdefault(node, {})['activation_requires_input'] = False
        source = _node('pneutdc_plant', 'plant_sim', params, plant, ns, on_exit=shutdown)
    actions = [
        _node('pneutdc_controller', 'state_estimator', params, chain['state_estimator'], ns),
        _node('pneutdc_controller', 'tdc_controller', params, chain['tdc_controller'], ns),
        _node(
            'pneutdc_actuator', 'actuator_compensator', params, chain['actuator_compensator'], ns
        ),
    ]
    record = cfg.get('record', '')
    if record:
        rec = {'path': record, 'storage': cfg.get('storage', 'mcap')}
        # Started before the plant so it sees the first sample; SIGINT closes the bag.
        actions.insert(0, _node('pneutdc_analysis', 'recorder', params, rec, ns))
    return [*actions, source]


def generate_launch_description() -> LaunchDescription:
    """Entry point of ``ros2 launch pneutdc_bringup pneutdc.launch.py``."""
    declared = [
        DeclareLaunchArgument(name, default_value=default, description=text, choices=choices)
        for name, (default, text, choices) in ARGUMENTS.items()
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=launch_setup)])
