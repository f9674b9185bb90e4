"""pneutdc-launch and pneutdc-sim refuse what they cannot honour: one line, exit 2, nothing
started (issue "Safety holes", items 7 and 8)."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import pytest

from pneutdc_analysis import sim_cli
from pneutdc_bringup import launcher

#: A file that exists wherever the tests run (the mutation tree has no README): a bag path
#: that is already taken
TAKEN = Path(__file__).resolve()


@pytest.mark.parametrize(
    ('args', 'line'),
    [
        (
            ['--set', 'tdc_controller.gain=abc'],
            "--set tdc_controller.gain=abc: parameter 'gain' must be a number Pa s^2/m, got 'abc'",
        ),
        (['--set', 'foo.gain=1'], "--set foo.gain=1: no node 'foo' in this graph (nodes: "),
        (['--set', 'x.y='], '--set x.y=: no value'),
        (['--set', 'tdc_controller.gian=1'], "tdc_controller has no parameter 'gian'; did you"),
        (['--set', 'tdc_controller.gain=1e9'], 'tdc_controller.gain=1e9: '),
        (['--set', 'recorder.path=x'], "no node 'recorder' in this graph"),  # not recording
        (['--domain-id', 'abc'], '--domain-id abc: a ROS_DOMAIN_ID is an integer in 0..232'),
        (['--domain-id', '-5'], '--domain-id -5: a ROS_DOMAIN_ID is an integer in 0..232'),
        (['--params', '/no/such.yaml'], '--params /no/such.yaml: no such file'),
        (['--namespace', '9bad'], "--namespace '9bad': a ROS namespace is names"),
        (['--record', str(TAKEN)], 'already exists; a bag is never overwritten'),
        (['--rig', '--clock', 'lockstep'], '--clock lockstep with --rig'),
        (['--intra-process'], '--intra-process: only where nodes share a process'),
        (['--compose', 'none', '--intra-process'], '--intra-process: only where nodes share'),
        (['--single-process', '--compose', 'per-mount'], '--compose per-mount with --single-pro'),
        (
            ['--compose', 'all', '--host-a', 'a', '--host-b', 'b'],
            '--host-a/--host-b: not with --single-process or --compose all (one process runs',
        ),
        (['--cpus', 'one'], "--cpus 'one': a CPU list as taskset -c takes it"),
        (['--storage', 'sqlite3'], '--storage sqlite3: only with --record'),
        (['--single-process', '--log-dir', 'x'], '--log-dir with --single-process: every node'),
        (['--single-process', '--lifecycle-timeout', '5'], '--lifecycle-timeout with --single'),
        (['--table', '--compose', 'all', '--lifecycle-timeout', '5'], 'with --compose all: '),
        (['--lifecycle-timeout', 'nan'], '--lifecycle-timeout nan: a positive, finite number'),
        (['--table', '--lifecycle-timeout', '-1'], '--lifecycle-timeout -1: a positive'),
        (['--table', '--storage', 'mcap'], '--storage mcap: only with --record'),
        (['--cpus', '0,4096'], "--cpus '0,4096': CPU 4096 is not one this machine lets us use"),
        (['--table', '--cpus', '1-'], "--cpus '1-': a CPU list"),
        (['--single-process', '--cpus', '4096'], "--cpus '4096': CPU 4096 is not one"),
        (
            ['--structure', 'per-mount', '--compose', 'none'],
            '--structure per-mount: an option of the four-mount table (with --table)',
        ),
    ],
)
def test_the_launcher_refuses_bad_arguments_with_one_line(args, line, capsys):
    code = launcher.main(['--duration', '1', *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith('pneutdc-launch: error: '), err
    assert line in err[0], err[0]


def test_the_chain_in_one_process_is_one_command_at_the_chains_priority():
    args = launcher.parse_args(
        ['--compose', 'per-mount', '--intra-process', '--rt-priority', '50', '--cpus', '0']
    )
    spec = launcher.build_spec(args)
    assert spec.processes() == [
        ('chain', ['state_estimator', 'tdc_controller', 'actuator_compensator']),
        ('plant_sim', ['plant_sim']),
    ]
    cmd = launcher.node_command(spec, 'chain')
    # the chain one SCHED_FIFO level above the plant, as its nodes are when apart
    assert cmd[:6] == ['taskset', '-c', '0', 'chrt', '-f', '51'], cmd
    at = cmd.index('pneutdc_bringup.compose')
    assert cmd[at + 1 : at + 5] == [
        '--intra-process',
        'state_estimator',
        'tdc_controller',
        'actuator_compensator',
    ]
    assert launcher.node_command(spec, 'plant_sim')[:6] == [
        'taskset',
        '-c',
        '0',
        'chrt',
        '-f',
        '50',
    ]
    # the plant stops first (the valve to bias), the chain next, the recorder last
    with_rec = launcher.build_spec(
        launcher.parse_args(['--compose', 'per-mount', '--record', 'runs/never_written'])
    )
    assert launcher.GraphProcess(with_rec).stop_order() == ['plant_sim', 'chain', 'recorder']
    apart = launcher.build_spec(launcher.parse_args([]))
    assert [n for n, _ in apart.processes()] == [
        'state_estimator',
        'tdc_controller',
        'actuator_compensator',
        'plant_sim',
    ]


def test_compose_all_is_the_single_process(monkeypatch):
    seen = []
    monkeypatch.setattr(
        launcher, 'run_single_process', lambda spec, intra_process: seen.append(intra_process)
    )
    launcher.main(['--compose', 'all', '--intra-process', '--duration', '1'])
    assert seen == [True]


def test_numbers_are_read_as_a_user_writes_them():
    from pneutdc_analysis.graphvalues import parse_set

    got = parse_set(['tdc_controller.gain=3e4', 'tdc_controller.ramp_time=1', 'plant_sim.seed=4'])
    assert got == {'tdc_controller': {'gain': 30000.0, 'ramp_time': 1.0}, 'plant_sim': {'seed': 4}}
    assert isinstance(got['tdc_controller']['ramp_time'], float)


@pytest.mark.parametrize(
    ('args', 'line'),
    [
        (['--set', 'tdc_controller.gain='], '--set tdc_controller.gain=: no value'),
        (['--set', 'nope.gain=1'], "--set nope.gain=1: no node 'nope'"),
    ],
)
def test_the_simulator_refuses_bad_sets(args, line, capsys, tmp_path):
    code = sim_cli.main(['ideal', '--duration', '1', '--out', str(tmp_path / 'o'), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert any(line in x for x in err), err


@pytest.mark.ros
def test_the_readme_example_with_an_integer_gain_runs(tmp_path):
    """``--set tdc_controller.gain=30000`` (an integer for a float parameter) runs."""
    from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

    domain = pick_domain_id()
    try:
        done = subprocess.run(
            [
                str(Path(sys.executable).parent / 'pneutdc-launch'),
                *('--single-process', '--duration', '2', '--domain-id', str(domain)),
                *('--set', 'tdc_controller.gain=30000'),
            ],
            env={**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        release_domain_id(domain)
    assert done.returncode == 0, done.stderr[-2000:]
    assert 'INTEGER' not in done.stderr


def test_the_bag_format_of_a_labs_file_is_not_overridden_by_a_launcher_default(tmp_path):
    # `--storage` used to default to mcap and was always passed on: a lab's --params file
    # with `recorder: storage: sqlite3` lost to it without a word. Only a given --storage
    # overrides now; the lab's file (given after the shipped one) then decides.
    lab = tmp_path / 'lab.yaml'
    lab.write_text('recorder:\n  ros__parameters:\n    storage: sqlite3\n')
    base = ['--record', str(tmp_path / 'bag'), '--params', str(lab)]
    spec = launcher.build_spec(launcher.parse_args(base))
    assert 'storage' not in spec.overrides.get('recorder', {}), spec.overrides
    assert spec.extra_params == [lab]
    given = launcher.build_spec(launcher.parse_args([*base, '--storage', 'mcap']))
    assert given.overrides['recorder']['storage'] == 'mcap'
