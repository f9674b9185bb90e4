"""Fault injection on the analysis input: ``pneutdc-transmissibility`` on damaged bags.

Each test damages a copy of one good bag (30 s of the offline simulator's base/payload
acceleration at 1 kHz, plus chamber pressure, written by BagWriter with the plant's own CDR
codecs) and runs the real command line (``python -m pneutdc_analysis.transmissibility``) in
a subprocess. A damaged input must give one line on stderr naming the file and the problem
and exit status 2, never a traceback; a bag whose writer died is recovered, analysed, and
reported as recovered (stderr line and ``summary.json``), unless too little is left.
No ROS is needed.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from pneutdc_analysis.bags import BagWriter, TopicSpec
from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_analysis.runs import simulate
from pneutdc_analysis.transmissibility import cli
from pneutdc_common.cdr import ImuCodec, PressureCodec

FIXTURE = Path(__file__).parent / 'fixtures' / 'bagel_fluidpressure_mcap'
DURATION = 30.0  # s at 1 kHz
T0 = 1_760_000_000_000_000_000
MS = 1_000_000
IMU = 'sensor_msgs/msg/Imu'
FP = 'sensor_msgs/msg/FluidPressure'


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory) -> Path:
    """A closed 30 s MCAP bag: /base/accel, /payload/accel (Imu), /chamber/pressure."""
    rec = simulate(graph_values(), 'all', DURATION, 0.0)
    base, payload = rec['base_accel'], rec['payload_accel']
    codecs = ImuCodec('base', 1e-8), ImuCodec('payload', 1e-8), PressureCodec('chamber', 1.0)
    bag = tmp_path_factory.mktemp('faults') / 'good'
    topics = [TopicSpec('/base/accel', IMU), TopicSpec('/payload/accel', IMU)]
    topics.append(TopicSpec('/chamber/pressure', FP))
    with BagWriter(bag, topics, min_free_bytes=0) as w:
        for k in range(base.size):
            t = T0 + k * MS
            w.write('/base/accel', t, codecs[0].encode(t, float(base[k])))
            w.write('/payload/accel', t, codecs[1].encode(t, float(payload[k])))
            w.write('/chamber/pressure', t, codecs[2].encode(t, 1.2e5))
    return bag


@pytest.fixture
def bag(good_bag, tmp_path) -> Path:
    """A fresh copy of the good bag to damage."""
    return Path(shutil.copytree(good_bag, tmp_path / 'bag'))


def run_cli(*args: object, process: bool = False) -> subprocess.CompletedProcess:
    """Run the command line: in a subprocess (``python -m``), or in this process (faster).

    In this process an uncaught exception would fail the test outright; a subprocess also
    proves the real exit status and what a user sees on the terminal.
    """
    argv = [str(a) for a in args]
    if process:
        return subprocess.run(
            [sys.executable, '-m', 'pneutdc_analysis.transmissibility', *argv],
            capture_output=True,
            text=True,
            timeout=120,
            env=dict(os.environ, MPLBACKEND='Agg'),
        )
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli(argv)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    """Assert exit status 2 with one line on stderr and no traceback; return the line."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert 'Traceback' not in proc.stderr + proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('pneutdc-transmissibility: error: ')
    return lines[0]


def mcap_file(bag: Path) -> Path:
    return bag / 'good.mcap'


def writer_died(bag: Path, keep: float) -> int:
    """Leave the bag as a killed writer would: the .mcap cut at ``keep`` of its size."""
    f = mcap_file(bag)
    size = int(f.stat().st_size * keep)
    os.truncate(f, size)
    return size


# ---------------------------------------------------------------------------------------------


def test_closed_bag_is_analysed_without_any_warning(bag, tmp_path):
    # the control case for the tests below: same bag, undamaged
    proc = run_cli('--active', bag, '--out', tmp_path / 'out', '--no-plots')
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ''
    q = json.loads((tmp_path / 'out' / 'summary.json').read_text())['data_quality']['active']
    assert q['recovered'] is False and q['recovery'] == ''
    assert q['samples'] == DURATION * 1000


@pytest.mark.parametrize('metadata', ['none', 'stale'])
def test_truncated_mcap_is_recovered_analysed_and_reported(bag, tmp_path, metadata):
    # 'none': the writer died (no metadata.yaml); 'stale': the .mcap of a closed bag was cut
    # later (metadata.yaml claims more messages than are left)
    if metadata == 'none':
        (bag / 'metadata.yaml').unlink()
    writer_died(bag, 0.5)
    out = tmp_path / 'out'
    proc = run_cli('--active', bag, '--out', out, '--no-plots', process=True)
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr
    summary = json.loads((out / 'summary.json').read_text())
    q = summary['data_quality']['active']
    assert q['recovered'] is True
    n = q['messages']['/base/accel']
    assert 0.4 * DURATION * 1000 < n < 0.55 * DURATION * 1000
    assert q['base']['gaps'] == 0 and q['payload']['gaps'] == 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr  # exactly one line says so
    line = lines[0]
    assert line.startswith('pneutdc-transmissibility: warning: active bag ')
    assert str(bag) in line and 'was recovered' in line
    assert f'read {n} /base/accel and {q["messages"]["/payload/accel"]} /payload/accel' in line
    assert 'dropped an incomplete tail of' in line
    assert 'active' in summary and summary['active']['averages'] >= 4
    assert 'active' in proc.stdout  # the band table


def test_truncated_mcap_too_short_fails_naming_file_and_length(bag, tmp_path):
    (bag / 'metadata.yaml').unlink()
    writer_died(bag, 0.12)  # ~3.5 s left: less than one 5 s segment at 0.2 Hz
    out = tmp_path / 'out'
    line = one_line_error(run_cli('--active', bag, '--out', out, '--no-plots', process=True))
    assert f'active bag {bag}:' in line
    assert 'is too short for 0.2 Hz resolution' in line
    assert 'one segment needs 5000 samples (5 s)' in line
    assert 'recovered' in line  # and why so little is there
    assert not (out / 'summary.json').exists()


def test_mcap_cut_inside_its_header_fails_naming_the_file(bag, tmp_path):
    (bag / 'metadata.yaml').unlink()
    os.truncate(mcap_file(bag), 12)  # the writer died right after it opened the file
    line = one_line_error(run_cli('--active', bag, '--out', tmp_path / 'o', '--no-plots'))
    assert str(mcap_file(bag)) in line and 'cut off at its start' in line


def test_corrupt_chunk_of_a_closed_bag_fails_naming_file_and_chunk(bag, tmp_path):
    f = mcap_file(bag)
    scan = bag_mcap.scan_mcap(f)
    assert scan.footer_ok and len(scan.chunks) > 4
    chunk = scan.chunks[len(scan.chunks) // 2]
    size = f.stat().st_size
    with f.open('r+b') as fh:  # flip 16 bytes of message data; headers and footer intact
        fh.seek(chunk.offset + chunk.length // 2)
        data = fh.read(16)
        fh.seek(chunk.offset + chunk.length // 2)
        fh.write(bytes(b ^ 0xFF for b in data))
    assert f.stat().st_size == size and bag_mcap.scan_mcap(f).footer_ok
    proc = run_cli('--active', bag, '--out', tmp_path / 'o', '--no-plots', process=True)
    line = one_line_error(proc)
    assert f'bag {bag}' in line and f.name in line
    assert 'is corrupt although its writer closed it' in line
    assert f'chunk at byte {chunk.offset}: chunk CRC-32 mismatch' in line


def test_wrong_message_type_fails_naming_both_types(bag, tmp_path):
    proc = run_cli(
        '--active', bag, '--payload-topic', '/chamber/pressure', '--out', tmp_path / 'o'
    )
    line = one_line_error(proc)
    assert f'bag {bag}' in line and '/chamber/pressure' in line
    assert FP in line and IMU in line


def test_missing_topic_fails_listing_the_topics_present(bag, tmp_path):
    line = one_line_error(
        run_cli('--active', bag, '--payload-topic', 'nope', '--out', tmp_path / 'o')
    )
    assert f'bag {bag}' in line and '/nope not found' in line
    for topic in ('/base/accel', '/payload/accel', '/chamber/pressure'):
        assert f'{topic} (' in line


def test_bag_directory_that_does_not_exist_fails(tmp_path):
    missing = tmp_path / 'no_such_bag'
    line = one_line_error(run_cli('--passive', missing, '--out', tmp_path / 'o'))
    assert f'bag {missing}: does not exist' in line


def test_ros2_bag_record_fixture_fails_listing_fluid_pressure(tmp_path):
    # a real `ros2 bag record` bag with only FluidPressure (stamps zero) and default topics
    line = one_line_error(run_cli('--active', FIXTURE, '--out', tmp_path / 'o', '--no-plots'))
    assert f'bag {FIXTURE}' in line
    assert '/base/accel, /payload/accel not found' in line
    assert f'/fluid_pressure ({FP}, 7 msgs)' in line


def test_unwritable_output_directory_fails_in_one_line(bag, tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    line = one_line_error(run_cli('--active', bag, '--out', blocker / 'out', '--no-plots'))
    assert str(blocker / 'out') in line and 'Not a directory' in line
