"""A node started realtime by the launcher: every thread at the loop's priority once up (F4).

Real rclpy, real Fast DDS, a real node process started by ``pneutdc-launch``'s
``GraphProcess`` with ``--rt-priority``: the whole path of ``chrt``, ``spin.run``'s
``RealtimeHold`` and its release.
"""

from __future__ import annotations

import os

import pytest

pytestmark = pytest.mark.ros


def thread_policies(pid: int) -> dict[str, int]:
    """``{'<thread name>:<tid>': scheduling policy}`` of every thread of process ``pid``."""
    got = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            name = open(f'/proc/{pid}/task/{tid}/comm').read().strip()
            got[f'{name}:{tid}'] = os.sched_getscheduler(int(tid))
        except OSError:  # the thread has ended
            continue
    return got


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root here')
def test_a_node_started_realtime_by_the_launcher_runs_every_thread_realtime(tmp_path):
    # The whole path: pneutdc-launch's chrt, spin.run's hold and release, a real node.
    import time

    from pneutdc_analysis.graphvalues import default_config_path
    from pneutdc_bringup.launcher import GraphProcess, LaunchSpec
    from pneutdc_common.ros.domain import pick_domain_id

    spec = LaunchSpec(
        nodes=['state_estimator'],
        params_file=default_config_path(),
        domain_id=pick_domain_id(),
        log_dir=tmp_path,
        manage_lifecycle=False,
        rt_priority=20,
    )
    graph = GraphProcess(spec)
    graph.start()
    try:
        pid = graph.procs['state_estimator'].pid
        t_end = time.monotonic() + 30
        while True:  # until the node spins: its main thread back at the loop's priority
            got = thread_policies(pid)
            if got.get(f'python:{pid}') == os.SCHED_FIFO and any('dds.asyn' in k for k in got):
                break
            assert graph.failed() == {} and time.monotonic() < t_end, got
            time.sleep(0.1)
        assert os.sched_getparam(pid).sched_priority == 21  # the chain: one above the plant
        for k, policy in got.items():
            # Fast DDS's threads time-sliced at the loop's priority (F4), the others FIFO
            want = os.SCHED_RR if k.startswith('dds.') else os.SCHED_FIFO
            assert policy == want, (k, policy)
            assert os.sched_getparam(int(k.split(':')[1])).sched_priority == 21, k
    finally:
        graph.stop()


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root here')
def test_single_process_takes_rt_priority_and_cpus_for_its_own_threads(tmp_path):
    # `--single-process --rt-priority 20 --cpus 1` was accepted and silently ignored (the
    # nodes run in the launcher's own process, which no chrt or taskset wraps). Now the
    # launcher gives them to itself before any thread exists: its main thread SCHED_FIFO 20,
    # Fast DDS's threads SCHED_RR 20 (F4), every thread on CPU 1 only.
    import subprocess
    import sys
    import time

    from pneutdc_bringup.launcher import graph_environment
    from pneutdc_common.ros.domain import pick_domain_id

    domain = pick_domain_id()
    launcher = [sys.executable, '-m', 'pneutdc_bringup.launcher']
    proc = subprocess.Popen(
        [*launcher, '--single-process', '--clock', 'realtime', '--duration', '6',
         '--rt-priority', '20', '--cpus', '1', '--domain-id', str(domain)],
        env=graph_environment(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    try:
        pid = proc.pid
        t_end = time.monotonic() + 40
        while True:  # until the nodes spin: the main thread back at the loop's priority
            got = thread_policies(pid)
            if os.sched_getscheduler(pid) == os.SCHED_FIFO and any('dds.' in k for k in got):
                break
            assert proc.poll() is None and time.monotonic() < t_end, (got, proc.poll())
            time.sleep(0.1)
        assert os.sched_getparam(pid).sched_priority == 20
        for k, policy in got.items():
            tid = int(k.rsplit(':', 1)[1])
            want = os.SCHED_RR if k.startswith('dds.') else os.SCHED_FIFO
            assert policy == want, (k, policy)
            assert os.sched_getparam(tid).sched_priority == 20, k
            assert os.sched_getaffinity(tid) == {1}, k
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
