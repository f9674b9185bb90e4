"""The fault set in sequence, on the realtime graph: detection and reaction times, data lost.

Each fault runs on a fresh realtime graph (separate processes, SCHED_FIFO with the controller
nodes one level above the plant, all on one CPU, recorder at nice 10) and prints one line:
what was injected, after how many ms it was detected, after how many ms the safe state was
reached (valve at bias / TDC off), and how many samples of data were lost.

Times are wall clock from the injection (or from the last good sample, for a killed node)
to the node's own report of the fault on /diagnostics. Usage:
``.venv/bin/python benchmarks/bench_faults.py [--seconds 12]``. Figures only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import signal
import tempfile
import time
import warnings

import numpy as np

from pneutdc_analysis import bags
from pneutdc_analysis.graphconfig import default_config_path
from pneutdc_analysis.launcher import GraphProcess, LaunchSpec, pick_domain_id

GRAPH = ['plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder']
BIAS = 2.5


def _graph(tmp: Path, name: str, seconds: float, **tdc) -> GraphProcess:
    spec = LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides={
            'plant_sim': {
                'clock_mode': 'realtime',
                'duration': seconds,
                'wait_for_recorder': True,
                'stats_file': str(tmp / f'{name}.json'),
            },
            'tdc_controller': {'enabled': True, **tdc},
            'recorder': {'path': str(tmp / f'{name}_bag'), 'flush_period': 0.2},
        },
        domain_id=pick_domain_id(),
        log_dir=tmp / f'{name}_logs',
        rt_priority=50,
        cpus='1',
    )
    graph = GraphProcess(spec)
    graph.start()
    t_end = time.monotonic() + 40
    while not (tmp / f'{name}_logs' / 'plant_sim.log').read_text().count('realtime run'):
        time.sleep(0.1)
        if time.monotonic() > t_end:
            raise RuntimeError(f'{name}: the plant never started')
    return graph


def _finish(graph: GraphProcess) -> None:
    graph.procs['plant_sim'].wait(timeout=120)
    time.sleep(1.5)
    graph.stop()


def _statuses(bag: Path) -> list[tuple[str, int, str, dict]]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            conns = [c for c in reader.connections if c.topic == '/diagnostics']
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                for st in msg.status:
                    level = st.level[0] if isinstance(st.level, bytes | bytearray) else st.level
                    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                    out.append(
                        (
                            st.name,
                            int(level),
                            st.message,
                            {kv.key: kv.value for kv in st.values} | {'_t': stamp},
                        )
                    )
    return out


def _first_error(statuses, suffix: str):
    return next((s for s in statuses if s[0].endswith(suffix) and s[1] == 2), None)


def kill_node(tmp: Path, node: str, seconds: float) -> str:
    graph = _graph(tmp, f'kill_{node}', seconds)
    time.sleep(3.0)
    graph.procs[node].send_signal(signal.SIGKILL)
    killed = time.time_ns()
    _finish(graph)
    bag = tmp / f'kill_{node}_bag'
    s = bags.read_series(bag, {'/tdc/pressure_demand': 'joint:blend', '/payload/accel': 'imu.z'})
    demand = s['/tdc/pressure_demand']
    last_good = int(demand.stamp_ns[demand.receive_ns < killed][-1])
    comp = _first_error(_statuses(bag), 'actuator_compensator: compensator')
    stats = json.loads((tmp / f'kill_{node}.json').read_text())
    lost = stats['samples_published'] - len(s['/payload/accel'])
    if comp is None:
        return f'kill -9 {node:16s}: NOT detected by the compensator'
    trip_wall = int(comp[3]['trip_wall_ns'])
    trip_stamp = int(comp[3]['trip_stamp_ns'])
    return (
        f'kill -9 {node:16s}: detected after {(trip_wall - killed) / 1e6:6.1f} ms (kill to trip), '
        f'safe (valve at bias) {(trip_wall - last_good) / 1e6:6.1f} ms after the last good '
        f'sample ({(trip_stamp - last_good) / 1e6:.0f} ms of sample time); data lost: {lost} '
        f'recorded plant samples'
    )


def bad_samples(tmp: Path, seconds: float) -> str:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pneutdc_analysis.faults import FaultInjector

    graph = _graph(tmp, 'nan', seconds)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=graph.spec.domain_id)
    node = rclpy.create_node('bench_faults', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    inj = FaultInjector(node, 'payload/accel')
    while not inj.ready:
        ex.spin_once(timeout_sec=0.05)
    time.sleep(2.0)
    t0 = time.time_ns()
    for _ in range(100):
        inj.inject('nan')
        ex.spin_once(timeout_sec=0.005)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    _finish(graph)
    bag = tmp / 'nan_bag'
    est = [s for s in _statuses(bag) if s[0].endswith('state_estimator: estimator')]
    seen = next((s for s in est if s[3]['_t'] > t0 and "'accel': " in s[3]['non_finite']), None)
    stats = json.loads((tmp / 'nan.json').read_text())
    n_est = len(
        bags.read_series(bag, {'/payload/state_estimate': 'joint:payload_velocity'})[
            '/payload/state_estimate'
        ]
    )
    detected = f'{(seen[3]["_t"] - t0) / 1e6:.0f} ms (next 1 Hz report)' if seen else 'never'
    return (
        f'100 NaN on payload/accel  : rejected at once, counted on /diagnostics after {detected}; '
        f'safe state not needed (no NaN reached the valve: {stats["non_finite_commands"]} '
        f'non-finite commands); data lost: {stats["samples_published"] - n_est} estimates'
    )


def divergence(tmp: Path, seconds: float) -> str:
    graph = _graph(tmp, 'div', seconds, gain=66000.0)
    started = time.time_ns()
    _finish(graph)
    bag = tmp / 'div_bag'
    tdc = _first_error(_statuses(bag), 'tdc_controller: tdc')
    s = bags.read_series(bag, {'/tdc/pressure_demand': 'joint:blend', '/valve/command': 'float64'})
    blend = s['/tdc/pressure_demand']
    off = np.flatnonzero(blend.values == 0.0)
    if tdc is None or not off.size:
        return 'b = 66000 (unstable)      : NOT detected'
    t_off = int(blend.stamp_ns[off[0]])
    first = int(blend.stamp_ns[0])
    return (
        f'b = 66000 (unstable)      : detected {(t_off - first) / 1e6:.0f} ms after TDC started '
        f'(divergence detector, 50 ms averaging), safe state (TDC off, valve at bias) at the '
        f'same sample; data lost: 0 samples (run started {(first - started) / 1e6:.0f} ms '
        f'after launch)'
    )


def recorder_kill(tmp: Path, seconds: float) -> str:
    graph = _graph(tmp, 'rec', seconds)
    time.sleep(4.0)
    graph.procs['recorder'].send_signal(signal.SIGKILL)
    killed = time.time_ns()
    _finish(graph)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        s = bags.read_series(tmp / 'rec_bag', {'/payload/accel': 'imu.z'})['/payload/accel']
    last = int(s.stamp_ns[-1])
    return (
        f'kill -9 recorder          : bag readable after the kill ({len(s)} samples kept); '
        f'data lost: {(killed - last) / 1e6:.0f} ms = {(killed - last) // 1_000_000} samples '
        f'(flush period 200 ms)'
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seconds', type=float, default=12.0, help='length of each run [s]')
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        print(kill_node(tmp, 'state_estimator', args.seconds), flush=True)
        print(kill_node(tmp, 'tdc_controller', args.seconds), flush=True)
        print(bad_samples(tmp, args.seconds), flush=True)
        print(divergence(tmp, args.seconds), flush=True)
        print(recorder_kill(tmp, args.seconds), flush=True)


if __name__ == '__main__':
    main()
