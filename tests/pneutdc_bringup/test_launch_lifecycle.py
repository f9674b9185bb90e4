"""pneutdc-launch drives the loop nodes' lifecycle (real processes, real rclpy)."""

from __future__ import annotations

import os
from pathlib import Path
import re
import subprocess
import sys
import time

import pytest
import yaml

from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LAUNCH = Path(sys.executable).parent / 'pneutdc-launch'


def run_launch(args, timeout=90.0):
    domain = pick_domain_id()
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    env.pop('ROS_DOMAIN_ID', None)
    try:
        t0 = time.monotonic()
        done = subprocess.run(
            [str(LAUNCH), '--domain-id', str(domain), *args],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        return done, time.monotonic() - t0
    finally:
        release_domain_id(domain)


def test_a_chain_that_cannot_come_up_fails_with_the_nodes_reason(tmp_path):
    """--rig without a DAQ: the estimator never gets a sample; the launch says so and ends."""
    done, took = run_launch(
        ['--rig', '--lifecycle-timeout', '3', '--log-dir', str(tmp_path / 'logs')]
    )
    assert done.returncode == 2, done.stderr
    lines = [x for x in done.stderr.splitlines() if x.startswith('pneutdc-launch: ')]
    assert lines[0].startswith('pneutdc-launch: waiting up to 3 s for state_estimator'), lines
    # the bridge is a publisher with nothing to send (or not discovered yet, under load)
    no_input = re.compile(r'/payload/accel: no (message yet|publisher)')
    assert no_input.search(lines[0]), lines
    assert lines[-1].startswith(
        'pneutdc-launch: error: state_estimator did not activate within 3 s: '
    ), lines
    assert no_input.search(lines[-1]), lines
    assert 'is the DAQ driver publishing daq/analog_in?' in lines[-1]
    assert took < 30.0, took
    overrides = yaml.safe_load((tmp_path / 'logs' / 'overrides.yaml').read_text())
    for node in ('state_estimator', 'tdc_controller', 'actuator_compensator'):
        assert overrides[f'/**/{node}']['ros__parameters']['autostart'] is False


def test_lockstep_with_a_rig_is_refused_with_one_line():
    done, _ = run_launch(['--rig', '--clock', 'lockstep'])
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        "pneutdc-launch: error: --clock lockstep with --rig: a rig runs on its DAQ's clock "
        '(realtime)'
    )


def test_the_launcher_activates_the_chain_and_deactivates_it_before_stopping(tmp_path):
    logs = tmp_path / 'logs'
    done, _ = run_launch(['--mode', 'active', '--duration', '2', '--log-dir', str(logs)])
    assert done.returncode == 0, done.stderr
    for node in ('state_estimator', 'tdc_controller', 'actuator_compensator'):
        text = (logs / f'{node}.log').read_text()
        active = text.index(']: active')  # the launcher's activate
        inactive = text.index('inactive: not driving the loop', active)  # its deactivate
        assert active < inactive, text


def test_an_active_run_that_trips_says_so_and_exits_3(tmp_path):
    """Issue 9 item 3c: a divergence limit no table meets trips the TDC soon after it
    engages; the launcher prints the trip and the run does not pass for an active one."""
    done, _ = run_launch(
        ['--mode', 'active', '--duration', '3', '--set', 'tdc_controller.divergence_accel=1e-6']
    )
    assert done.returncode == 3, done.stderr
    lines = [x for x in done.stderr.splitlines() if x.startswith('pneutdc-launch: ')]
    tripped = [x for x in lines if ' tripped ' in x and 's after the start: ' in x]
    assert tripped and tripped[0].startswith('pneutdc-launch: tdc_controller tripped '), lines
    assert 'diverg' in tripped[0], tripped
    assert lines[-1].startswith('pneutdc-launch: the active run tripped '), lines
    # the same run, passive, has nothing to trip: exit 0
    done, _ = run_launch(
        ['--mode', 'passive', '--duration', '2', '--set', 'tdc_controller.divergence_accel=1e-6']
    )
    assert done.returncode == 0, done.stderr
    assert ' tripped ' not in done.stderr
