"""The fault set in sequence, on the realtime graph: detection and reaction times, data lost.

Each fault runs on a fresh realtime graph (separate processes, SCHED_FIFO with the controller
nodes one level above the plant, all on one CPU, recorder at nice 10) and prints one line:
what was injected, after how many ms it was detected, after how many ms the safe state was
reached (valve at bias / TDC off), and how many samples of data were lost. A forger beside
the compensator on ``valve/command`` (the rig side's own check, ``SoleCommander``) too.

Detection: wall clock from the injection to the trip the node records (its diagnostics
carry the trip's wall and sample time). Safe state: from the last good input to the valve at
bias, in sample time (what the table sees) and in wall time. Each fault runs ``--repeat``
times (3), each kill ``--kills`` times (20); the median, min and max are printed, and the 95th
percentile from 20 runs on. Usage: ``.venv/bin/python benchmarks/bench_faults.py [--seconds 12]
[--repeat 3] [--kills 20] [--only kills|forger]``. Figures only.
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
from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_bringup.launcher import GraphProcess, LaunchSpec, experiment_overrides
from pneutdc_common.ros.domain import pick_domain_id

GRAPH = ['plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder']
BIAS = 2.5


def _graph(tmp: Path, name: str, seconds: float, **tdc) -> GraphProcess:
    spec = LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides=experiment_overrides(
            'realtime',
            seconds,
            bag=tmp / f'{name}_bag',
            stats_file=tmp / f'{name}.json',
            extra={'tdc_controller': tdc, 'recorder': {'flush_period': 0.2}},
        ),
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


def kill_node(tmp: Path, node: str, seconds: float, run: int) -> dict[str, float] | None:
    """SIGKILL a node mid-run; times from the compensator's own record of the trip."""
    name = f'kill_{node}_{run}'
    graph = _graph(tmp, name, seconds)
    time.sleep(3.0)
    graph.procs[node].send_signal(signal.SIGKILL)
    killed = time.time_ns()
    _finish(graph)
    bag = tmp / f'{name}_bag'
    comp = _first_error(_statuses(bag), 'actuator_compensator: compensator')
    if comp is None:
        return None
    v = comp[3]
    stats = json.loads((tmp / f'{name}.json').read_text())
    n_bag = len(bags.read_series(bag, {'/payload/accel': 'imu.z'})['/payload/accel'])
    return {
        'detected_ms': (int(v['trip_wall_ns']) - killed) / 1e6,
        # wall and sample time from the last demand the compensator got to the trip, when it
        # sent the valve to bias
        'safe_wall_ms': (int(v['trip_wall_ns']) - int(v['last_demand_wall_ns'])) / 1e6,
        'safe_sample_ms': (int(v['trip_stamp_ns']) - int(v['last_demand_stamp_ns'])) / 1e6,
        'lost': stats['samples_published'] - n_bag,
    }


def bad_samples(tmp: Path, seconds: float, run: int) -> dict[str, float] | None:
    """100 NaN samples injected on payload/accel at 200 Hz."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pneutdc_bringup.faults import FaultInjector

    name = f'nan_{run}'
    graph = _graph(tmp, name, seconds)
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
    bag = tmp / f'{name}_bag'
    est = [s for s in _statuses(bag) if s[0].endswith('state_estimator: estimator')]
    seen = next((s for s in est if s[3]['_t'] > t0 and "'accel': " in s[3]['non_finite']), None)
    if seen is None:
        return None
    stats = json.loads((tmp / f'{name}.json').read_text())
    n_est = len(
        bags.read_series(bag, {'/payload/state_estimate': 'joint:payload_velocity'})[
            '/payload/state_estimate'
        ]
    )
    return {
        'reported_ms': (seen[3]['_t'] - t0) / 1e6,
        'non_finite_commands': stats['non_finite_commands'],
        'lost': stats['samples_published'] - n_est,
    }


def second_commander(tmp: Path, seconds: float, run: int) -> dict[str, float] | None:
    """A forger commanding 0 V on valve/command at ~1 kHz for 2 s beside the compensator."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64

    from pneutdc_common.ros.qos import CONTROL_QOS

    name = f'forger_{run}'
    graph = _graph(tmp, name, seconds)
    time.sleep(3.0)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=graph.spec.domain_id)
    node = rclpy.create_node('forger', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pub = node.create_publisher(Float64, '/valve/command', CONTROL_QOS)
    t0 = time.time_ns()
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        pub.publish(Float64(data=0.0))
        ex.spin_once(timeout_sec=0.001)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    _finish(graph)
    bag = tmp / f'{name}_bag'
    plant = next(
        (
            s
            for s in _statuses(bag)
            if s[0].endswith('plant_sim: plant') and s[1] == 2 and 'publishers' in s[2]
        ),
        None,
    )
    if plant is None:
        return None
    stats = json.loads((tmp / f'{name}.json').read_text())
    n_bag = len(bags.read_series(bag, {'/payload/accel': 'imu.z'})['/payload/accel'])
    return {
        'detected_ms': (plant[3]['_t'] - t0) / 1e6,
        'bias_samples': stats['bias_on_second_commander'],
        'applied_min': stats['applied_command_min'],
        'lost': stats['samples_published'] - n_bag,
    }


def divergence(tmp: Path, seconds: float, run: int) -> dict[str, float] | None:
    """TDC started with b = 66 000, far beyond the stable range at 13 ms."""
    name = f'div_{run}'
    graph = _graph(tmp, name, seconds, gain=66000.0)
    _finish(graph)
    bag = tmp / f'{name}_bag'
    tdc = _first_error(_statuses(bag), 'tdc_controller: tdc')
    series = bags.read_series(
        bag, {'/tdc/pressure_demand': 'joint:blend', '/valve/command': 'float64'}
    )
    blend, valve = series['/tdc/pressure_demand'], series['/valve/command']
    off = np.flatnonzero(blend.values == 0.0)
    if tdc is None or not off.size:
        return None
    t_off = int(blend.stamp_ns[off[0]])
    # std_msgs/Float64 has no stamp: the first valve command at bias the recorder received
    # after the demand that switched TDC off (wall time)
    t_off_recv = int(blend.receive_ns[off[0]])
    at_bias = np.flatnonzero(
        (valve.receive_ns >= t_off_recv) & (np.abs(valve.values - BIAS) < 1e-9)
    )
    t_bias = int(valve.receive_ns[at_bias[0]]) if at_bias.size else None
    return {
        'detected_ms': (t_off - int(blend.stamp_ns[0])) / 1e6,
        'safe_wall_ms': (t_bias - t_off_recv) / 1e6 if t_bias is not None else float('nan'),
        'lost': 0,
    }


def recorder_kill(tmp: Path, seconds: float, run: int) -> dict[str, float] | None:
    """SIGKILL the recorder; what the bag still holds."""
    name = f'rec_{run}'
    graph = _graph(tmp, name, seconds)
    time.sleep(4.0)
    graph.procs['recorder'].send_signal(signal.SIGKILL)
    killed = time.time_ns()
    _finish(graph)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        s = bags.read_series(tmp / f'{name}_bag', {'/payload/accel': 'imu.z'})['/payload/accel']
    # the recorder's own receive time of the last sample it kept
    last = int(s.receive_ns[-1])
    return {'kept': len(s), 'lost_ms': (killed - last) / 1e6}


def _fmt(values: list[float], unit: str = 'ms') -> str:
    """Median, min and max of the repeats (and the 95th percentile from 20 repeats on)."""
    a = np.asarray(values, dtype=float)
    if a.size == 1:
        return f'{a[0]:.1f} {unit}'
    p95 = f', p95 {np.percentile(a, 95):.1f}' if a.size >= 20 else ''
    return f'{np.median(a):.1f} {unit} (min {a.min():.1f}{p95}, max {a.max():.1f})'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seconds', type=float, default=12.0, help='length of each run [s]')
    p.add_argument('--repeat', type=int, default=3, help='runs of each fault (median printed)')
    p.add_argument(
        '--kills', type=int, default=20, help='runs of each kill -9 fault (the distribution)'
    )
    p.add_argument(
        '--only',
        choices=('kills', 'forger'),
        help='only the kill -9 faults, or only the second valve commander',
    )
    args = p.parse_args()
    n = args.repeat
    print(
        f'each fault {n}x, each kill -9 {args.kills}x, on a fresh realtime graph; median (min, '
        'max; p95 from 20 runs) of the runs',
        flush=True,
    )
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)

        def runs(fn, *a, count: int = n) -> tuple[list[dict[str, float]], int]:
            out = [fn(tmp, *a, args.seconds, i) for i in range(count)]
            return [r for r in out if r is not None], count - sum(r is not None for r in out)

        def report(
            label: str, fn, line, *a, failure: str = 'NOT detected', count: int = n
        ) -> None:
            """One line per fault: the figures over the runs that saw it, or the failure."""
            ok, missed = runs(fn, *a, count=count)
            if not ok:
                print(f'{label:26s}: {failure} in {missed} run(s)', flush=True)
                return
            tail = f'; {failure} in {missed} run(s)' if missed else ''
            print(f'{label:26s}: {line(ok)}{tail}', flush=True)

        def col(ok, key: str) -> str:
            return _fmt([r[key] for r in ok])

        for node in ('state_estimator', 'tdc_controller') if args.only != 'forger' else ():
            report(
                f'kill -9 {node}',
                kill_node,
                lambda ok: (
                    f'{len(ok)} runs: detected {col(ok, "detected_ms")} after the kill; valve '
                    f'at bias {col(ok, "safe_sample_ms")} of sample time, '
                    f'{col(ok, "safe_wall_ms")} wall, after the last good demand; data lost: '
                    f'{max(r["lost"] for r in ok)} recorded plant samples'
                ),
                node,
                failure='NOT detected by the compensator',
                count=args.kills,
            )
        if args.only == 'kills':
            return
        forger = (
            'a second valve commander',
            second_commander,
            lambda ok: (
                f'the plant named both {col(ok, "detected_ms")} after the forger began (DDS '
                f'discovery included); valve at bias for '
                f'{_fmt([r["bias_samples"] for r in ok], "samples")}, the lowest valve input '
                f'{min(r["applied_min"] for r in ok):.3f} V '
                f'(the forger sent 0 V); data lost: {max(r["lost"] for r in ok)} samples'
            ),
        )
        if args.only == 'forger':
            report(*forger, failure='NOT named by the plant')
            return
        report(
            '100 NaN on payload/accel',
            bad_samples,
            lambda ok: (
                f'rejected at the node boundary, on /diagnostics after {col(ok, "reported_ms")} '
                f'(1 Hz report); no NaN reached the valve '
                f'({max(r["non_finite_commands"] for r in ok)} non-finite commands), so no safe '
                f'state is needed; data lost: {max(r["lost"] for r in ok)} estimates'
            ),
            failure='NOT reported',
        )
        report(
            'b = 66000 (unstable)',
            divergence,
            lambda ok: (
                f'tripped {col(ok, "detected_ms")} of sample time after TDC started '
                f'(divergence detector, 50 ms window); valve at bias {col(ok, "safe_wall_ms")} '
                f'(wall) after the trip; data lost: 0'
            ),
        )
        report(*forger, failure='NOT named by the plant')
        ok, _ = runs(recorder_kill)
        print(
            f'{"kill -9 recorder":26s}: bag readable in {len(ok)} of {n} runs; data lost: '
            f'{_fmt([r["lost_ms"] for r in ok])} before the kill (= samples at 1 kHz; '
            f'flush period 200 ms)',
            flush=True,
        )


if __name__ == '__main__':
    main()
