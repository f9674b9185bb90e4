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
        (
            ['--set', 'tdc_controller.gain=30000 # x'],
            "'30000 # x' holds a YAML comment (#): give the value alone",
        ),
        (  # once printed as '--set ...: --set ...: ...'
            ['--set', 'tdc_controller.gain=[1,2]'],
            "error: --set tdc_controller.gain=[1,2]: '[1,2]' is not a single value",
        ),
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
        (
            ['--duration', 'nan'],
            '--duration nan: must be a finite number of seconds in 0 .. 1e+07',
        ),
        (
            [
                '--set',
                'state_estimator.qos_overrides./payload/accel.subscription.reliability=sure',
            ],
            'reliability must be one of reliable, best_effort, system_default',
        ),
        (
            ['--set', 'state_estimator.qos_overrides./payload/accel.reader.depth=5'],
            'a QoS override is qos_overrides./TOPIC.publisher|subscription.POLICY',
        ),
        (['--duration', '1e12'], '--duration 1e+12: must be a finite number of seconds'),
        (['--duration', '0.0001'], '--duration 0.0001: shorter than one sample (1 ms)'),
        (['--rt-priority', '99'], '--rt-priority 99: must be 1 .. 98 (the chain runs one level'),
        (['--record', str(TAKEN / 'x' / 'bag')], f'{TAKEN} is not a directory'),
        (['--namespace', 'a' * 200], '(200 characters): at most 150'),
        (
            ['--set', 'plant_sim.duration=3'],
            "--set plant_sim.duration=3.0 and --duration 1.0: both set the plant's duration",
        ),
        (
            ['--mode', 'passive', '--set', 'tdc_controller.enabled=true'],
            'and --mode passive: both set',
        ),
        (
            ['--table', '--mode', 'passive', '--set', 'table_controller.enabled=true'],
            'and --mode passive: both set',
        ),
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
        # ground options the run's ground does not read (they were accepted, without effect)
        (['--ground-criterion', 'VC-Z'], '--ground-criterion VC-Z: not read by the random'),
        (
            ['--ground-kind', 'criterion', '--ground-criterion', 'VC-A', '--ground-rms', '1e-3'],
            '--ground-rms 0.001: not read by the criterion ground (it reads --ground-criterion',
        ),
        (['--ground-kind', 'none', '--ground-rms', '0.1'], 'not read by the none ground'),
        (['--ground-kind', 'sine', '--ground-band', '1', '5'], '--ground-band 1.0 5.0: not read'),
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


@pytest.mark.parametrize(
    ('args', 'line'),
    [
        (['--log-dir', str(TAKEN)], 'exists and is not a directory'),
        (['--log-dir', ''], "argument --log-dir: empty path ''"),
        (['--record', ' '], "argument --record: empty path ' '"),
        (['--compose', 'bogus'], "argument --compose: invalid choice: 'bogus'"),
    ],
)
def test_an_argument_argparse_refuses_is_one_line_too(args, line, capsys):
    # not the usage block before the error (pneutdc_common.cli.ArgumentParser)
    with pytest.raises(SystemExit) as exc:
        launcher.main(['--duration', '1', *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2
    assert len(err) == 1 and err[0].startswith('pneutdc-launch: error: '), err
    assert line in err[0] and err[0].endswith('(see pneutdc-launch --help)'), err[0]


@pytest.mark.parametrize(
    ('text', 'args', 'line'),
    [
        (b'\xfd\x00binary', [], 'not a text (UTF-8) YAML file'),
        (b'tdc_controller:\n  ros__parameters:\n    gain: [\n', [], 'is not valid YAML: '),
        (b'just a string\n', [], 'must map node names to parameters'),
        (b'tdc_controller:\n  gain: 1.0\n', [], 'needs a "ros__parameters:" mapping'),
        (
            b'nosuchnode:\n  ros__parameters:\n    gain: 1.0\n',
            [],
            "section 'nosuchnode': no node is named 'nosuchnode'",
        ),
        (  # ROS would not apply it to /lab1/tdc_controller, without a word
            b'tdc_controller:\n  ros__parameters:\n    gain: 20000.0\n',
            ['--namespace', 'lab1'],
            "section 'tdc_controller': it does not reach /lab1/tdc_controller (--namespace "
            "lab1): name it '/**/tdc_controller' or '/lab1/tdc_controller'",
        ),
        (
            b'/lab2/tdc_controller:\n  ros__parameters:\n    gain: 20000.0\n',
            [],
            "section '/lab2/tdc_controller': it does not reach /tdc_controller",
        ),
        (
            b'tdc_controller:\n  ros__parameters:\n    gian: 1.0\n',
            [],
            "lab.yaml: unknown parameter 'gian' for node 'tdc_controller'; did you mean gain?",
        ),
    ],
)
def test_a_labs_params_file_is_checked_before_any_node_starts(tmp_path, capsys, text, args, line):
    # every section must reach a node of the run and every value be one the node takes; a
    # file that is not a parameter file at all is one line, not the nodes' tracebacks
    lab = tmp_path / 'lab.yaml'
    lab.write_bytes(text)
    code = launcher.main(['--duration', '1', '--params', str(lab), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith('pneutdc-launch: error: '), err
    assert line in err[0], err[0]


def test_a_labs_params_file_that_reaches_the_nodes_is_taken(tmp_path):
    lab = tmp_path / 'lab.yaml'
    lab.write_text(
        "'/**/tdc_controller':\n  ros__parameters:\n    gain: 20000\n    use_sim_time: false\n"
        "'/**/state_estimator':\n  ros__parameters:\n    qos_overrides:\n      /payload/accel:\n"
        '        subscription:\n          reliability: reliable\n'
    )
    spec = launcher.build_spec(launcher.parse_args(['--params', str(lab), '--namespace', 'lab1']))
    assert spec.extra_params == [lab]
    spec = launcher.build_spec(launcher.parse_args(['--params', str(lab)]))
    assert spec.extra_params == [lab]


def test_a_section_for_a_node_the_run_does_not_start_is_said_not_refused(tmp_path, capsys):
    # a lab-wide overlay (the commissioning's has plant_sim, for the simulator, on a rig)
    lab = tmp_path / 'lab.yaml'
    lab.write_text("'/**/recorder':\n  ros__parameters:\n    flush_period: 0.5\n")
    launcher.build_spec(launcher.parse_args(['--params', str(lab)]))
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"pneutdc-launch: note: --params {lab}: section '/**/recorder' is for recorder, which "
        'this run does not start'
    ]


@pytest.mark.parametrize(
    'args',
    [
        ['--duration=nan'],
        ['--duration=-1'],
        ['--resolution=0'],
        ['--skip=100', '--duration', '20'],
        ['--table-duration=inf'],
    ],
)
def test_the_demo_refuses_what_its_runs_could_not_honour_before_any_run(args, capsys, tmp_path):
    # they once started the passive graph (and left a bag in --out) or failed late, rc 1
    from pneutdc_bringup import demo

    out = tmp_path / 'demo'
    code = demo.main(['--out', str(out), '--no-progress', *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith('pneutdc-demo: error: --'), err
    assert not out.exists()


@pytest.mark.parametrize(
    'main',
    ['pneutdc_analysis.sim_cli', 'pneutdc_analysis.transmissibility', 'pneutdc_bringup.demo'],
)
def test_an_out_that_is_a_file_is_refused_in_one_line(main, capsys):
    import importlib

    module = importlib.import_module(main)
    head = ['ideal', '--duration', '1'] if main.endswith('sim_cli') else []
    entry = module.cli if main.endswith('transmissibility') else module.main  # the console script
    with pytest.raises(SystemExit) as exc:
        entry([*head, '--out', str(TAKEN)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1, err
    assert f'argument --out: {TAKEN} exists and is not a directory' in err[0], err[0]


def test_a_qos_override_can_be_set_as_in_a_params_file():
    # the ROS way (qos_overrides./TOPIC.subscription.POLICY) from --set too: it was refused
    # ("has no parameter"), while the same override in a --params file ran
    key = 'qos_overrides./payload/accel.subscription.reliability'
    spec = launcher.build_spec(launcher.parse_args(['--set', f'state_estimator.{key}=reliable']))
    assert spec.overrides['state_estimator'][key] == 'reliable'
