"""``pneutdc-launch --table``: structures, process groupings, parameters, refusals (no ROS)."""

from __future__ import annotations

import pytest

from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup import compose
from pneutdc_bringup.launcher import LaunchSpec, main
from pneutdc_bringup.table_launch import TableSpec, processes, table_parameters, table_values
from pneutdc_common import topics
from pneutdc_controller.config import tdc_config
from pneutdc_controller.modal import per_mount_tdc_config, table_model
from pneutdc_plant.config import build_table_parameters


def _members(structure, grouping):
    return {name: members for name, members in processes(structure, grouping)}


def test_each_grouping_holds_every_node_once_and_the_plant_last():
    for structure, loop_nodes in (('modal', 5), ('per_mount', 12)):
        for grouping, count in (('none', loop_nodes + 1), ('per-mount', None), ('all', 1)):
            layout = processes(structure, grouping, record=True)
            assert layout[0] == ('recorder', [('recorder', '')])  # always on its own
            nodes = [n for _, members in layout[1:] for n in members]
            assert len(nodes) == len(set(nodes)) == loop_nodes + 1
            assert layout[-1][1][-1] == ('plant_sim', '')
            if count is not None:
                assert len(layout) - 1 == count, (structure, grouping)
    per_mount = _members('per_mount', 'per-mount')
    assert per_mount['mount_rl'] == [
        ('state_estimator', 'mount_rl'),
        ('tdc_controller', 'mount_rl'),
        ('actuator_compensator', 'mount_rl'),
    ]
    modal = _members('modal', 'per-mount')
    assert modal['table_controller'] == [('table_controller', '')]
    assert modal['mount_fr'] == [('actuator_compensator', 'mount_fr')]


def test_with_in_process_delivery_the_recorder_shares_the_plant_process():
    for grouping in ('none', 'per-mount', 'all'):
        layout = processes('modal', grouping, record=True, intra_process=True)
        assert all(name != 'recorder' for name, _ in layout)
        assert layout[-1][1][-2:] == [('recorder', ''), ('plant_sim', '')]
    assert processes('modal', 'all', intra_process=True) == processes('modal', 'all')


def _spec(structure, **user):
    return TableSpec(
        structure=structure,
        compose='per-mount',
        clock_mode='lockstep',
        duration=1.0,
        launch=LaunchSpec(nodes=(), params_file=default_config_path()),
        user=user,
    )


def test_each_mount_gets_its_own_static_pressure_and_the_per_mount_gain():
    spec = _spec('per_mount')
    params = table_parameters(spec)
    values = table_values(spec)
    p0 = build_table_parameters(values['plant_sim']).static_pressures
    assert len(set(p0)) == 4  # the CoG offset loads every mount differently (T1)
    knowledge = values['table_controller']
    gain = per_mount_tdc_config(
        table_model(knowledge), tdc_config(values['tdc_controller']), knowledge
    ).gain
    for i, ns in enumerate(topics.MOUNT_NAMESPACES):
        assert params[f'/{ns}/state_estimator']['static_pressure'] == p0[i]
        assert params[f'/{ns}/actuator_compensator']['static_pressure'] == p0[i]
        assert params[f'/{ns}/tdc_controller']['gain'] == gain
    assert '/table_controller' not in params
    modal = table_parameters(_spec('modal'))
    assert [modal['/table_controller'][f'static_pressure_{m}'] for m in 'fl fr rl rr'.split()] == (
        list(p0)
    )
    assert not any(k.endswith('/state_estimator') for k in modal)


@pytest.mark.parametrize(
    ('args', 'names'),
    [
        (
            ['--structure', 'modal', '--set', 'state_estimator.lowpass_cutoff=100'],
            'lowpass_cutoff',
        ),
        (
            ['--structure', 'per-mount', '--set', 'table_controller.pitch_gain_fraction=1.1'],
            'pitch_gain_fraction',
        ),
        (
            ['--structure', 'modal', '--set', 'table_controller.per_mount_gain=3e4'],
            'per_mount_gain',
        ),
        (['--set', 'table_controller.static_pressure_fl=3e5'], 'static_pressure_fl'),
        (['--set', 'plant_sim.plant=single'], 'plant'),
        (['--set', 'plant_sim.table_mas=300'], 'table_mas'),
        (['--structure', 'per-mount', '--set', 'tdc_controller.gain=3e4'], 'gain'),
        (['--rig'], '--rig'),
        (['--transport', 'UDPv4'], '--transport'),
        (['--host-a', 'x', '--host-b', 'y'], '--host-a'),
        (['--compose', 'some'], None),
    ],
)
def test_a_value_the_table_would_not_read_is_refused_in_one_line(capsys, args, names):
    try:
        code = main(['--table', *args])
    except SystemExit as exc:  # argparse: a choice not among --compose's
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    if names is not None:
        assert len(err) == 1 and names in err[0] and err[0].startswith('pneutdc-launch: error:')


def test_compose_refuses_an_unknown_node_in_one_line(capsys):
    assert compose.main(['state_estimator@mount_fl', 'tdc_control@mount_fl']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'tdc_control'" in err[0]
    assert compose.main(['tdc_controller@mount_fl', 'tdc_controller@/mount_fl/']) == 2
