"""What the graph tests share: a launch spec in a domain of its own, waits, bag readers."""

from __future__ import annotations

from pathlib import Path
import time

from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.launcher import GraphProcess, LaunchSpec, experiment_overrides
from pneutdc_common.ros.domain import pick_domain_id

BIAS = 2.5
GRAPH = ['plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder']


#: Realtime runs are set up as a lab's real-time loop would be: SCHED_FIFO, the controller
#: nodes one level above the plant (each sample runs through the chain before the next is
#: taken), all on one CPU. On this 2-vCPU VM the host pauses one vCPU at a time for 5-70 ms;
#: with the nodes spread over both, one node stalls while the others run on, which the
#: 5-sample staleness limit rightly reports as a fault several times a second.
RT_PRIORITY = 50
CPUS = '1'
STALE = 5
#: With the chain at SCHED_FIFO above the plant, a demand that stops for 5 ms while the
#: pressure flows is a dead estimator or TDC, not scheduling (the default, 50 ms, is for an
#: ordinary PC without realtime scheduling).
STALE_TIME = 0.005


def spec(tmp: Path, name: str, nodes=GRAPH, **plant) -> LaunchSpec:
    realtime = plant.get('clock_mode') == 'realtime'
    return LaunchSpec(
        nodes=nodes,
        params_file=default_config_path(),
        overrides=experiment_overrides(
            str(plant.pop('clock_mode', 'lockstep')),
            plant.pop('duration', None),
            bag=tmp / f'{name}_bag' if 'recorder' in nodes else None,
            stats_file=tmp / f'{name}_stats.json',
            extra={
                'plant_sim': plant,
                'actuator_compensator': (
                    {'stale_samples': STALE, 'stale_time': STALE_TIME} if realtime else {}
                ),
                'recorder': {'flush_period': 0.2},
            },
        ),
        domain_id=pick_domain_id(),
        log_dir=tmp / f'{name}_logs',
        rt_priority=RT_PRIORITY if realtime else 0,
        cpus=CPUS if realtime else None,
    )


def started(graph: GraphProcess, timeout: float = 40.0) -> None:
    """Wait until the plant has started its run (discovery done, recorder ready)."""
    log = graph.spec.log_dir / 'plant_sim.log'
    t_end = time.monotonic() + timeout
    while ' run, ' not in (log.read_text() if log.exists() else ''):
        assert graph.failed() == {} and time.monotonic() < t_end, 'the plant never started'
        time.sleep(0.05)


def diagnostics(bag: Path) -> list[tuple[int, str, int, str, dict]]:
    """(receive ns, status name, level, message, values) of every recorded status."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for conn, t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
                values = {kv.key: kv.value for kv in st.values}
                out.append((t, st.name, level, st.message, values))
    return out


def replay_errors(bag: Path, spec: LaunchSpec, lags=None) -> dict[int, float]:
    """:func:`pneutdc_analysis.replay.bag_replay_errors` of a run of ``spec``."""
    from pneutdc_analysis.graphvalues import graph_values
    from pneutdc_analysis.replay import DEFAULT_LAGS, bag_replay_errors

    values = graph_values(spec.params_file, {'plant_sim': dict(spec.overrides['plant_sim'])})
    return bag_replay_errors(bag, values['plant_sim'], lags or DEFAULT_LAGS, spec.namespace)
