"""The ``colcon build`` + ``ros2 run`` path, for real: build a workspace, resolve, run, listen.

The ``ros2`` CLI is not on PyPI, so this test does what ``ros2 run <pkg> <exe>`` does, step by
step, on a workspace built by the real colcon (``colcon-common-extensions``, from PyPI):

1. A lab workspace: the repository cloned into ``<ws>/src/pneutdc`` (here: a copy of its
   ``src/``, ``tests/`` and ``pyproject.toml``; the graph's parameter file is installed by
   ``pneutdc_bringup`` alone, from its own ``config/``).
2. ``colcon build --base-paths src --build-base build --install-base install`` (isolated
   install, no symlinks), with the venv's Python first on PATH.
3. ``. install/setup.sh`` in ``sh`` gives the environment a lab shell has after sourcing:
   ``AMENT_PREFIX_PATH`` = ``install/<pkg>`` and ``PYTHONPATH`` =
   ``install/<pkg>/lib/pythonX.Y/site-packages`` for every package.
4. Resolution as ``ros2 run`` does it (ament_index_python ``get_package_prefix`` + ros2pkg
   ``get_executable_path``): the first prefix in ``AMENT_PREFIX_PATH`` holding
   ``share/ament_index/resource_index/packages/<pkg>``, then the one executable file named
   ``<exe>`` under ``<prefix>/lib/<pkg>/``.
5. ``ros2 run`` then executes that file directly (the kernel reads its shebang) in the
   sourced environment. colcon writes the interpreter that ran colcon into the shebang (here
   the venv's Python; in an apt-installed ROS lab ``/usr/bin/python3``, which finds rclpy
   through ``/opt/ros/jazzy`` on the sourced PYTHONPATH).

The installed copy must be the one that runs, not the editable install in the venv: the
sourced PYTHONPATH comes before site-packages, and setuptools' editable finder sits at the
end of ``sys.meta_path``, so the workspace copy wins. The test checks both in a probe
(``__file__`` and the distribution metadata the console-script wrapper reads) and in the
running node itself: byte-compiling is disabled by colcon, so the ``.pyc`` of the node module
appears under ``install/`` only if the node process imported it from there.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(300)]

REPO = Path(__file__).resolve().parents[2]
#: Pin of the colcon meta-package (also in requirements.txt).
COLCON_REQUIREMENT = 'colcon-common-extensions==0.3.0'
PACKAGES = (
    'pneutdc_common',
    'pneutdc_plant',
    'pneutdc_controller',
    'pneutdc_actuator',
    'pneutdc_analysis',
    'pneutdc_bringup',
)
EXECUTABLES = {
    'pneutdc_plant': ('plant_sim', 'sensor_bridge', 'fake_daq'),
    'pneutdc_controller': ('state_estimator', 'tdc_controller'),
    'pneutdc_actuator': ('actuator_compensator',),
    'pneutdc_analysis': ('recorder', 'transmissibility', 'pneutdc-sim'),
    'pneutdc_bringup': ('pneutdc-launch', 'pneutdc-demo'),
}
BRINGUP = 'pneutdc_bringup'
PYVER = f'python{sys.version_info.major}.{sys.version_info.minor}'
#: Variables of the caller's shell that would leak another install into the workspace's.
_SCRUB = (
    'AMENT_PREFIX_PATH',
    'COLCON_PREFIX_PATH',
    'CMAKE_PREFIX_PATH',
    'PYTHONPATH',
    'PYTHONHOME',
    'PYTHONDONTWRITEBYTECODE',
    'PYTHONPYCACHEPREFIX',
    'PNEUTDC_CONFIG',
    'ROS_DOMAIN_ID',
)


def _ensure_colcon() -> list[str]:
    """The colcon command of this interpreter; pip-installs the pinned release if missing."""
    needed = ('colcon_core', 'colcon_ros', 'colcon_python_setup_py')
    if any(importlib.util.find_spec(m) is None for m in needed):
        subprocess.run(
            [sys.executable, '-m', 'pip', 'install', '--quiet', COLCON_REQUIREMENT],
            check=True,
            timeout=600,
        )
    script = Path(sys.executable).parent / 'colcon'
    if script.is_file():
        return [str(script)]
    code = 'import sys; from colcon_core.command import main; sys.argv[0] = "colcon"; main()'
    return [sys.executable, '-c', code]


def _base_env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in _SCRUB}
    env['PATH'] = str(Path(sys.executable).parent) + os.pathsep + env.get('PATH', '')
    env['COLCON_HOME'] = str(tmp / 'colcon_home')  # no user colcon defaults
    env['ROS_LOG_DIR'] = str(tmp / 'ros_log')
    return env


def _tail(text: str, n: int = 40) -> str:
    return '\n'.join(text.strip().splitlines()[-n:])


class Workspace:
    """A built colcon workspace and the environment of a shell that sourced it."""

    def __init__(self, root: Path, base_env: dict[str, str]) -> None:
        self.root = root
        self.install = root / 'install'
        self.base_env = base_env
        self.list_output = ''
        self.build_seconds = 0.0
        self.env: dict[str, str] = {}
        self.controller_alone: list[str] = []

    def source_setup(self) -> dict[str, str]:
        """Environment after ``. install/setup.sh`` in sh."""
        proc = subprocess.run(
            ['sh', '-c', '. ./install/setup.sh && env -0'],
            cwd=self.root,
            env=self.base_env,
            capture_output=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr.decode()
        pairs = (item.partition('=') for item in proc.stdout.decode().split('\0') if item)
        return {k: v for k, _, v in pairs}

    def node_env(self, domain_id: int) -> dict[str, str]:
        """The sourced environment plus test isolation (own DDS domain, loopback only)."""
        env = dict(self.env)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['ROS_DOMAIN_ID'] = str(domain_id)
        env['PYTHONUNBUFFERED'] = '1'
        return env


def ros2_run_resolve(env: dict[str, str], pkg: str, exe: str) -> tuple[Path, Path]:
    """``(prefix, executable)`` the way ``ros2 run pkg exe`` finds them.

    ament_index_python ``get_package_prefix``: the first entry of ``AMENT_PREFIX_PATH`` with
    ``share/ament_index/resource_index/packages/<pkg>``; ros2pkg ``get_executable_path``: the
    single executable file named ``exe`` below ``<prefix>/lib/<pkg>``.
    """
    for entry in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry and (Path(entry) / 'share/ament_index/resource_index/packages' / pkg).is_file():
            prefix = Path(entry)
            break
    else:
        raise LookupError(f'package {pkg!r} not found in AMENT_PREFIX_PATH')
    base = prefix / 'lib' / pkg
    found = [
        Path(d) / f
        for d, _, files in os.walk(base)
        for f in files
        if f == exe and os.access(Path(d) / f, os.X_OK)
    ]
    if len(found) != 1:
        raise LookupError(f'{len(found)} executables {exe!r} under {base}')
    return prefix, found[0]


@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> Workspace:
    tmp = tmp_path_factory.mktemp('colcon')
    root = tmp / 'ws'
    clone = root / 'src' / 'pneutdc'
    ignore = shutil.ignore_patterns('*.egg-info', '__pycache__', 'build', 'install', 'log')
    shutil.copytree(REPO / 'src', clone / 'src', ignore=ignore)
    shutil.copytree(REPO / 'tests', clone / 'tests', ignore=ignore)
    shutil.copy2(REPO / 'pyproject.toml', clone / 'pyproject.toml')
    colcon = _ensure_colcon()
    ws = Workspace(root, _base_env(tmp))
    listed = subprocess.run(
        [*colcon, 'list', '--base-paths', 'src'],
        cwd=root,
        env=ws.base_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert listed.returncode == 0, listed.stderr
    ws.list_output = listed.stdout
    t0 = time.monotonic()
    # the controller alone first: it must build with only the foundation beside it
    alone = subprocess.run(
        [*colcon, 'build', '--base-paths', 'src', '--packages-up-to', 'pneutdc_controller'],
        cwd=root,
        env=ws.base_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert alone.returncode == 0, _tail(alone.stdout + alone.stderr)
    ws.controller_alone = sorted(p.name for p in (root / 'install').iterdir() if p.is_dir())
    build = subprocess.run(
        [
            *colcon,
            'build',
            '--base-paths',
            'src',
            '--build-base',
            'build',
            '--install-base',
            'install',
            '--event-handlers',
            'console_cohesion+',
            'desktop_notification-',
            'terminal_title-',
        ],
        cwd=root,
        env=ws.base_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    ws.build_seconds = time.monotonic() - t0
    (tmp / 'colcon_build.log').write_text(build.stdout + build.stderr)
    assert build.returncode == 0, f'colcon build failed:\n{_tail(build.stdout + build.stderr)}'
    ws.env = ws.source_setup()
    return ws


def test_colcon_identifies_every_package_as_ament_python(workspace):
    # An unparsable package.xml makes colcon fall back to plain 'python': no ament index
    # hook, so the package is missing from AMENT_PREFIX_PATH after sourcing.
    kinds = {}
    for line in workspace.list_output.splitlines():
        name, _, rest = line.partition('\t')
        kinds[name] = rest.rsplit('\t', 1)[-1]
    assert kinds == {pkg: '(ros.ament_python)' for pkg in PACKAGES}


def test_colcon_build_installs_each_package_in_its_own_prefix(workspace):
    assert workspace.build_seconds < 120
    for pkg in PACKAGES:
        prefix = workspace.install / pkg
        assert (prefix / 'share/ament_index/resource_index/packages' / pkg).is_file()
        assert (prefix / 'share' / pkg / 'package.xml').is_file()
        assert (prefix / 'lib' / PYVER / 'site-packages' / pkg / '__init__.py').is_file()
        assert not (prefix / 'bin').exists(), 'setup.cfg install_scripts was not honoured'
        assert not (workspace.root / 'src' / 'pneutdc' / 'src' / pkg / f'{pkg}.egg-info').exists()
    # the data every node loads at start (the DDS profile, finding F7) is installed with it
    site = workspace.install / 'pneutdc_common' / 'lib' / PYVER / 'site-packages'
    assert (site / 'pneutdc_common' / 'ros' / 'fastdds_profile.xml').is_file()


def test_sourced_setup_sh_lists_every_install_prefix(workspace):
    env = workspace.env
    app = env.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    pythonpath = env.get('PYTHONPATH', '').split(os.pathsep)
    for pkg in PACKAGES:
        prefix = workspace.install / pkg
        assert str(prefix) in app, f'{pkg} missing from AMENT_PREFIX_PATH {app}'
        assert str(prefix / 'lib' / PYVER / 'site-packages') in pythonpath, pkg


@pytest.mark.parametrize(
    ('pkg', 'exe'), [(p, e) for p, names in EXECUTABLES.items() for e in names]
)
def test_ros2_run_resolves_executable_and_share_files(workspace, pkg, exe):
    prefix, path = ros2_run_resolve(workspace.env, pkg, exe)
    assert prefix == workspace.install / pkg
    assert path == prefix / 'lib' / pkg / exe
    assert path.is_file() and os.access(path, os.X_OK)
    assert f"'console_scripts','{exe}'" in path.read_text(), 'not a console-script wrapper'
    share = prefix / 'share' / pkg
    installed = share / 'config' / 'pneutdc.yaml'
    if pkg != BRINGUP:
        assert not installed.exists(), f'{pkg} installs the graph config: only {BRINGUP} does'
        return
    source = workspace.root / 'src' / 'pneutdc' / 'src' / BRINGUP
    assert installed.read_bytes() == (source / 'config/pneutdc.yaml').read_bytes()
    launch = share / 'launch' / 'pneutdc.launch.py'
    assert launch.read_bytes() == (source / 'launch/pneutdc.launch.py').read_bytes()


def _shebang(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith('#!'), f'{path} has no shebang'
    return first[2:].strip()


def test_shebang_interpreter_imports_rclpy_in_the_sourced_environment(workspace):
    interpreters = {
        _shebang(ros2_run_resolve(workspace.env, pkg, exe)[1])
        for pkg, names in EXECUTABLES.items()
        for exe in names
    }
    # colcon writes the Python that ran it (here the venv's); it must see rclpy by itself.
    assert len(interpreters) == 1
    assert Path(*interpreters).parent == Path(sys.executable).parent, interpreters
    proc = subprocess.run(
        [*interpreters, '-c', 'import rclpy, sensor_msgs.msg; print(rclpy.__file__)'],
        env=workspace.node_env(0),  # no node starts here: the domain is not used
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr


PROBE = """
import importlib, importlib.metadata, json, sys
from ament_index_python.packages import get_package_prefix, get_package_share_directory
out = {}
for pkg in sys.argv[1:]:
    out[pkg] = {
        'module': importlib.import_module(pkg).__file__,
        'metadata': str(importlib.metadata.distribution(pkg).locate_file('')),
        'prefix': get_package_prefix(pkg),
        'share': get_package_share_directory(pkg),
    }
print(json.dumps(out))
"""


def test_installed_copy_shadows_the_editable_install(workspace):
    interpreter = _shebang(ros2_run_resolve(workspace.env, 'pneutdc_plant', 'plant_sim')[1])
    proc = subprocess.run(
        [interpreter, '-c', PROBE, *PACKAGES],
        env=workspace.node_env(0),  # no node starts here: the domain is not used
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout)
    for pkg in PACKAGES:
        prefix = workspace.install / pkg
        site = prefix / 'lib' / PYVER / 'site-packages'
        assert found[pkg]['module'] == str(site / pkg / '__init__.py'), found[pkg]
        # The console-script wrapper reads its entry point from this distribution.
        assert found[pkg]['metadata'] == str(site), found[pkg]
        assert found[pkg]['prefix'] == str(prefix)
        assert found[pkg]['share'] == str(prefix / 'share' / pkg)


def test_installed_launch_file_points_at_installed_config_and_executables(workspace, monkeypatch):
    from test_packaging import evaluate_launch_file

    launch = workspace.install / f'{BRINGUP}/share/{BRINGUP}/launch'
    monkeypatch.setenv('AMENT_PREFIX_PATH', workspace.env['AMENT_PREFIX_PATH'])
    _, nodes = evaluate_launch_file(launch / 'pneutdc.launch.py', monkeypatch, record='bag')
    config = workspace.install / f'{BRINGUP}/share/{BRINGUP}/config/pneutdc.yaml'
    assert len(nodes) == 5
    for node in nodes:
        assert node.kwargs['parameters'][0] == str(config)
        prefix, _ = ros2_run_resolve(
            workspace.env, node.kwargs['package'], node.kwargs['executable']
        )
        assert prefix == workspace.install / node.kwargs['package']


def _node_pyc(workspace: Workspace, pkg: str, module: str) -> Path:
    src = workspace.install / pkg / 'lib' / PYVER / 'site-packages' / pkg / f'{module}.py'
    assert src.is_file()
    return Path(importlib.util.cache_from_source(str(src)))


def test_ros2_run_plant_sim_and_state_estimator_publish_and_stop_on_sigint(
    workspace, tmp_path, monkeypatch
):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, JointState

    from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

    domain_id = pick_domain_id()
    env = workspace.node_env(domain_id)
    _, plant_exe = ros2_run_resolve(env, 'pneutdc_plant', 'plant_sim')
    _, estimator_exe = ros2_run_resolve(env, 'pneutdc_controller', 'state_estimator')
    pycs = [
        _node_pyc(workspace, 'pneutdc_plant', 'plant_sim_node'),
        _node_pyc(workspace, 'pneutdc_controller', 'state_estimator_node'),
    ]
    for pyc in pycs:
        pyc.unlink(missing_ok=True)
    params = workspace.install / f'{BRINGUP}/share/{BRINGUP}/config/pneutdc.yaml'
    commands = {
        'state_estimator': [str(estimator_exe), '--ros-args', '--params-file', str(params)],
        # realtime: publishes at 1 kHz by itself; start_delay 0: no waiting for the rest of
        # the graph (no compensator here); duration bounds a run that outlives the test.
        # The overrides name the node: the file's plant_sim section beats a bare '-p' (/**).
        'plant_sim': [
            str(plant_exe),
            '--ros-args',
            '--params-file',
            str(params),
            '-p',
            'plant_sim:clock_mode:=realtime',
            '-p',
            'plant_sim:start_delay:=0.0',
            '-p',
            'plant_sim:duration:=60.0',
        ],
    }
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    counts = {'imu': 0, 'estimate': 0}
    frames: set[str] = set()
    procs: dict[str, subprocess.Popen] = {}
    logs = {name: tmp_path / f'{name}.log' for name in commands}
    try:
        node = Node('colcon_ros2_run_listener', context=ctx)

        def on_imu(msg):
            counts['imu'] += 1
            frames.add(msg.header.frame_id)

        def on_estimate(msg):
            counts['estimate'] += 1

        node.create_subscription(Imu, '/payload/accel', on_imu, qos_profile_sensor_data)
        node.create_subscription(
            JointState, '/payload/state_estimate', on_estimate, qos_profile_sensor_data
        )
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        for name, cmd in commands.items():
            with open(logs[name], 'w') as out:
                procs[name] = subprocess.Popen(
                    cmd, env=env, cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT
                )
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end and min(counts.values()) < 100:
            executor.spin_once(timeout_sec=0.1)
            dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
            assert not dead, f'{dead} exited early:\n' + '\n'.join(
                _tail(logs[n].read_text(), 15) for n in dead
            )
        executor.shutdown()
        node.destroy_node()
    finally:
        codes = {}
        for name in ('plant_sim', 'state_estimator'):
            proc = procs.get(name)
            if proc is None:
                continue
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            try:
                codes[name] = proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                codes[name] = proc.wait()
        rclpy.try_shutdown(context=ctx)
        release_domain_id(domain_id)
    output = {name: _tail(path.read_text(), 15) for name, path in logs.items()}
    assert counts['imu'] >= 100, (counts, output)
    assert counts['estimate'] >= 100, (counts, output)
    assert frames == {'payload'}
    for pyc in pycs:
        assert pyc.is_file(), f'the node did not import the installed copy ({pyc} missing)'
    # ros2 run forwards Ctrl-C as SIGINT; a node must stop cleanly on it.
    assert codes == {'plant_sim': 0, 'state_estimator': 0}, (codes, output)


def test_the_controller_builds_alone_and_colcon_test_runs_its_tests(workspace):
    """``colcon build --packages-up-to pneutdc_controller`` built the foundation and the
    controller only (the first step of the workspace fixture); ``colcon test`` runs the
    controller's own tests against the install."""
    assert workspace.controller_alone == ['pneutdc_common', 'pneutdc_controller']
    colcon = _ensure_colcon()
    test = subprocess.run(
        [*colcon, 'test', '--base-paths', 'src', '--packages-select', 'pneutdc_controller'],
        cwd=workspace.root,
        env=workspace.base_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert test.returncode == 0, _tail(test.stdout + test.stderr)
    result = subprocess.run(
        [*colcon, 'test-result', '--all'],
        cwd=workspace.root,
        env=workspace.base_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    summary = result.stdout.strip().splitlines()[-1]
    tests = int(summary.split()[1])
    assert result.returncode == 0 and ' 0 errors, 0 failures' in summary, result.stdout
    collected = subprocess.run(
        [sys.executable, '-m', 'pytest', '--collect-only', '-q', 'tests/pneutdc_controller'],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    expected = int(collected.stdout.strip().splitlines()[-1].split()[0])
    assert tests == expected, (summary, expected)  # every one of the controller's tests ran
