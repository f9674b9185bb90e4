"""Fast DDS's helper threads leave the loop's realtime priority (real rclpy, real Fast DDS)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

PROBE = r"""
import json, os, rclpy
rclpy.init()
node = rclpy.create_node('probe')
from pneutdc_common.ros.spin import DDS_HELPER_THREADS, demote_dds_helpers
def policies():
    out = {}
    for tid in os.listdir('/proc/self/task'):
        name = open(f'/proc/self/task/{tid}/comm').read().strip()
        out[f'{name}:{tid}'] = os.sched_getscheduler(int(tid))
    return out
before = policies()
changed = demote_dds_helpers()
print(json.dumps({'before': before, 'after': policies(), 'changed': changed}))
node.destroy_node()
rclpy.shutdown()
"""


def _probe(prefix: list[str]) -> dict:
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': '231'}
    done = subprocess.run(
        [*prefix, sys.executable, '-c', PROBE], capture_output=True, text=True, timeout=60, env=env
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root here')
def test_under_sched_fifo_only_the_async_writer_thread_goes_to_normal_priority():
    got = _probe(['chrt', '-f', '10'])
    asyn = [k for k in got['before'] if k.startswith('dds.asyn')]
    assert asyn, got['before']  # Fast DDS has the thread this is about
    assert all(got['before'][k] == os.SCHED_FIFO for k in got['before'])
    assert sorted(int(k.split(':')[1]) for k in asyn) == sorted(got['changed'])
    for k, policy in got['after'].items():
        want = os.SCHED_OTHER if k.startswith('dds.asyn') else os.SCHED_FIFO
        assert policy == want, (k, policy)


def test_at_normal_priority_nothing_changes():
    got = _probe([])
    assert got['changed'] == [] and got['after'] == got['before']
