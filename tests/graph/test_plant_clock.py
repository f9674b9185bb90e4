"""A realtime plant held off its clock says so on /diagnostics, and how fast it caught up.

Real processes over loopback DDS: ``plant_sim`` in realtime and the recorder, started as
``pneutdc-launch`` starts them (SCHED_FIFO, one CPU, as the realtime graph tests run). The
plant is stopped for 0.3 s (SIGSTOP, SIGCONT): a machine that held the loop off. When it runs
again it produces the samples of the pause in a burst, every one of them more than a period
late, until it has caught up. A report that then said only "running" would hide a missed
deadline for every one of those samples: the plant's report after the pause must WARN
"behind the wall clock", and its values must carry the episode (its length and its peak, the
pause) and the spare time per sample it showed while it caught up.
"""

from __future__ import annotations

import signal
import time

import graphutil
from graphutil import diagnostics, started
import pytest

from pneutdc_bringup.launcher import GraphProcess

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PAUSE = 0.3  # s


def test_a_plant_held_off_its_clock_warns_behind_the_wall_clock_and_names_the_episode(tmp_path):
    spec = graphutil.spec(
        tmp_path, 'clock', nodes=['plant_sim', 'recorder'], clock_mode='realtime',
        duration=8.0, start_delay=0.5,
    )  # fmt: skip
    graph = GraphProcess(spec)
    graph.start()
    try:
        started(graph)
        time.sleep(2.5)
        plant = graph.procs['plant_sim']
        stopped = time.time_ns()
        plant.send_signal(signal.SIGSTOP)
        time.sleep(PAUSE)
        plant.send_signal(signal.SIGCONT)
        assert plant.wait(timeout=60) == 0
        time.sleep(1.0)
    finally:
        graph.stop()
    plant_reports = [d for d in diagnostics(tmp_path / 'clock_bag') if d[1].endswith('plant')]
    after = [d for d in plant_reports if d[0] > stopped]
    assert after, 'no plant report after the pause'
    behind = [d for d in after if 'behind the wall clock' in d[3]]
    assert behind, [d[3] for d in after]
    assert all(d[2] == 1 for d in behind)  # WARN
    values = behind[0][4]
    assert int(values['late_episodes']) >= 1
    assert int(values['late_ticks']) >= 250  # at least the samples of the pause, all late
    # The episode that ended once the plant had caught up: as long as the pause at least
    # (its samples came late one by one), and its peak the pause (less what the host took).
    last = after[-1][4]
    assert int(last['longest_late_episode_ticks']) >= 250, last
    assert float(last['longest_late_episode_peak_ms']) >= 250.0, last
    assert 0.0 < float(last['spare_fraction_estimate']) <= 1.0, last
    # the reports before it did not invent a pause of that size
    before = [d for d in plant_reports if d[0] < stopped and 'late_episodes' in d[4]]
    assert before and all(
        float(d[4].get('longest_late_episode_peak_ms', 0.0)) < 250.0 for d in before
    ), [d[4] for d in before]
