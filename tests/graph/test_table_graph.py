"""The four-mount table's node graph over real processes and loopback DDS (issue 13, phase 2).

Each test starts ``pneutdc-launch --table``'s processes (:mod:`pneutdc_bringup.table_launch`)
in a DDS domain of its own, records a bag, and compares it with the offline four-mount
simulator (:func:`pneutdc_analysis.table_sim.simulate_table`) of the same parameters and seed.
Lockstep only: the realtime figures are the benchmark's (benchmarks/bench_table_graph.py).
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest

from pneutdc_analysis import bags
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_analysis.table_bags import load_table_bag, table_structure
from pneutdc_analysis.table_sim import simulate_table
from pneutdc_bringup.launcher import LaunchSpec
from pneutdc_bringup.table_launch import TableSpec, launch_table, table_values
from pneutdc_common import topics
from pneutdc_common.ros.domain import pick_domain_id
from pneutdc_plant.config import build_table_parameters

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 2.0
N = int(DURATION * 1000)
BIAS = 2.5


def _spec(tmp: Path, structure: str, compose: str, intra_process: bool = False) -> TableSpec:
    return TableSpec(
        intra_process=intra_process,
        structure=structure,
        compose=compose,
        clock_mode='lockstep',
        duration=DURATION,
        launch=LaunchSpec(
            nodes=(),
            params_file=default_config_path(),
            domain_id=pick_domain_id(),
            log_dir=tmp / 'logs',
        ),
        bag=tmp / 'bag',
        stats_file=tmp / 'stats.json',
    )


def _run_and_compare(
    tmp: Path, structure: str, compose: str, intra_process: bool = False
) -> dict[str, str]:
    spec = _spec(tmp, structure, compose, intra_process)
    status, graph = launch_table(spec, timeout=120)
    assert status == 0, {n: graph.log(n)[-1500:] for n in graph.procs}
    logs = {n: graph.log(n) for n in graph.procs}
    values = table_values(spec)
    offline = simulate_table(values, structure, DURATION, settle=0.0)
    p0 = build_table_parameters(values['plant_sim']).static_pressures
    wanted = {}
    for i in range(4):
        for topic, field in (
            (topics.BASE_ACCEL, 'imu.z'),
            (topics.PAYLOAD_ACCEL, 'imu.z'),
            (topics.CHAMBER_PRESSURE, 'fluid_pressure'),
            (topics.VALVE_COMMAND, 'float64'),
        ):
            wanted['/' + topics.mount_topic(i, topic)] = field
    s = bags.read_series(tmp / 'bag', wanted)
    for i in range(4):
        name = topics.MOUNT_NAMESPACES[i]
        payload = s['/' + topics.mount_topic(i, topics.PAYLOAD_ACCEL)]
        base = s['/' + topics.mount_topic(i, topics.BASE_ACCEL)].values
        pressure = s['/' + topics.mount_topic(i, topics.CHAMBER_PRESSURE)].values
        commands = s['/' + topics.mount_topic(i, topics.VALVE_COMMAND)].values
        # bit for bit: every sample of every mount, the sensors and the valve commands
        assert payload.values.size == N, name
        assert np.array_equal(payload.values, offline['payload_accel'][:, i]), name
        assert np.array_equal(base, offline['base_accel'][:, i]), name
        # the absolute pressure P0_i + p of each mount's own static pressure (decision T1)
        assert np.array_equal(pressure, p0[i] + offline['chamber_pressure'][:, i]), name
        assert np.all(np.diff(payload.stamp_ns) == 1_000_000) and payload.stamp_ns[0] == 0
        # every sample's command, the last ones included (the plant deactivates the chain
        # once every sample has its command); after the run only the bias
        assert np.array_equal(commands[:N], offline['valve_voltage'][:, i]), name
        assert np.all(commands[N:] == BIAS) and commands.size <= N + 2, name
    # the TDCs acted: the commands are not the bias
    assert np.max(np.abs(offline['valve_voltage'] - BIAS)) > 1e-3
    # the table reader of the analysis puts the graph's four mounts on one time base: the
    # offline samples, the absolute pressures, TDC on throughout (its demands' blend)
    rec = load_table_bag(tmp / 'bag')
    assert rec.quality['common']['analysed_samples'] == N and rec.quality['common']['gaps'] == 0
    for name in ('base_accel', 'payload_accel'):
        assert np.array_equal(rec.result[name], offline[name]), name
    assert np.array_equal(rec.result['chamber_pressure'], p0 + offline['chamber_pressure'])
    assert table_structure(tmp / 'bag') == structure
    for r in rec.mounts:
        assert r.levels is not None and r.levels.on_fraction(r.mask) == 1.0
    return logs


def test_lockstep_modal_table_graph_reproduces_the_offline_table_bit_for_bit(tmp_path):
    # table_controller + four compensators, one process per mount (--compose per-mount)
    _run_and_compare(tmp_path, 'modal', 'per-mount')


def test_lockstep_per_mount_table_graph_in_one_process_reproduces_the_offline_table(tmp_path):
    # four unchanged chains under mount_fl ... mount_rr, every node in one process on one
    # executor (--compose all)
    _run_and_compare(tmp_path, 'per_mount', 'all')


def test_lockstep_modal_table_with_in_process_delivery_reproduces_the_offline_table(tmp_path):
    # every node and the recorder in one process, their messages delivered in-process
    # (--compose all --intra-process, pneutdc_common.ros.local): the same bag, bit for bit
    logs = _run_and_compare(tmp_path, 'modal', 'all', intra_process=True)
    assert list(logs) == ['table']  # the recorder shares the plant's process
    line = next(x for x in logs['table'].splitlines() if 'in-process:' in x)
    delivered, sent = (int(w) for w in re.findall(r'(\d+) (?:messages delivered|also sent)', line))
    # per sample: 12 sensor messages to table_controller and recorder, 4 compensators'
    # pressures, demands and commands, ...: all of them in-process, none over DDS (no
    # subscription outside the process but the launcher's, which takes no loop topic)
    assert delivered > 20 * N and sent == 0, line


def test_the_one_isolator_plant_refuses_the_table_parameters(tmp_path):
    # a table_* value given to plant: single would be ignored: refused in one line, exit 2
    done = subprocess.run(
        [
            sys.executable,
            '-m',
            'pneutdc_plant.plant_sim_node',
            '--ros-args',
            '-p',
            'table_mass:=300.0',
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, 'ROS_DOMAIN_ID': str(pick_domain_id())},
    )
    assert done.returncode == 2, done.stderr
    lines = [x for x in done.stderr.splitlines() if 'table_mass' in x]
    assert len(lines) == 1 and 'plant: table' in lines[0], done.stderr
