"""Parameter precedence, the ROS way, for every node of the graph (real rclpy, in process).

For each node: the shipped ``config/pneutdc.yaml``, then a lab's own file with a node section,
then ``-p``: the ``-p`` wins, the lab's file beats the declared default. And the measured rule
of rclpy that makes a ``-p`` lose (a ``/**`` section before a node section) is refused by the
node with one line instead of being ignored.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from pneutdc_analysis.graphvalues import NODE_PARAMETERS
from pneutdc_common.errors import ConfigurationError
from pneutdc_common.ros import parameters

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / 'config' / 'pneutdc.yaml'
EXAMPLE = ROOT / 'config' / 'own_driver.example.yaml'
CLASSES = {
    'plant_sim': 'pneutdc_plant.plant_sim_node:PlantSimNode',
    'state_estimator': 'pneutdc_controller.state_estimator_node:StateEstimatorNode',
    'tdc_controller': 'pneutdc_controller.tdc_controller_node:TdcControllerNode',
    'actuator_compensator': 'pneutdc_actuator.compensator_node:CompensatorNode',
    'recorder': 'pneutdc_analysis.recorder_node:RecorderNode',
    'sensor_bridge': 'pneutdc_plant.sensor_bridge_node:SensorBridgeNode',
    'table_controller': 'pneutdc_controller.table_controller_node:TableControllerNode',
    'valve_excitation': 'pneutdc_actuator.excitation_node:ValveExcitationNode',
}


def node_class(name: str):
    module, cls = CLASSES[name].split(':')
    return getattr(importlib.import_module(module), cls)


def test_every_node_of_the_graph_is_covered():
    assert set(CLASSES) == set(NODE_PARAMETERS)


#: Per node: a parameter, the value a lab's file gives it, the value -p gives it.
SETTABLE = {
    'plant_sim': ('payload_mass', 90.0, 95.0),
    'state_estimator': ('accel_dc_limit', 0.6, 0.7),
    'tdc_controller': ('gain', 25000.0, 30000.0),
    'actuator_compensator': ('pressure_dc_limit', 15000.0, 18000.0),
    'recorder': ('flush_period', 0.5, 0.7),
    'sensor_bridge': ('pressure_noise', 0.02, 0.03),
    'table_controller': ('pitch_reference_damping', 0.8, 0.9),
    'valve_excitation': ('amplitude', 0.04, 0.05),
}


def settable(name: str):
    param, a, b = SETTABLE[name]
    default = next(s.default for s in NODE_PARAMETERS[name] if s.name == param)
    assert default not in (a, b)
    return param, a, b


def build(name, ctx, tmp_path, cli_args, monkeypatch):
    monkeypatch.setattr(parameters, 'command_line', ['prog', *cli_args])
    kwargs = {'context': ctx, 'cli_args': cli_args}
    if name == 'table_controller':  # each mount's static pressure must be given
        cli_args += [
            x for m in ('fl', 'fr', 'rl', 'rr') for x in ('-p', f'static_pressure_{m}:=3.5e5')
        ]
    if name == 'recorder':  # a new bag each time: a bag is never overwritten
        bags = len(list(tmp_path.glob('bag*')))
        cli_args += ['-p', f'path:={tmp_path / f"bag{bags}"}']
    return node_class(name)(**kwargs)


@pytest.mark.parametrize('name', sorted(CLASSES))
def test_minus_p_beats_the_shipped_file_and_a_labs_file_for_every_node(
    name, ctx, tmp_path, monkeypatch
):
    param, in_file, on_command_line = settable(name)
    lab = tmp_path / 'lab.yaml'
    lab.write_text(f"'/**/{name}':\n  ros__parameters:\n    {param}: {in_file!r}\n")
    files = ['--params-file', str(SHIPPED), '--params-file', str(lab)]
    node = build(name, ctx, tmp_path, ['--ros-args', *files], monkeypatch)
    try:
        assert node.get_parameter(param).value == in_file  # the lab's file beats the default
    finally:
        node.destroy_node()
    args = ['--ros-args', *files, '-p', f'{param}:={on_command_line!r}']
    node = build(name, ctx, tmp_path, args, monkeypatch)
    try:
        assert node.get_parameter(param).value == on_command_line  # -p beats both files
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name', ['state_estimator', 'actuator_compensator', 'tdc_controller'])
def test_minus_p_beats_the_own_driver_example(name, ctx, tmp_path, monkeypatch):
    param, _, value = settable(name)
    args = ['--ros-args', '--params-file', str(SHIPPED), '--params-file', str(EXAMPLE)]
    node = build(name, ctx, tmp_path, [*args, '-p', f'{param}:={value!r}'], monkeypatch)
    try:
        assert node.get_parameter(param).value == value
    finally:
        node.destroy_node()


def test_a_minus_p_that_a_file_overrode_is_refused_with_one_line(ctx, tmp_path, monkeypatch):
    """rclpy 7.1: after a '/**' section, a file's node section beats every later -p."""
    lab = tmp_path / 'lab.yaml'
    lab.write_text(
        "'/**':\n  ros__parameters:\n    sample_rate: 1000.0\n"
        "'/**/tdc_controller':\n  ros__parameters:\n    gain: 25000.0\n"
    )
    args = ['--ros-args', '--params-file', str(lab), '-p', 'gain:=30000.0']
    with pytest.raises(ConfigurationError) as err:
        build('tdc_controller', ctx, tmp_path, args, monkeypatch)
    message = str(err.value)
    assert '\n' not in message
    assert '-p gain:=30000.0 is overridden by a parameter file (gain = 25000.0)' in message
    # the same file with the node section first: the -p wins, as the user meant
    lab.write_text(
        "'/**/tdc_controller':\n  ros__parameters:\n    gain: 25000.0\n"
        "'/**':\n  ros__parameters:\n    sample_rate: 1000.0\n"
    )
    node = build('tdc_controller', ctx, tmp_path, args, monkeypatch)
    try:
        assert node.get_parameter('gain').value == 30000.0
    finally:
        node.destroy_node()


def test_command_line_values_reads_p_as_rcl_does():
    args = [
        'prog', '-p', 'not:=ros', '--ros-args', '-p', 'gain:=30000', '--param', 'on:=true',
        '-p', 'tdc_controller:ramp_time:=0.3', '-p', 'other:x:=1', '-r', 'a:=b', '--',
        '-p', 'after:=1',
    ]  # fmt: skip
    got = parameters.command_line_values(args, 'tdc_controller')
    assert got == {
        'gain': ('gain:=30000', 30000),
        'on': ('on:=true', True),
        'ramp_time': ('tdc_controller:ramp_time:=0.3', 0.3),
    }
