"""tools/mutation.py: its named mutants still apply to the source they mutate; the tiers' merge."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def load_tool():
    spec = importlib.util.spec_from_file_location('mutation_tool', ROOT / 'tools' / 'mutation.py')
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def test_every_named_mutant_finds_its_line_once():
    # Catches a named mutant left behind by an edit of its line: `make mutation` would stop
    # with "not found once" after its whole run (as it did once, unseen by the suite).
    tool = load_tool()
    assert len(tool.NAMED) == 5
    for title, module, old, new, tests in tool.NAMED:
        source = (ROOT / 'src' / module.split('/')[0] / module).read_text()
        assert source.count(old) == 1, title
        assert old != new and all((ROOT / t).is_dir() for t in tests), title


def meta(codes: dict, hashes: dict) -> dict:
    return {'exit_code_by_key': codes, 'hash_by_function_name': hashes}


def test_the_first_tier_gives_the_second_only_its_kills_and_only_for_the_same_source(tmp_path):
    # Catches a merge that carries a first-tier survivor (its package's tests let it through,
    # the other fast tests may not) or a verdict on another version of the source into the
    # results `make mutation` reports, or that overwrites a verdict the second tier made.
    tool = load_tool()
    hashes = {'x_f': 'aa', 'x_g': 'bb'}
    first = tmp_path / 'first.meta'
    first.write_text(json.dumps(meta({'m.x_f__mutmut_1': 1, 'm.x_f__mutmut_2': 0,
                                      'm.x_g__mutmut_1': 36, 'm.x_g__mutmut_2': None,
                                      'm.x_g__mutmut_3': 1}, hashes)))  # fmt: skip
    fresh = tmp_path / 'fresh' / 'm.meta'  # no second-tier results yet
    tool._take_kills(first, fresh)
    assert json.loads(fresh.read_text())['exit_code_by_key'] == {
        'm.x_f__mutmut_1': 1, 'm.x_f__mutmut_2': None, 'm.x_g__mutmut_1': 36,
        'm.x_g__mutmut_2': None, 'm.x_g__mutmut_3': 1,
    }  # fmt: skip
    second = tmp_path / 'second.meta'
    second.write_text(json.dumps(meta({'m.x_f__mutmut_1': None, 'm.x_f__mutmut_2': None,
                                       'm.x_g__mutmut_1': None, 'm.x_g__mutmut_2': None,
                                       'm.x_g__mutmut_3': 0}, hashes)))  # fmt: skip
    tool._take_kills(first, second)
    assert json.loads(second.read_text())['exit_code_by_key'] == {
        'm.x_f__mutmut_1': 1, 'm.x_f__mutmut_2': None, 'm.x_g__mutmut_1': 36,
        'm.x_g__mutmut_2': None, 'm.x_g__mutmut_3': 0,
    }  # fmt: skip
    other = tmp_path / 'other.meta'  # the second tier saw another version of the source
    other.write_text(json.dumps(meta(dict.fromkeys(['m.x_f__mutmut_1']), {'x_f': 'cc'})))
    tool._take_kills(first, other)
    assert json.loads(other.read_text())['exit_code_by_key'] == {'m.x_f__mutmut_1': None}
