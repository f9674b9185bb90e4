"""tools/mutation.py: its named mutants still apply to the source they mutate."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_every_named_mutant_finds_its_line_once():
    # Catches a named mutant left behind by an edit of its line: `make mutation` would stop
    # with "not found once" after its whole run (as it did once, unseen by the suite).
    spec = importlib.util.spec_from_file_location('mutation_tool', ROOT / 'tools' / 'mutation.py')
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    assert len(tool.NAMED) == 5
    for title, module, old, new, tests in tool.NAMED:
        source = (ROOT / 'src' / module.split('/')[0] / module).read_text()
        assert source.count(old) == 1, title
        assert old != new and all((ROOT / t).is_dir() for t in tests), title
