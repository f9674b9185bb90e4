"""Parameter declarations, the YAML that mirrors them, and their validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneutdc_analysis.graphvalues import NODE_PARAMETERS, graph_values
from pneutdc_bringup.graphconfig import (
    TABLES_FILE,
    render_parameter_file,
    render_parameter_tables,
)
from pneutdc_common.errors import ConfigurationError, ParameterError
from pneutdc_common.paramspec import ParamSpec, load_parameter_file, spec_table
from pneutdc_common.shared import SHARED_PARAMETERS

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config' / 'pneutdc.yaml'


def test_shipped_yaml_is_exactly_the_declarations():
    # The YAML in config/ mirrors the ParamSpec declarations (regenerate if this fails).
    assert CONFIG.read_text() == render_parameter_file()


def test_the_parameter_tables_of_the_docs_are_the_declarations():
    # docs/parameters.md lists every parameter of every node (from the same declarations).
    assert render_parameter_tables() in (ROOT / TABLES_FILE).read_text()


def test_the_shipped_yaml_sets_only_what_differs_and_lists_every_declaration():
    # A value in the shipped file would beat a -p given before it: only differences belong.
    from pneutdc_bringup.graphconfig import SHIPPED

    loaded = load_parameter_file(CONFIG)
    assert loaded == {('**' if n == '**' else n): v for n, v in SHIPPED.items()}
    for node, values in loaded.items():
        specs = {s.name: s for s in (*SHARED_PARAMETERS, *NODE_PARAMETERS.get(node, ()))}
        assert all(values[k] != specs[k].default for k in values), node
    # the commented reference is the whole declaration, as valid YAML once uncommented
    import yaml

    reference = '\n'.join(
        line[2:]
        for line in CONFIG.read_text().splitlines()
        if line.startswith('# ')
        and (line.startswith("# '") or line.startswith('#   ') or line.startswith('#     '))
    )
    listed = yaml.safe_load(reference)
    assert set(listed) == {'/**', *(f'/**/{n}' for n in NODE_PARAMETERS)}
    assert listed['/**']['ros__parameters'] == {s.name: s.default for s in SHARED_PARAMETERS}
    for node, specs in NODE_PARAMETERS.items():
        params = listed[f'/**/{node}']['ros__parameters']
        assert params == {s.name: s.default for s in specs}, node
        for spec in specs:
            assert spec.description, f'{node}.{spec.name} has no description'


def test_unknown_key_in_yaml_is_an_error_with_a_suggestion(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('tdc_controller:\n  ros__parameters:\n    gian: 20000.0\n')
    with pytest.raises(ConfigurationError, match=r"unknown parameter 'gian' .*did you mean gain"):
        graph_values(bad)
    bad.write_text('tdc_controler:\n  ros__parameters:\n    gain: 20000.0\n')
    with pytest.raises(ConfigurationError, match="unknown node 'tdc_controler'"):
        graph_values(bad)
    bad.write_text('tdc_controller: [1, 2]\n')
    with pytest.raises(ConfigurationError, match='ros__parameters'):
        graph_values(bad)
    bad.write_text('tdc_controller: {ros__parameters: {gain: : :}}\n')
    with pytest.raises(ConfigurationError, match='not valid YAML'):
        graph_values(bad)


def test_out_of_range_and_wrong_type_values_are_refused():
    with pytest.raises(ParameterError, match="parameter 'lowpass_order' must be a whole number"):
        graph_values(overrides={'state_estimator': {'lowpass_order': 2.5}})
    with pytest.raises(ParameterError, match="'delayed_input' must be one of measured, commanded"):
        graph_values(overrides={'tdc_controller': {'delayed_input': 'x'}})
    with pytest.raises(ParameterError, match='must be >= 0'):
        graph_values(overrides={'actuator_compensator': {'proportional_gain': -1.0}})
    with pytest.raises(ParameterError, match='must be true or false'):
        graph_values(overrides={'actuator_compensator': {'feedback': 'yes'}})


def test_wildcard_section_applies_to_every_node(tmp_path):
    cfg = tmp_path / 'c.yaml'
    cfg.write_text("'/**':\n  ros__parameters:\n    sample_rate: 500.0\n")
    values = graph_values(cfg)
    assert {v['sample_rate'] for v in values.values()} == {500.0}


def test_integers_accepted_for_floats_and_spec_table():
    spec = ParamSpec('gain', 1.0, 'gain', 'V', 0.0, 10.0)
    assert spec.validate(3) == 3.0 and isinstance(spec.validate(3), float)
    assert '| `gain` | `1.0` | V | [0, 10] | gain |' in spec_table([spec])
