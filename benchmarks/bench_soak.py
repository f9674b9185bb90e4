"""The controller chain behind a lab's own 1 kHz driver for an hour, and whether anything trips.

Issue 10 asks that a normal 1 kHz driver with its own free-running clock does not trip the
loop in an hour. This runs the three controller nodes from their console scripts with only
remaps and ``config/own_driver.example.yaml`` behind the stand-in driver of
``tests/graph/own_driver.py`` (its own physics, topics, frames, conventions and wall clock),
switches TDC on after 22 s, and reports every few minutes and at the end:

* the trips and faults of ``tdc_controller`` and ``actuator_compensator`` and every ERROR
  seen on ``/diagnostics``;
* ``tdc/active`` at the end, and the valve voltages the driver applied (from its own log);
* that the chain trips when the driver stops at the end (its silence is a fault);
* the isolation, rms |T| 1.6-10 Hz active against the driver's passive first 20 s, per
  window of the run.

``--ordinary`` runs the chain at normal priority with the staleness time of an ordinary PC
(``stale_time`` 0.2 s, as the own-driver commissioning test); the default is the recommended
SCHED_FIFO chain with the shipped limits.

    .venv/bin/python benchmarks/bench_soak.py [--minutes 60] [--ordinary] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / 'tests' / 'graph'), str(ROOT / 'tests')]

import test_own_driver as own  # noqa: E402  (the test's Lab: the same processes, as tested)

ERROR = 2


def trips(lab) -> dict[str, str]:
    """The TDC's and the compensator's trips and fault, as its last report says."""
    out = {}
    for node in ('tdc_controller', 'actuator_compensator'):
        _level, message, values = lab.message(node)
        out[node] = f'trips={values.get("trips", "-")} fault={values.get("fault", "-")}'
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=60.0)
    parser.add_argument('--ordinary', action='store_true', help='chain at normal priority')
    parser.add_argument('--out', type=Path, default=None, help='keep logs here')
    parser.add_argument('--report-every', type=float, default=300.0, help='[s]')
    args = parser.parse_args()
    if not args.minutes > 0:
        parser.error(f'--minutes {args.minutes}: must be > 0')
    out = args.out or Path(tempfile.mkdtemp(prefix='soak-'))
    out.mkdir(parents=True, exist_ok=True)
    node_args = None
    if args.ordinary:
        node_args = {'actuator_compensator': ['-p', f'stale_time:={own.ORDINARY_PC_STALE_TIME}']}
    seconds = 22.0 + args.minutes * 60.0
    t_start = time.monotonic()
    lab = own.Lab(out, node_args=node_args, watch_valve=False, realtime=not args.ordinary)
    seen = 0
    try:
        lab.start_driver(seconds)

        def active():
            return [lab.message(n)[2].get('lifecycle') for n in own.CHAIN] == ['active'] * 3

        lab.wait(active, 30.0, 'the chain activated itself behind the driver')
        lab.until(22.0)
        answer = lab.enable()
        print(f'TDC on at 22 s: {answer.success} {answer.message}', flush=True)
        next_report = time.monotonic() + args.report_every
        while lab.procs['driver'].poll() is None:
            lab.spin(1.0)
            for t, node, level, message, _ in lab.history[seen:]:
                if level >= ERROR:
                    print(f'ERROR at {(t - lab.driver_t0) / 1e9:.1f} s {node}: {message}')
            seen = len(lab.history)
            dead = [k for k, p in lab.procs.items() if k != 'driver' and p.poll() is not None]
            if dead:
                print(f'process(es) ended: {dead}', flush=True)
                break
            if time.monotonic() >= next_report:
                next_report += args.report_every
                minutes = (time.monotonic() - t_start) / 60
                print(f'[{minutes:5.1f} min] {trips(lab)}', flush=True)
        lab.spin(1.5)  # the chain's answer to the driver's silence at its end
    finally:
        lab.close()
    # the run is judged up to the driver's last sample; its silence afterwards must trip
    end = lab.driver_t0 + int(seconds * 1e9)
    during = [h for h in lab.history if h[0] <= end]
    errors = [((t - lab.driver_t0) / 1e9, n, m) for t, n, level, m, _ in during if level >= ERROR]
    after = [((t - lab.driver_t0) / 1e9, n, m) for t, n, lv, m, _ in lab.history[len(during):]
             if lv >= ERROR]  # fmt: skip
    final = {}
    for _t, node, _level, _message, values in during:
        if node.lstrip('/') in ('tdc_controller', 'actuator_compensator'):
            final[node.lstrip('/')] = f'trips={values.get("trips")} fault={values.get("fault")}'
    active_at_end = [a for t, a in lab.tdc_active if t <= end]
    tdc_active = active_at_end[-1] if active_at_end else None
    log = np.load(lab.log)
    floor, table, volts = log['floor'], log['table'], log['volts']
    passive = own.band_rms(floor[4000:21000], table[4000:21000])
    print(
        f'\nsoak of {args.minutes:g} min behind the driver ({len(floor)} samples), chain '
        f'{"at normal priority, stale_time 0.2 s" if args.ordinary else "SCHED_FIFO"}'
    )
    print(f'last reports before the end: {final}; tdc/active then: {tdc_active}')
    print(f'ERRORs on /diagnostics during the run: {len(errors)}')
    for t, node, message in errors[:10]:
        print(f'   {t:8.1f} s {node}: {message}')
    print(f'after the driver stopped at {seconds:.1f} s (its silence): {len(after)} ERRORs')
    for t, node, message in after[:6]:
        print(f'   {t:8.1f} s {node}: {message}')
    print(
        f'valve applied: min {volts.min():.4f} V, max {volts.max():.4f} V, '
        f'finite {bool(np.all(np.isfinite(volts)))}, '
        f'at bias {np.mean(volts[30000:] == own.BIAS):.2%} of the active samples'
    )
    window = 600_000 if len(floor) > 1_230_000 else 60_000
    print(
        f'isolation, rms |T| 1.6-10 Hz, passive (0-20 s) {passive:.3f}; active per '
        f'{window // 60_000} min window:'
    )
    for start in range(28_000, len(floor), window):
        seg = slice(start, min(start + window, len(floor)))
        if seg.stop - seg.start < 10_000:  # too short for the 0.5 Hz resolution's averages
            continue
        active_rms = own.band_rms(floor[seg], table[seg])
        print(
            f'   {start / 60000:6.1f}-{seg.stop / 60000:6.1f} min: {active_rms:.4f} '
            f'({passive / active_rms:.1f}x)'
        )
    print(f'logs in {out}')
    ok = not errors and tdc_active is True and all('trips=0 ' in v for v in final.values())
    ok = ok and len(final) == 2 and any('no sample' in m for _, _, m in after)
    print(
        'no trip during the run, and its end (the driver silent) tripped the chain'
        if ok
        else 'TRIPPED or ERROR during the run, or its end went unnoticed: see above'
    )
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
