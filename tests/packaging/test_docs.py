"""Every reference in the docs and the code points at something in the repository.

README.md and docs/*.md: links (a file, and the heading an ``#anchor`` names), paths in
backticks (``src/...``, ``tests/...``, ``benchmarks/...``, ``docs/...``, ``config/...``,
with ``::test_name`` the test in that file), test names in backticks, and ``see "Section"``
references. Python files under src/, tests/ and benchmarks/: the same paths in their text.
The project stands on its own: nothing refers to files outside the repository.
"""

from __future__ import annotations

import ast
from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
PY = sorted(
    p
    for top in ('src', 'tests', 'benchmarks')
    for p in (ROOT / top).rglob('*.py')
    if 'build' not in p.parts and 'install' not in p.parts and p != Path(__file__).resolve()
)
PATH_RE = re.compile(
    r'(?<![\w/.-])((?:src|tests|benchmarks|docs|config)/[\w./*<>{}-]*[\w*>}])(?:::(\w+))?(#[\w-]+)?'
)
LINK_RE = re.compile(r'\]\(([^)\s]+)\)')
TEST_NAME_RE = re.compile(r'`(test_\w+)`')
SEE_RE = re.compile(r'[Ss]ee "([^"]+)"')


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r'[`*_]', '', heading.strip().lower())
    text = re.sub(r'[^\w\s-]', '', text)
    return re.sub(r'\s', '-', text)


def headings(path: Path) -> set[str]:
    return {
        line.lstrip('#').strip()
        for line in path.read_text().splitlines()
        if re.match(r'#{1,6} ', line)
    }


def test_functions() -> set[str]:
    names = set()
    for path in (ROOT / 'tests').rglob('test_*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name.startswith('test_'):
                names.add(node.name)
    return names


def problems_of_path(text: str, where: str) -> list[str]:
    out = []
    for m in PATH_RE.finditer(text):
        rel, test, anchor = m.group(1), m.group(2), m.group(3)
        rel = rel.rstrip('.')
        path = ROOT / rel
        if any(ch in rel for ch in '*<{'):
            continue  # a pattern, not a path
        if not path.exists():
            out.append(f'{where}: {rel} does not exist')
            continue
        if test and path.suffix == '.py':
            defined = {
                n.name
                for n in ast.walk(ast.parse(path.read_text()))
                if isinstance(n, ast.FunctionDef)
            }
            if test not in defined:
                out.append(f'{where}: {rel} has no {test}')
        if anchor and path.suffix == '.md':
            if anchor[1:] not in {slug(h) for h in headings(path)}:
                out.append(f'{where}: {rel} has no section {anchor}')
    return out


def problems_of_doc(doc: Path, tests: set[str], all_headings: set[str]) -> list[str]:
    text = doc.read_text()
    where = str(doc.relative_to(ROOT)) if doc.is_relative_to(ROOT) else str(doc)
    out = problems_of_path(text, where)
    for m in LINK_RE.finditer(text):
        target = m.group(1)
        if re.match(r'[a-z]+://', target):
            continue
        file, _, anchor = target.partition('#')
        path = (doc.parent / file).resolve() if file else doc
        if not path.exists():
            out.append(f'{where}: link to {target}: no such file')
        elif anchor and anchor not in {slug(h) for h in headings(path)}:
            out.append(f'{where}: link to {target}: no such section')
    for m in TEST_NAME_RE.finditer(text):
        if m.group(1) not in tests:
            out.append(f'{where}: no test named {m.group(1)}')
    for m in SEE_RE.finditer(text):
        if m.group(1) not in all_headings:
            out.append(f'{where}: see "{m.group(1)}": no such section')
    return out


def test_every_reference_in_the_docs_exists():
    tests = test_functions()
    all_headings = set().union(*(headings(d) for d in DOCS))
    found = [p for doc in DOCS for p in problems_of_doc(doc, tests, all_headings)]
    assert not found, '\n'.join(found)


@pytest.mark.parametrize('path', PY, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_path_named_in_the_code_exists(path):
    found = problems_of_path(path.read_text(), str(path.relative_to(ROOT)))
    assert not found, '\n'.join(found)


def test_nothing_refers_outside_the_repository():
    pattern = re.compile(r'\.\./shared|\bSPEC(\.md)?\b|seed/shin')
    hits = [
        str(p.relative_to(ROOT))
        for p in [*DOCS, *PY]
        if p != Path(__file__) and pattern.search(p.read_text())
    ]
    assert not hits, hits


def test_the_checker_finds_broken_references(tmp_path):
    doc = ROOT / 'docs' / 'design.md'
    text = (
        'See `tests/graph/test_graph.py::test_that_does_not_exist`, `benchmarks/bench_gone.py`,'
        ' [x](design.md#no-such-heading), `test_nobody_wrote_this`, see "Nowhere".\n'
    )
    probe = tmp_path / 'probe.md'
    probe.write_text(text)
    found = problems_of_path(text, 'probe')
    assert any('test_that_does_not_exist' in f for f in found)
    assert any('bench_gone.py' in f for f in found)
    found = problems_of_doc(probe.resolve(), set(), headings(doc))
    assert len(found) >= 4, found
