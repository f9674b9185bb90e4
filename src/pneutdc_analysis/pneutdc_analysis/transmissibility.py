"""Transmissibility from rosbag2 bags: ``transmissibility`` node, ``pneutdc-transmissibility``.

Reads any rosbag2 bag (pneutdc's own recorder or ``ros2 bag record``), pairs base and
payload acceleration samples by header stamp (receive time when every stamp is zero), and
writes the same ``summary.json`` and plots as the offline simulator (:mod:`report`). A
passive and an active bag give the improvement ratios of the paper's Section 3.3.

Errors name the file and the problem: a missing topic lists the topics present, a wrong type
names both types, a corrupt chunk in a closed bag is named with its byte offset, a record too
short for the resolution says how long it must be, gaps and duplicates are counted and
reported (``data_quality``); the command line prints them in one line and exits with status 2,
never with a traceback.

A bag whose writer died (no MCAP footer, no ``metadata.yaml``, an sqlite3 hot journal) is read
up to its last intact record. The analysis then goes on, the command line says so in one
``warning:`` line on stderr (which bag, how many messages were read, what tail was dropped),
and ``summary.json`` carries ``data_quality.<side>.recovered: true`` and the reader's note in
``data_quality.<side>.recovery``. Only if the intact part is too short does it fail.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
import sys
from typing import Any
import warnings

import numpy as np

from pneutdc_analysis import bags
from pneutdc_analysis.alignment import align
from pneutdc_analysis.report import (
    Record,
    analyse_transmissibility,
    write_json,
    write_transmissibility_plots,
)
from pneutdc_common import topics
from pneutdc_common.errors import PneutdcError, RecordError
from pneutdc_common.paramspec import ParamSpec

__all__ = [
    'BagRecord',
    'TRANSMISSIBILITY_PARAMETERS',
    'analyse_bags',
    'cli',
    'load_record',
    'main',
]

S = ParamSpec
#: Parameters of the ``transmissibility`` node (the CLI has the same options).
TRANSMISSIBILITY_PARAMETERS: tuple[ParamSpec, ...] = (
    S('passive_bag', '', 'bag recorded with TDC off', read_only=True),
    S('active_bag', '', 'bag recorded with TDC on', read_only=True),
    S(
        'out_dir',
        '',
        "where summary.json and plots go ('' = runs/analysis-<time>)",
        read_only=True,
    ),
    S('base_topic', topics.BASE_ACCEL, 'base acceleration (sensor_msgs/Imu)', read_only=True),
    S(
        'payload_topic',
        topics.PAYLOAD_ACCEL,
        'payload acceleration (sensor_msgs/Imu)',
        read_only=True,
    ),
    S('resolution', 0.2, 'frequency resolution of H1', 'Hz', 1e-3, 100.0, read_only=True),
    S(
        'skip',
        0.0,
        'seconds at the start of each record to leave out (start-up)',
        's',
        0.0,
        1e5,
        read_only=True,
    ),
)


@dataclass(frozen=True)
class BagRecord:
    """Aligned base and payload acceleration read from one bag."""

    path: Path
    record: Record
    quality: dict[str, Any]


def _full(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def load_record(
    path: str | Path,
    base_topic: str = topics.BASE_ACCEL,
    payload_topic: str = topics.PAYLOAD_ACCEL,
    skip: float = 0.0,
) -> BagRecord:
    """Read and align base/payload acceleration (Imu ``linear_acceleration.z``) from a bag.

    Raises
    ------
    RecordError
        For a missing or unreadable bag, missing topic, wrong type, or a record with fewer
        than 2 aligned samples.
    """
    path = Path(path)
    base_name, payload_name = _full(base_topic), _full(payload_topic)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        series = bags.read_series(path, {base_name: 'imu.z', payload_name: 'imu.z'})
    notes = []
    for w in caught:  # the recovery is reported in the quality (and by the CLI), once
        if issubclass(w.category, bags.BagRecoveredWarning):
            text = ' '.join(str(w.message).split())
            notes.append(text.removeprefix(f'bag {path} was recovered: '))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    base, payload = series[base_name], series[payload_name]
    dt = np.diff(base.times_ns())
    dt = dt[dt > 0]
    if dt.size == 0:
        raise RecordError(f'bag {path}: {base_name} has no increasing sample times')
    period = float(np.median(dt)) / 1e9  # whole nanoseconds: 1 ms exactly at 1 kHz
    try:
        aligned = align(base, payload, period)
    except RecordError as exc:
        raise RecordError(f'bag {path}: {exc}') from None
    keep = aligned.time >= aligned.time[0] + skip
    if keep.sum() < 2:
        raise RecordError(f'bag {path}: nothing left after skipping the first {skip} s')
    fs = 1.0 / period
    quality = {
        'bag': str(path),
        'time_source': aligned.time_source,
        'sample_rate': fs,
        'samples': int(keep.sum()),
        'duration': float(keep.sum() / fs),
        'skipped_s': skip,
        'recovered': bool(base.recovered or payload.recovered),
        'undecodable': base.undecodable + payload.undecodable,
        'recovery': '; '.join(notes),
        'messages': {base_name: len(base), payload_name: len(payload)},
        'base': _quality(aligned.base_quality),
        'payload': _quality(aligned.payload_quality),
    }
    rec = Record(aligned.base[keep], aligned.payload[keep], fs)
    return BagRecord(path, rec, quality)


def _quality(q: Any) -> dict[str, int]:
    return {
        'samples': q.samples,
        'duplicates': q.duplicates,
        'backwards': q.backwards,
        'gaps': q.gaps,
        'missing': q.missing,
        'unmatched': q.unmatched,
    }


def analyse_bags(
    passive: str | Path | None,
    active: str | Path | None,
    out_dir: str | Path,
    *,
    base_topic: str = topics.BASE_ACCEL,
    payload_topic: str = topics.PAYLOAD_ACCEL,
    resolution: float = 0.2,
    skip: float = 0.0,
    plots: bool = True,
) -> dict[str, Any]:
    """Transmissibility summary (same keys as the simulator's) from a passive and/or active bag.

    Writes ``summary.json`` and the plots into ``out_dir`` and returns the summary.
    """
    if passive is None and active is None:
        raise RecordError('give a passive bag, an active bag, or both')
    records = {}
    for name, path in (('passive', passive), ('active', active)):
        if path is not None:
            records[name] = load_record(path, base_topic, payload_topic, skip)
            _check_length(name, records[name], resolution)
    try:
        analysis = analyse_transmissibility(
            records['passive'].record if 'passive' in records else None,
            records['active'].record if 'active' in records else None,
            resolution=resolution,
        )
    except RecordError as exc:
        which = ', '.join(f'{name} bag {r.path}' for name, r in records.items())
        raise RecordError(f'{which}: {exc}') from None
    summary = {
        'source': 'rosbag2',
        'bags': {name: str(r.path) for name, r in records.items()},
        'topics': {'base': _full(base_topic), 'payload': _full(payload_topic)},
        'data_quality': {name: r.quality for name, r in records.items()},
        **analysis.summary,
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / 'summary.json', summary)
    if plots:
        write_transmissibility_plots(analysis, out, title='from rosbag2 bags')
    return summary


def _check_length(side: str, rec: BagRecord, resolution: float) -> None:
    """Raise RecordError naming the bag if its record is shorter than one segment."""
    fs = rec.record.sample_rate
    if not (np.isfinite(resolution) and resolution > 0):
        return  # the spectral estimate names the bad resolution
    nperseg = max(1, round(fs / resolution))
    n = int(np.size(rec.record.base_accel))
    if n >= nperseg:
        return
    skipped = rec.quality['skipped_s']
    after = f' after skipping the first {skipped:g} s' if skipped else ''
    msg = (
        f'{side} bag {rec.path}: record of {n} aligned samples ({n / fs:.4g} s at {fs:g} Hz)'
        f'{after} is too short for {resolution:g} Hz resolution: one segment needs {nperseg} '
        f'samples ({nperseg / fs:.4g} s)'
    )
    if rec.quality['recovered']:
        msg += (
            '; the bag was recovered (its writer did not close it) and only its intact part '
            f'is left: {rec.quality["recovery"]}'
        )
    raise RecordError(msg)


def recovery_lines(summary: dict[str, Any]) -> list[str]:
    """One line per recovered bag of a summary: which bag, messages read, what was dropped.

    Parameters
    ----------
    summary : dict
        The result of :func:`analyse_bags`.

    Returns
    -------
    list of str
        Empty when no bag needed recovery.
    """
    lines = []
    for side, q in summary.get('data_quality', {}).items():
        if not q.get('recovered'):
            continue
        counts = ' and '.join(f'{n} {topic}' for topic, n in q.get('messages', {}).items())
        lines.append(
            f'{side} bag {q["bag"]} was recovered (its writer did not close it): read {counts} '
            f'messages, analysed {q["duration"]:.3g} s; {q.get("recovery", "")}'
        )
    return lines


def band_lines(summary: dict[str, Any]) -> list[str]:
    """Human-readable band table of a summary, beside the paper's experiment."""
    lines = [f'{"":10s} {"rms 1.6-10 Hz":>14s} {"rms 1.6-100 Hz":>15s} {"paper (Fig. 14)":>16s}']
    paper = {'passive': ('1.95', '0.58'), 'active': ('0.21', '0.07')}
    for side in ('passive', 'active'):
        if side in summary:
            s = summary[side]
            p10, p100 = paper[side]
            lines.append(
                f'{side:10s} {s["rms_1.6-10Hz"]:14.3f} {s["rms_1.6-100Hz"]:15.4f} '
                f'{p10 + " / " + p100:>16s}'
            )
    if 'improvement' in summary:
        imp = summary['improvement']
        lines.append(
            f'{"ratio":10s} {imp["rms_1.6-10Hz"]:13.1f}x {imp["rms_1.6-100Hz"]:14.1f}x '
            f'{"9.3x / 8.3x":>16s}'
        )
    return lines


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='pneutdc-transmissibility',
        description='Transmissibility, coherence and 1/3-octave analysis of rosbag2 bags.',
    )
    p.add_argument('--passive', type=Path, help='bag recorded with TDC off')
    p.add_argument('--active', type=Path, help='bag recorded with TDC on')
    p.add_argument('--out', type=Path, help='output directory (default runs/analysis-<time>)')
    p.add_argument('--base-topic', default=topics.BASE_ACCEL)
    p.add_argument('--payload-topic', default=topics.PAYLOAD_ACCEL)
    p.add_argument('--resolution', type=float, default=0.2, help='[Hz]')
    p.add_argument('--skip', type=float, default=0.0, help='leave out the first seconds [s]')
    p.add_argument('--no-plots', action='store_true')
    p.add_argument('--list', type=Path, metavar='BAG', help='list the topics of a bag and exit')
    return p


def _one_line_warnings(prog: str) -> None:
    """Show warnings as one ``prog: warning: ...`` line each on stderr (no source line)."""

    def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
        print(f'{prog}: warning: {" ".join(str(message).split())}', file=sys.stderr, flush=True)

    warnings.showwarning = show


def cli(argv: Sequence[str] | None = None) -> int:
    """``pneutdc-transmissibility``: analyse bags from the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (``sys.argv[1:]`` by default).

    Returns
    -------
    int
        0 on success; 2 for any error, printed as one line on stderr naming the bag and
        the problem. A recovered bag is analysed and reported by one ``warning:`` line.
    """
    prog = 'pneutdc-transmissibility'
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        _one_line_warnings(prog)
        return _cli(args, prog)


def _cli(args: argparse.Namespace, prog: str) -> int:
    try:
        if args.list:
            for t in bags.list_topics(args.list):
                print(f'{t.name:32s} {t.msgtype:36s} {t.count:9d}')
            return 0
        out = args.out or Path('runs') / f'analysis-{datetime.now():%Y%m%d-%H%M%S}'
        summary = analyse_bags(
            args.passive,
            args.active,
            out,
            base_topic=args.base_topic,
            payload_topic=args.payload_topic,
            resolution=args.resolution,
            skip=args.skip,
            plots=not args.no_plots,
        )
        for line in recovery_lines(summary):
            print(f'{prog}: warning: {line}', file=sys.stderr, flush=True)
        print('\n'.join(band_lines(summary)))
        print(f'wrote {out}')
        return 0
    except (PneutdcError, ValueError, OSError) as exc:
        print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
        return 2


def main(args: list[str] | None = None) -> int:
    """Console script ``transmissibility``: the analysis as a ROS 2 node.

    Declares :data:`TRANSMISSIBILITY_PARAMETERS`, analyses the bags once, logs the band table,
    publishes the figures on /diagnostics, and exits.
    """
    from pneutdc_common.ros.diagnostics import Diagnostics
    from pneutdc_common.ros.parameters import declare
    from pneutdc_common.ros.spin import NodeShell, run

    class TransmissibilityNode(NodeShell):
        def __init__(self) -> None:
            super().__init__('transmissibility')
            v = declare(self, TRANSMISSIBILITY_PARAMETERS)
            out = v['out_dir'] or f'runs/analysis-{datetime.now():%Y%m%d-%H%M%S}'
            summary = analyse_bags(
                v['passive_bag'] or None,
                v['active_bag'] or None,
                out,
                base_topic=v['base_topic'],
                payload_topic=v['payload_topic'],
                resolution=v['resolution'],
                skip=v['skip'],
            )
            for line in recovery_lines(summary):
                self.get_logger().warning(line)
            for line in band_lines(summary):
                self.get_logger().info(line)
            values = {
                f'{side} {k}': summary[side][k]
                for side in ('passive', 'active')
                if side in summary
                for k in ('rms_1.6-10Hz', 'rms_1.6-100Hz')
            }
            Diagnostics(self).publish([(Diagnostics.OK, 'transmissibility', str(out), values)])
            self.get_logger().info(f'wrote {out}')
            self.done = True

    return run([TransmissibilityNode], args)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(cli())
