"""The layout of the repository: one-way package dependencies, no private reads, tests mirror.

The dependency graph is

    pneutdc_common <- pneutdc_plant, pneutdc_controller, pneutdc_actuator
                   <- pneutdc_analysis <- pneutdc_bringup

(plant, controller and actuator depend on the foundation only, not on each other). It is
checked three ways: the ``exec_depend`` of every package.xml, the imports every module
actually makes, and a real import of every module with the packages it must not need made
unimportable.
"""

from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / 'src'
TESTS = ROOT / 'tests'
#: Each package and the pneutdc packages it may depend on (directly).
ALLOWED: dict[str, set[str]] = {
    'pneutdc_common': set(),
    'pneutdc_plant': {'pneutdc_common'},
    'pneutdc_controller': {'pneutdc_common'},
    'pneutdc_actuator': {'pneutdc_common'},
    'pneutdc_analysis': {
        'pneutdc_common',
        'pneutdc_plant',
        'pneutdc_controller',
        'pneutdc_actuator',
    },
    'pneutdc_bringup': {
        'pneutdc_common',
        'pneutdc_plant',
        'pneutdc_controller',
        'pneutdc_actuator',
        'pneutdc_analysis',
    },
}
PACKAGES = tuple(ALLOWED)
#: Third-party packages only some packages may import (the rest must run without them).
HEAVY = ('matplotlib', 'tqdm', 'rosbags', 'ruamel')
HEAVY_ALLOWED = {'pneutdc_analysis': set(HEAVY), 'pneutdc_bringup': set(HEAVY)}


def closure(pkg: str) -> set[str]:
    """``pkg`` and everything it depends on, transitively."""
    out, todo = {pkg}, [pkg]
    while todo:
        for dep in ALLOWED[todo.pop()]:
            if dep not in out:
                out.add(dep)
                todo.append(dep)
    return out


def modules(pkg: str) -> list[Path]:
    return sorted((SRC / pkg / pkg).rglob('*.py'))


def imported(path: Path) -> set[str]:
    """Top-level names a file imports absolutely (at module level or inside functions)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def test_the_dependency_graph_points_one_way():
    for pkg in PACKAGES:
        for dep in ALLOWED[pkg]:
            assert pkg not in closure(dep), f'{pkg} <-> {dep}: a cycle'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_declares_exactly_the_allowed_pneutdc_dependencies(pkg):
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    depends = {e.text for e in root.findall('exec_depend') if e.text.startswith('pneutdc_')}
    used = set()
    for path in modules(pkg):
        used |= {n for n in imported(path) if n.startswith('pneutdc_') and n != pkg}
    assert used <= ALLOWED[pkg], f'{pkg} imports {sorted(used - ALLOWED[pkg])}: upward'
    assert depends <= ALLOWED[pkg], f'{pkg}/package.xml depends on {sorted(depends)}'
    assert used <= depends, f'{pkg} imports {sorted(used - depends)} without exec_depend'


def _import_probe(pkg: str) -> tuple[list[str], subprocess.Popen]:
    blocked = sorted((set(PACKAGES) - closure(pkg)) | (set(HEAVY) - HEAVY_ALLOWED.get(pkg, set())))
    names = [
        '.'.join(p.relative_to(SRC / pkg).with_suffix('').parts).removesuffix('.__init__')
        for p in modules(pkg)
    ]
    code = (
        'import importlib, sys\n'
        f'for name in {blocked!r}:\n'
        '    sys.modules[name] = None\n'
        f'for module in {names!r}:\n'
        '    importlib.import_module(module)\n'
    )
    proc = subprocess.Popen(
        [sys.executable, '-c', code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    return blocked, proc


def test_every_module_imports_with_only_its_dependencies_installed():
    """Import every module with the other pneutdc packages and heavy extras unimportable.

    One process per package, all at once.
    """
    probes = {pkg: _import_probe(pkg) for pkg in PACKAGES}
    failures = []
    for pkg, (blocked, proc) in probes.items():
        _, err = proc.communicate(timeout=120)
        if proc.returncode != 0:
            failures.append(f'{pkg} needs one of {blocked}:\n{err[-2000:]}')
    assert not failures, '\n'.join(failures)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_a_package_tests_import_only_the_package_and_its_dependencies(pkg):
    """So that ``colcon test --packages-select <pkg>`` runs them with only those built."""
    allowed = closure(pkg)
    for path in sorted((TESTS / pkg).rglob('*.py')):
        used = {n for n in imported(path) if n.startswith('pneutdc_')}
        assert used <= allowed, f'{path.relative_to(ROOT)} imports {sorted(used - allowed)}'


def _private_reads(path: Path) -> list[str]:
    """``obj._name`` reads where ``_name`` is not an attribute this module defines.

    An attribute a module assigns (``self._x = ...``, a class attribute, a module-level
    name) is its own; reading one of those on another object of the same module is fine
    (a class comparing two of its instances). Anything else read through a leading
    underscore belongs to another module.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    own: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            own.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.alias) and node.asname:
            own.add(node.asname)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Load):
            name = node.attr
            if name.startswith('_') and not name.startswith('__') and name not in own:
                found.append(f'{path.relative_to(ROOT)}:{node.lineno}: .{name}')
        elif isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if alias.name.startswith('_') and not alias.name.startswith('__'):
                    found.append(f'{path.relative_to(ROOT)}:{node.lineno}: import {alias.name}')
    return found


def test_no_module_reads_another_modules_private_attributes():
    found = [hit for pkg in PACKAGES for path in modules(pkg) for hit in _private_reads(path)]
    assert not found, 'private attributes of other modules read:\n' + '\n'.join(found)


def test_the_private_read_check_finds_one():
    """The check above would catch the linearisation of the last round (``act._internal``)."""
    probe = ROOT / 'build' / 'probe_private_read.py'
    probe.parent.mkdir(exist_ok=True)
    probe.write_text('def get(act):\n    return act._internal\n')
    try:
        assert _private_reads(probe) == ['build/probe_private_read.py:2: ._internal']
    finally:
        probe.unlink()
