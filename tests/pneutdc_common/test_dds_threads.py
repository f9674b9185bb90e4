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


HOLD_PROBE = r"""
import json, os, rclpy
from pneutdc_common.ros.spin import RealtimeHold
def policies():
    out = {}
    for tid in os.listdir('/proc/self/task'):
        name = open(f'/proc/self/task/{tid}/comm').read().strip()
        out[f'{name}:{tid}'] = [os.sched_getscheduler(int(tid)),
                                os.sched_getparam(int(tid)).sched_priority]
    return out
hold = RealtimeHold()
held = hold.hold()
rclpy.init()
node = rclpy.create_node('probe')
during = policies()
hold.release()
print(json.dumps({'held': held, 'during': during, 'after': policies()}))
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root here')
def test_no_dds_thread_is_created_at_the_loops_priority_and_the_loop_gets_it_back():
    # F4: the async writer thread spun from its creation at SCHED_FIFO, keeping the main
    # thread (same priority, same CPU) from ever demoting it. Held: every DDS thread starts
    # at normal priority; released: all but the async writer run at the loop's priority.
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': '232'}
    done = subprocess.run(
        ['chrt', '-f', '12', sys.executable, '-c', HOLD_PROBE],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got['held'] is True
    assert any(k.startswith('dds.asyn') for k in got['during']), got['during']
    dds = {k: p for k, p in got['during'].items() if k.startswith('dds.')}
    assert dds and all(p == [os.SCHED_OTHER, 0] for p in dds.values()), got['during']
    for k, p in got['after'].items():
        want = [os.SCHED_OTHER, 0] if k.startswith('dds.asyn') else [os.SCHED_FIFO, 12]
        assert p == want, (k, p)


def test_a_process_at_normal_priority_is_not_held():
    from pneutdc_common.ros.spin import RealtimeHold

    hold = RealtimeHold()
    assert hold.hold() is False and hold.release() == []
