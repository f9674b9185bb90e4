"""``pneutdc-commission``: the lockstep graph's excitation bag, the report, and bad input.

The first test runs the real graph (``plant_sim``, ``valve_excitation`` and ``recorder``,
each its own process, lockstep, in a domain of its own) for a short excitation record and
checks it, value for value, against :func:`pneutdc_analysis.rig.excitation_record`: the
offline records the identification tests and ``benchmarks/bench_identify.py`` use are what
the graph records. The end-to-end run at full length is measured in ``docs/commissioning.md``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneutdc_analysis import bags, rig
from pneutdc_analysis.graphvalues import graph_values
from pneutdc_bringup import commission
from pneutdc_common import topics


@pytest.fixture
def domain():
    from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

    d = pick_domain_id()
    try:
        yield d
    finally:
        release_domain_id(d)


def _plan(**kw):
    base = dict(passive=8.0, active=8.0, excitation=4.0, amplitudes=(0.0313,), check=4.0,
                skip=1.0, resolution=0.5, lead_in=1.0, tail=0.5, seed=3)  # fmt: skip
    return commission.Plan(**{**base, **kw})


def test_the_lockstep_graphs_excitation_bag_is_the_offline_record(tmp_path, domain):
    from pneutdc_analysis.graphvalues import default_config_path

    # a 5 s record (the shipped band starts at 0.05 Hz: 20 s at least)
    config = tmp_path / 'pneutdc.yaml'
    config.write_text(
        default_config_path().read_text()
        + "\n'/**/valve_excitation':\n  ros__parameters:\n    band_low: 0.25\n"
    )
    plan = _plan(excitation=5.0)
    job = commission.Commissioning(
        tmp_path / 'run', plan, rig.OFF_PAPER_RIG, domain, config=config, say=lambda line: None
    )
    result = job.excite()
    assert result.status == 'done'
    outcome = result.detail['records'][0]['excitation']
    assert outcome['state'] == 'done' and outcome['clamped'] == 0
    bag = result.bags[0]
    series = bags.read_series(
        bag,
        {
            f'/{topics.VALVE_COMMAND_STAMPED}': f'position[{topics.VALVE_NAMES[0]}]',
            f'/{topics.CHAMBER_PRESSURE}': 'fluid_pressure',
        },
    )
    cmd = series[f'/{topics.VALVE_COMMAND_STAMPED}']
    pressure = series[f'/{topics.CHAMBER_PRESSURE}']
    # the offline record of the same parameters
    values = graph_values(config, {'plant_sim': {**rig.OFF_PAPER_RIG, 'seed': plan.seed}})
    exc = dict(values['valve_excitation'], target='valve', amplitude=0.0313,
               duration=plan.excitation, lead_in=plan.lead_in, seed=plan.seed)  # fmt: skip
    duration = plan.lead_in + plan.excitation + plan.tail
    offline = rig.excitation_record(values['plant_sim'], exc, duration)
    # every recorded sample is the offline one of its stamp (lockstep stamps start at 0); a
    # recorder far behind on a loaded machine may miss the end (the launcher drains 1.5 s)
    period = round(1e9 / values['plant_sim']['sample_rate'])
    n = offline.command.size
    k = pressure.stamp_ns // period
    assert k[0] == 0 and np.all(np.diff(k) > 0) and k[-1] < n
    assert k.size >= 0.7 * n, f'{k.size} of {n} samples recorded'
    np.testing.assert_array_equal(pressure.values, offline.pressure[k])
    # each sample is answered by a command stamped with it; after the record the node sends
    # the idle command once more, unsolicited, as it exits (the valve at bias)
    j = cmd.stamp_ns // period
    back = np.flatnonzero(np.diff(j) <= 0)  # the unsolicited idle commands come after
    answered = j[: back[0] + 1] if back.size else j
    assert answered.size >= 0.7 * n
    np.testing.assert_array_equal(cmd.values[: answered.size], offline.command[answered])
    extra = cmd.values[answered.size :]
    assert extra.size <= 2 and (extra == values['valve_excitation']['bias_voltage']).all()
    excited = np.flatnonzero(offline.command != offline.command[0])
    assert excited.size > 0.9 * plan.excitation * values['plant_sim']['sample_rate']


def _offline_bags(root, seconds=12.0):
    """Passive, commissioned and default active bags of the off-paper rig (offline loop)."""
    values = graph_values(overrides={'plant_sim': rig.OFF_PAPER_RIG})
    truth = rig.rig_truth(values['plant_sim'])
    tuned = {n: dict(v) for n, v in values.items()}
    tuned['actuator_compensator'].update(model_gain=truth['valve_gain'],
                                         model_pole=truth['valve_pole'])  # fmt: skip
    tuned['tdc_controller'].update(gain=truth['mass_per_area'], payload_mass=truth['payload_mass'])
    p0 = values['plant_sim']['static_pressure']
    (root / 'bags').mkdir(parents=True)
    for name, vals, scen in (('passive', values, 'passive'), ('active', tuned, 'all'),
                             ('defaults', values, 'all')):  # fmt: skip
        record = rig.loop_record(vals, scen, seconds)
        rig.write_record_bag(record, root / 'bags' / name, p0, kind='passive')


def test_compare_writes_the_report_with_before_and_after(tmp_path, domain):
    out = tmp_path / 'run'
    _offline_bags(out)
    job = commission.Commissioning(out, _plan(passive=12.0, active=12.0), rig.OFF_PAPER_RIG,
                                   domain, say=lambda line: None)  # fmt: skip
    report = job.run(['compare'])
    saved = json.loads((out / 'report.json').read_text())
    assert saved['before_after'] == json.loads(json.dumps(report['before_after']))
    for name in saved['files']:
        assert (out / name).is_file(), name
    assert 'before_after.png' in saved['files']
    after, default = saved['targets']['overlay'], saved['targets']['defaults']
    assert all(v['met'] for v in after.values()), after
    assert not default['rms_1.6-10Hz']['met'], default
    lines = commission.report_lines(saved)
    assert any(line.startswith('overlay') and 'met' in line and 'NOT' not in line
               for line in lines), lines  # fmt: skip


@pytest.mark.parametrize(
    ('args', 'words'),
    [
        (['warp'], "unknown step 'warp'"),
        (['identify'], 'no excitation bags: run `pneutdc-commission excite'),
        (['compare'], 'run `pneutdc-commission passive'),
        (['--rig', '--rig-params', 'x.yaml'], '--rig and --rig-params exclude each other'),
        (['--excitation', '-1'], '--excitation must be > 0 s, got -1'),
        (['--amplitudes', '3'], '--amplitudes must be valve voltages in (0, 2.5) V rms'),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, words):
    code = commission.main([*args, '--out', str(tmp_path / 'run'), '--no-progress', '--quick'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith('pneutdc-commission: error: ') and words in err[-1], err
    assert all(not line.startswith('pneutdc-commission: error') for line in err[:-1])
