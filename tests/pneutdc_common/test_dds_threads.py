"""A realtime process creates its DDS threads at normal priority (real rclpy, real Fast DDS).

Finding F4: Fast DDS's asynchronous writer thread spun from its creation at the loop's
SCHED_FIFO priority and kept the main thread (same priority, same CPU) off the CPU for good.
``RealtimeHold`` keeps the priority off while the participant is created and gives it back
to every thread once the nodes exist, time-sliced (SCHED_RR) for Fast DDS's own threads.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

PROBE = r"""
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
changed = hold.release()
print(json.dumps({'held': held, 'during': during, 'after': policies(), 'changed': changed}))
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
def test_dds_threads_start_at_normal_priority_and_all_get_the_loops_priority_back():
    got = _probe(['chrt', '-f', '12'])
    assert got['held'] is True
    dds = {k: p for k, p in got['during'].items() if k.startswith('dds.')}
    assert any(k.startswith('dds.asyn') for k in dds), got['during']  # the thread in F4
    assert all(p == [os.SCHED_OTHER, 0] for p in dds.values()), got['during']
    # every thread back at the loop's priority, the async writer too: it sends a reliable
    # writer's repairs, which starved below the loop (design.md F4); Fast DDS's threads
    # time-sliced (SCHED_RR): a spinning async writer at SCHED_FIFO kept an equal-priority
    # thread it waited for off the CPU for good. Catches a release that leaves any thread
    # below the loop, or gives the DDS threads SCHED_FIFO.
    for k, p in got['after'].items():
        want = os.SCHED_RR if k.startswith('dds.') else os.SCHED_FIFO
        assert p == [want, 12], (k, p, got['after'])
    assert [os.SCHED_FIFO, 12] in got['after'].values()  # the main thread
    assert len(got['changed']) == len(got['after'])


def test_at_normal_priority_nothing_changes():
    got = _probe([])
    assert got['held'] is False and got['changed'] == []
    assert all(p == [os.SCHED_OTHER, 0] for p in got['after'].values())
