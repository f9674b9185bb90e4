"""``make mutation``: mutation testing of the core modules against the fast tests.

mutmut (pinned in requirements.txt) mutates every function of the core modules listed in
:data:`CORES`, one change at a time, and runs the fast tests (``-m "not ros and not slow"``)
that execute the mutated function. A mutant that no test notices *survives*.

mutmut names modules by their path under ``src/``; the packages here live one level deeper
(``src/pneutdc_common/pneutdc_common/``). So the run happens in ``build/mutation/``, a tree
whose ``src/<package>`` are links to the real packages and whose ``tests``, ``config`` and
``docs`` are links to the repository's: module names then match the imports.

After the run every survivor must be listed as equivalent in
``tests/mutation_equivalents.txt``, one line each::

    module.Class.function || original line || mutated line || why no test can tell them apart

(the lines are the changed source lines, stripped, several joined by ``" / "``). A survivor
that is not listed is printed with its diff; the command fails when there is one, or when
fewer than 90 % of the non-equivalent mutants were killed.

mutmut's mutation operators do not make the few mutants named in issue 15 (the damping
ratio dropped from the TDC law, a saturation watchdog that can never trip, a divergence
detector 100x too lax, H2 in place of H1); :data:`NAMED` applies each to the source in
turn, restores it, and lists the fast tests that failed.

The run has two tiers. The first (:func:`mirror_tier`) runs each package's core modules
against that package's own fast tests, in ``build/mutation-mirror/<package>``: what they kill
is killed. The second runs every mutant left against every fast test that executes it. Both
give the same verdicts as one run of the second alone; the first takes minutes, and the
second then has only the few percent its package's tests let through.

Usage: ``python tools/mutation.py [--keep] [--jobs N] [--report] [--one-tier] [PATTERN ...]``;
``--keep`` reuses the results of an earlier run (mutmut reruns only what changed),
``--one-tier`` skips the first tier, PATTERN limits the run to mutants whose names match
(e.g. ``'pneutdc_controller.tdc.*'``; the first tier is then skipped, and mutmut reruns
every mutant that matches).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
STAGE = ROOT / 'build' / 'mutation'
#: The first tier's run directories, one per package (:func:`mirror_tier`).
MIRROR = ROOT / 'build' / 'mutation-mirror'
#: A mutant name pattern that matches no mutant (a run with it only refreshes mutmut's stats).
NO_MUTANT = 'no-mutant-is-named-like-this*'
#: mutmut's verdicts that count as killed.
KILLED = ('killed', 'timeout', 'segfault')
EQUIVALENTS = ROOT / 'tests' / 'mutation_equivalents.txt'
PACKAGES = (
    'pneutdc_common',
    'pneutdc_plant',
    'pneutdc_controller',
    'pneutdc_actuator',
    'pneutdc_analysis',
    'pneutdc_bringup',
)
#: The core modules that are mutated (paths inside their package).
CORES = (
    'pneutdc_controller/tdc.py',
    'pneutdc_controller/estimator.py',
    'pneutdc_common/filters.py',
    'pneutdc_common/safety.py',
    'pneutdc_common/samples.py',
    'pneutdc_actuator/compensator.py',
    'pneutdc_actuator/supervisor.py',
    'pneutdc_plant/pacing.py',
    'pneutdc_plant/isolator.py',
    'pneutdc_plant/actuator.py',
    'pneutdc_analysis/spectral.py',
    'pneutdc_analysis/alignment.py',
)
#: The fast tests: every package's tests and the doctests of src/ (the graph and packaging
#: tests need the whole repository and real DDS).
TESTS = [f'tests/{p}' for p in PACKAGES] + ['src']
FAST = ['-m', 'not ros and not slow', '-p', 'no:cacheprovider', '-p', 'no:randomly']
SEP = ' || '
#: mutmut's string-literal mutations ('abc' -> 'XXabcXX', 'ABC', 'abc') are not made: in
#: these modules the strings are error and diagnostic texts, which the tests check with
#: ``match=`` where an operator acts on them; every other kind of mutation is made.
NOT_MUTATED = ('string.wrap', 'string.lower', 'string.upper')


def stage(where: Path = STAGE, cores: tuple[str, ...] = CORES, tests: list[str] = TESTS) -> None:
    """Lay out a run directory: links to the packages, the tests and the data they read.

    ``where`` is :data:`STAGE` for the run against every fast test, or one of
    :data:`MIRROR`'s package directories for the first tier (``cores`` of one package,
    ``tests`` its own tests and doctests).
    """
    (where / 'src').mkdir(parents=True, exist_ok=True)
    for pkg in PACKAGES:
        link = where / 'src' / pkg
        if not link.is_symlink():
            link.symlink_to(ROOT / 'src' / pkg / pkg, target_is_directory=True)
    for name in ('tests', 'config', 'docs'):
        link = where / name
        if not link.is_symlink():
            link.symlink_to(ROOT / name, target_is_directory=True)
    pytest_ini = (ROOT / 'pyproject.toml').read_text().split('[tool.pytest.ini_options]')[1]
    pytest_ini = pytest_ini.split('\n[', 1)[0]
    # the suite's slowest-tests table is noise in the log of every mutant's run
    pytest_ini = re.sub(r' --durations(-min)?=\d+', '', pytest_ini)
    quoted = ', '.join
    (where / 'pyproject.toml').write_text(
        '# generated by tools/mutation.py\n'
        '[tool.pytest.ini_options]' + pytest_ini + '\n'
        '[tool.mutmut]\n'
        f'source_paths = [{quoted(repr(f"src/{p}") for p in PACKAGES)}]\n'
        f'only_mutate = [{quoted(repr(f"src/{c}") for c in cores)}]\n'
        "also_copy = ['config', 'docs']\n"
        f'pytest_add_cli_args = [{quoted(repr(a) for a in FAST)}]\n'
        f'pytest_add_cli_args_test_selection = [{quoted(repr(t) for t in tests)}]\n'
        f'disable_mutation_types = [{quoted(repr(t) for t in NOT_MUTATED)}]\n'
        "process_isolation = 'forkserver'\n"
        'use_git_change_detection = false\n'
    )


def run_mutmut(where: Path, jobs: int, patterns: list[str], expect: str = '') -> int:
    """``mutmut run`` in ``where`` (output in its ``mutmut.log``); its exit status.

    ``expect``: the run is meant to stop with this text in its output (0 if it did).
    """
    env = dict(os.environ, PYTHONHASHSEED='0', OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1')
    cmd = [str(Path(sys.executable).with_name('mutmut')), 'run', '--max-children', str(jobs)]
    log = where / 'mutmut.log'
    print(
        f'{" ".join(cmd + patterns[:3])}{" ..." * (len(patterns) > 3)} '
        f'(in {where.relative_to(ROOT)}, output in {log.relative_to(ROOT)})',
        flush=True,
    )
    with log.open('w') as out:
        rc = subprocess.run(
            [*cmd, *patterns], cwd=where, env=env, stdout=out, stderr=subprocess.STDOUT
        )
    if expect:
        if rc.returncode and expect in log.read_text():
            return 0
        print(f'mutmut run {patterns} did not stop with {expect!r}', file=sys.stderr)
        return rc.returncode or 1
    if rc.returncode:
        print(log.read_text()[-3000:], file=sys.stderr)
        print(f'mutmut run failed with exit status {rc.returncode}', file=sys.stderr)
    return rc.returncode


def _metas(where: Path) -> dict[str, Path]:
    """Relative path -> path of every ``.meta`` (one per mutated module) under ``where``."""
    root = where / 'mutants'
    return {str(m.relative_to(root)): m for m in root.glob('src/**/*.meta')}


def mirror_tier(jobs: int) -> int:
    """The first tier: each package's core modules against that package's own fast tests.

    A mutant that its own package's tests kill is killed by the fast tests (they include
    them), so only the others need the second tier, every fast test that executes the
    mutated function. The first tier takes minutes where the second takes an hour: the
    slow fast tests (closed-loop simulations, the commissioning steps) execute the models
    of every package. Mutants already decided in :data:`STAGE` are not run again here, and
    what this tier kills is written into :data:`STAGE`'s results (after mutmut has there
    forgotten what changed tests may have changed).
    """
    decided = _metas(STAGE)
    for pkg in PACKAGES:
        cores = tuple(c for c in CORES if c.startswith(f'{pkg}/'))
        if not cores:
            continue
        where = MIRROR / pkg
        stage(where, cores, [f'tests/{pkg}', f'src/{pkg}'])
        mine = where / 'mutants'
        for rel, meta in decided.items():  # seed with the verdicts of the second tier
            if rel.startswith(f'src/{pkg}/') and not (mine / rel).exists():
                (mine / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(meta, mine / rel)
        rc = run_mutmut(where, jobs, [])
        if rc:
            return rc
    # mutmut forgets, at the start of a run, the verdicts on every function that a changed
    # test file covers: let it do that in STAGE first (a run that selects no mutant does it
    # and stops), then give STAGE the first tier's kills
    rc = run_mutmut(STAGE, jobs, [NO_MUTANT], expect='nothing matches')
    if rc:
        return rc
    for pkg in PACKAGES:
        for rel, meta in _metas(MIRROR / pkg).items():
            _take_kills(meta, STAGE / 'mutants' / rel)
    return 0


def _take_kills(source: Path, target: Path) -> None:
    """Copy the first tier's kills into the second tier's results for the same source."""
    from mutmut.stats import status_by_exit_code

    first = json.loads(source.read_text())
    if target.exists():
        second = json.loads(target.read_text())
        if second['hash_by_function_name'] != first['hash_by_function_name']:
            return  # another version of the source: the second tier mutates it afresh
    else:  # a fresh run: the second tier starts from these mutants, the rest unchecked
        target.parent.mkdir(parents=True, exist_ok=True)
        second = dict(first, exit_code_by_key=dict.fromkeys(first['exit_code_by_key']))
    for key, code in first['exit_code_by_key'].items():
        killed = code is not None and status_by_exit_code[code] in KILLED
        if killed and second['exit_code_by_key'].get(key, 0) is None:
            second['exit_code_by_key'][key] = code
    target.write_text(json.dumps(second))


#: The mutants named in issue 15, which mutmut does not make itself: each is applied to the
#: source in turn (and restored) and the fast tests of the listed folders must fail.
NAMED = (
    (
        'the TDC law without the damping ratio (2 zeta wm -> 2 wm)',
        'pneutdc_controller/tdc.py',
        'self._two_zeta_wm = 2.0 * config.reference_damping * wm',
        'self._two_zeta_wm = 2.0 * wm',
        ['tests/pneutdc_controller'],
    ),
    (
        'a saturation watchdog that can never trip (0.5 -> 1.5)',
        'pneutdc_actuator/supervisor.py',
        'if self._sat_level > 0.5:',
        'if self._sat_level > 1.5:',
        ['tests/pneutdc_actuator'],
    ),
    (
        'a divergence detector 100x too lax (mean square limit 1 -> 100)',
        'pneutdc_controller/tdc.py',
        'if self._div_ms > 1.0:',
        'if self._div_ms > 100.0:',
        ['tests/pneutdc_controller'],
    ),
    (
        'a divergence detector 100x too lax (divergence_accel 0.1 -> 10 m/s^2)',
        'pneutdc_controller/tdc.py',
        'divergence_accel: float = 0.1',
        'divergence_accel: float = 10.0',
        ['tests/pneutdc_controller'],
    ),
    (
        'H2 = G_yy / G_yx in place of H1 = G_xy / G_xx',
        'pneutdc_analysis/spectral.py',
        'response = np.where(gxx > 0, gxy / np.where(gxx > 0, gxx, 1.0), complex(np.nan, np.nan))',
        'response = np.where(gxx > 0, gyy / np.conj(np.where(gxy != 0, gxy, 1.0)), np.nan + 0j)',
        ['tests/pneutdc_analysis'],
    ),
)


def check_named() -> int:
    """Apply each of :data:`NAMED` in turn (restored after); the fast tests must fail."""
    survived = 0
    for title, module, old, new, tests in NAMED:
        target = ROOT / 'src' / module.split('/')[0] / module
        original = target.read_text()
        if original.count(old) != 1:
            print(f'named mutant "{title}": {old!r} not found once in {module}')
            return 1
        cmd = [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', *FAST[:2], *tests]
        t0 = time.monotonic()
        try:
            target.write_text(original.replace(old, new))
            proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        finally:
            target.write_text(original)
        failed = [ln for ln in proc.stdout.splitlines() if ln.startswith(('FAILED', 'ERROR'))]
        verdict = 'killed' if proc.returncode == 1 and failed else 'SURVIVED'
        survived += verdict != 'killed'
        print(f'{verdict}: {title} ({time.monotonic() - t0:.0f} s)')
        for line in failed:
            print(f'    {line}')
    return 1 if survived else 0


def load_equivalents() -> dict[tuple[str, str, str], str]:
    """(function, original, mutated) -> reason, from tests/mutation_equivalents.txt."""
    out: dict[tuple[str, str, str], str] = {}
    for n, line in enumerate(EQUIVALENTS.read_text().splitlines(), 1):
        if not line.strip() or line.startswith('#'):
            continue
        parts = line.split(SEP)
        if len(parts) != 4 or not parts[3].strip():
            raise SystemExit(f'{EQUIVALENTS.name}:{n}: expected 4 fields with a reason: {line}')
        out[(parts[0].strip(), parts[1].strip(), parts[2].strip())] = parts[3].strip()
    return out


def readable(name: str) -> str:
    """'pkg.mod.xǁClassǁfunc__mutmut_3' -> 'pkg.mod.Class.func'."""
    base = name.partition('__mutmut_')[0]
    module, _, func = base.rpartition('.')
    if func.startswith('x_'):
        return f'{module}.{func[2:]}'
    _, cls, method = func.split('ǁ')
    return f'{module}.{cls}.{method}'


def changed_lines(diff: str) -> tuple[str, str]:
    """The removed and the added lines of a unified diff, stripped and joined."""
    body = [ln for ln in diff.splitlines() if not ln.startswith(('---', '+++', '@@'))]
    old = ' / '.join(ln[1:].strip() for ln in body if ln.startswith('-'))
    new = ' / '.join(ln[1:].strip() for ln in body if ln.startswith('+'))
    return old, new


def report(elapsed: float | None) -> int:
    """Print the survivors and the figures; 0 when the run meets the bar."""
    os.chdir(STAGE)
    sys.path.insert(0, str(STAGE))
    from mutmut.__main__ import SourceFileMutationData, walk_mutatable_files
    from mutmut.mutation.diff_apply import get_diff_for_mutant
    from mutmut.stats import status_by_exit_code

    equivalents = load_equivalents()
    used: set[tuple[str, str, str]] = set()
    counts: dict[str, int] = {}
    per_module: dict[str, list[int]] = {}
    unlisted: list[tuple[str, str]] = []
    equivalent = 0
    for path in walk_mutatable_files():
        data = SourceFileMutationData(path=path)
        data.load()
        for name, code in sorted(data.exit_code_by_key.items()):
            status = status_by_exit_code[code]
            module = name.partition('.x')[0]
            row = per_module.setdefault(module, [0, 0, 0])
            row[0] += 1
            if status in KILLED:
                counts['killed'] = counts.get('killed', 0) + 1
                row[1] += 1
                continue
            diff = get_diff_for_mutant(name, path=path)
            old, new = changed_lines(diff)
            key = (readable(name), old, new)
            if status == 'survived' and key in equivalents:
                used.add(key)
                equivalent += 1
                row[2] += 1
                continue
            counts[status] = counts.get(status, 0) + 1
            unlisted.append((f'{name}: {status}', diff))
    for title, diff in unlisted:
        print(f'\n## {title}\n{diff}')
    total = sum(r[0] for r in per_module.values())
    killed = counts.get('killed', 0)
    candidates = total - equivalent
    ratio = killed / candidates if candidates else 1.0
    print('\nmodule                                   mutants  killed  equivalent')
    for module, (n, k, e) in sorted(per_module.items()):
        print(f'{module:40s} {n:7d} {k:7d} {e:11d}')
    others = ', '.join(f'{v} {k}' for k, v in sorted(counts.items()) if k != 'killed')
    print(
        f'\n{total} mutants: {killed} killed, {equivalent} equivalent (listed), '
        f'{len(unlisted)} not killed and not listed{f" ({others})" if others else ""}'
    )
    print(f'killed {ratio:.1%} of the {candidates} non-equivalent mutants')
    stale = sorted(set(equivalents) - used)
    if stale and not os.environ.get('MUTATION_PARTIAL'):
        print(f'\n{len(stale)} entries of {EQUIVALENTS.name} match no surviving mutant:')
        for key in stale:
            print('   ', SEP.join(key))
    if elapsed is not None:
        print(f'wall time {elapsed / 60:.1f} min')
    return 0 if ratio >= 0.9 and not unlisted else 1


def main() -> int:
    """Run mutmut in build/mutation and report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--keep', action='store_true', help='reuse the results of a previous run')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 2)
    parser.add_argument('--report', action='store_true', help='only print the last results')
    parser.add_argument(
        '--one-tier', action='store_true', help="no first tier of each package's own tests"
    )
    parser.add_argument('patterns', nargs='*', help='mutant name patterns to run')
    args = parser.parse_args()
    if not args.report:
        if not args.keep:
            for where in (STAGE / 'mutants', MIRROR):
                if where.exists():
                    shutil.rmtree(where)
        stage()
        t0 = time.monotonic()
        rc = 0 if args.patterns or args.one_tier else mirror_tier(args.jobs)
        rc = rc or run_mutmut(STAGE, args.jobs, args.patterns)
        if rc:
            return rc
        elapsed = time.monotonic() - t0
    else:
        elapsed = None
    if args.patterns:
        os.environ['MUTATION_PARTIAL'] = '1'
    status = report(elapsed)
    if not args.patterns:
        print('\nthe mutants named in issue 15, against the fast tests:')
        status |= check_named()
    return status


if __name__ == '__main__':
    sys.exit(main())
