"""Packaging of the six ament_python packages, checked without building anything.

What ``colcon build`` / ``ros2 run`` / ``rosdep`` rely on: well-formed format-3 package.xml
files whose exec_depends cover what the code imports, setup.cfg sections spelled with
underscores (ros2/ros2cli#730), the ament index marker, data_files that install package.xml,
the parameter file and the launch file, console scripts that point to real functions, and the
launch file ``pneutdc.launch.py`` evaluated against stand-ins of ``launch``/``launch_ros``
(neither is on PyPI) that accept exactly the constructor arguments of the real API
(``tests/packaging/launch_api.json``, read from the ROS 2 sources). Only ``pneutdc_bringup``
installs the graph's parameter file and the launch file, so every other package builds and
installs on its own.
"""

from __future__ import annotations

import ast
import configparser
import importlib
import importlib.util
import inspect
import json
from pathlib import Path
import runpy
import subprocess
import sys
import types
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / 'src'
PACKAGES = (
    'pneutdc_common',
    'pneutdc_plant',
    'pneutdc_controller',
    'pneutdc_actuator',
    'pneutdc_analysis',
    'pneutdc_bringup',
)
LAUNCH_FILE = SRC / 'pneutdc_bringup' / 'launch' / 'pneutdc.launch.py'

#: exec_depends every package must declare (what its node shells use).
BASE_DEPENDS = {'rclpy'}
EXTRA_DEPENDS = {'pneutdc_analysis': {'python3-matplotlib'}, 'pneutdc_bringup': set()}
#: Third-party Python imports -> their rosdep keys.
ROSDEP_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'tqdm': 'python3-tqdm',
    'ruamel': 'python3-ruamel.yaml',
}
#: ROS packages imported under their own name (besides *_msgs and the pneutdc packages).
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'ament_index_python', 'std_srvs'}
#: Imports without a rosdep key: package.xml must at least name them (pip install).
PIP_ONLY = {'rosbags'}
#: Node executables the launch file may start, per package.
LAUNCH_EXECUTABLES = {
    'pneutdc_plant': {'plant_sim', 'sensor_bridge'},
    'pneutdc_controller': {'state_estimator', 'tdc_controller'},
    'pneutdc_actuator': {'actuator_compensator'},
    'pneutdc_analysis': {'recorder'},
}
#: Only this package installs the graph's parameter file and its launch file.
BRINGUP = 'pneutdc_bringup'


def _manifest(pkg: str) -> ET.Element:
    return ET.parse(SRC / pkg / 'package.xml').getroot()


def setup_kwargs(pkg: str, monkeypatch: pytest.MonkeyPatch) -> dict:
    """Run ``src/<pkg>/setup.py`` with ``setuptools.setup`` replaced by a recorder."""
    import setuptools

    captured: dict = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: captured.update(kw))
    monkeypatch.chdir(SRC / pkg)
    runpy.run_path(str(SRC / pkg / 'setup.py'), run_name='__main__')
    assert captured, f'{pkg}/setup.py did not call setup()'
    return captured


def console_scripts(pkg: str, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """``{script: 'module:function'}`` of a package's setup.py."""
    kw = setup_kwargs(pkg, monkeypatch)
    out = {}
    for line in kw.get('entry_points', {}).get('console_scripts', []):
        name, _, target = line.partition('=')
        out[name.strip()] = target.strip()
    return out


def _imports(pkg: str) -> set[str]:
    """Top-level names imported (absolutely) anywhere in the package's modules."""
    names: set[str] = set()
    for path in (SRC / pkg / pkg).rglob('*.py'):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - {pkg}


# -- package.xml --------------------------------------------------------------------------


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_is_well_formed_format_3_ament_python(pkg):
    root = _manifest(pkg)  # ParseError on e.g. a bare '&' (colcon then ignores package.xml)
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg
    assert root.findtext('export/build_type') == 'ament_python'
    assert root.findtext('license') and root.findtext('description')
    assert root.find('maintainer') is not None and root.find('maintainer').get('email')
    assert 'python3-pytest' in {e.text for e in root.findall('test_depend')}


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_exec_depends_cover_the_imports(pkg):
    depends = {e.text for e in _manifest(pkg).findall('exec_depend')}
    missing = (BASE_DEPENDS | EXTRA_DEPENDS.get(pkg, set())) - depends
    assert not missing, f'{pkg}/package.xml lacks exec_depend {sorted(missing)}'
    text = (SRC / pkg / 'package.xml').read_text()
    for name in sorted(_imports(pkg)):
        if name in ROSDEP_KEYS:
            key = ROSDEP_KEYS[name]
        elif name in ROS_PACKAGES or name.endswith('_msgs') or name.startswith('pneutdc_'):
            key = name
        elif name in PIP_ONLY:
            assert name in text, f'{pkg} imports {name} (pip only): say so in package.xml'
            continue
        else:
            pytest.fail(f'{pkg} imports {name}: add its rosdep key to package.xml and here')
        assert key in depends, f'{pkg} imports {name} but package.xml lacks exec_depend {key}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_and_setup_py_agree_on_name_and_version(pkg, monkeypatch):
    kw = setup_kwargs(pkg, monkeypatch)
    root = _manifest(pkg)
    assert kw['name'] == root.findtext('name') == pkg
    assert kw['version'] == root.findtext('version')


# -- setup.cfg, resource marker, data_files -------------------------------------------------


@pytest.mark.parametrize('pkg', PACKAGES)
def test_setup_cfg_puts_scripts_in_lib_pkg_with_underscore_keys(pkg):
    text = (SRC / pkg / 'setup.cfg').read_text()
    assert 'script-dir' not in text and 'install-scripts' not in text  # ros2/ros2cli#730
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read_string(text)
    assert cfg.get('develop', 'script_dir') == f'$base/lib/{pkg}'
    assert cfg.get('install', 'install_scripts') == f'$base/lib/{pkg}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_data_files_install_index_marker_manifest_and_config(pkg, monkeypatch):
    marker = SRC / pkg / 'resource' / pkg
    assert marker.is_file()
    kw = setup_kwargs(pkg, monkeypatch)
    data = {dest: [Path(f) for f in files] for dest, files in kw['data_files']}
    assert Path('resource', pkg) in data['share/ament_index/resource_index/packages']
    assert Path('package.xml') in data[f'share/{pkg}']
    if pkg == BRINGUP:
        config = data[f'share/{pkg}/config']
        assert sorted(p.name for p in config) == ['own_driver.example.yaml', 'pneutdc.yaml']
        for path in config:
            assert (SRC / pkg / path).resolve() == (ROOT / 'config' / path.name).resolve()
        assert data[f'share/{pkg}/launch'] == [Path('launch', 'pneutdc.launch.py')]
    else:
        assert not any('config' in dest or 'launch' in dest for dest in data), (
            f'{pkg} installs the graph configuration: only {BRINGUP} does'
        )
    for files in data.values():  # nothing reaches outside the package directory
        assert all(not str(f).startswith('..') for f in files)
    assert sorted(kw['packages'])[0] == pkg


def test_the_top_level_config_is_the_bringup_config():
    """The user edits config/ at the top of the repository; bringup installs the same file."""
    assert (ROOT / 'config').resolve() == (SRC / BRINGUP / 'config').resolve()


@pytest.mark.parametrize('pkg', PACKAGES)
def test_a_copy_of_one_package_alone_still_builds(pkg, tmp_path, monkeypatch):
    """No setup.py reaches outside its own directory (a package can be released alone)."""
    import shutil

    shutil.copytree(SRC / pkg, tmp_path / pkg, symlinks=False)
    import setuptools

    captured: dict = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: captured.update(kw))
    monkeypatch.chdir(tmp_path / pkg)
    runpy.run_path('setup.py', run_name='__main__')
    for _, files in captured['data_files']:
        for f in files:
            assert (tmp_path / pkg / f).is_file(), f'{pkg}: {f} is not in the package'


def test_the_controller_does_not_pull_in_the_simulator_or_plotting(monkeypatch):
    for pkg in ('pneutdc_common', 'pneutdc_controller', 'pneutdc_actuator', 'pneutdc_plant'):
        requires = {
            r.split('>')[0].split('<')[0]
            for r in setup_kwargs(pkg, monkeypatch)['install_requires']
        }
        assert not requires & {'matplotlib', 'tqdm', 'rosbags', 'pneutdc_analysis'}, pkg
        depends = {e.text for e in _manifest(pkg).findall('exec_depend')}
        assert not depends & {'python3-matplotlib', 'python3-tqdm', 'pneutdc_analysis'}, pkg


# -- console scripts ------------------------------------------------------------------------


def _all_scripts():
    mp = pytest.MonkeyPatch()
    try:
        return [(pkg, n, t) for pkg in PACKAGES for n, t in console_scripts(pkg, mp).items()]
    finally:
        mp.undo()


@pytest.mark.parametrize(('pkg', 'script', 'target'), _all_scripts())
def test_console_script_points_to_an_existing_function(pkg, script, target):
    module, _, func = target.partition(':')
    assert module.split('.')[0] == pkg, f'{script} = {target} lives outside {pkg}'
    path = SRC / pkg / (module.replace('.', '/') + '.py')
    assert path.is_file(), f'{script} = {target}: {path.relative_to(ROOT)} does not exist'
    tree = ast.parse(path.read_text())
    defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert func in defined, f'{script} = {target}: no top-level def {func}'
    assert callable(getattr(importlib.import_module(module), func))


def test_the_expected_executables_are_console_scripts(monkeypatch):
    expected = {
        'pneutdc_plant': {'plant_sim', 'sensor_bridge', 'fake_daq'},
        'pneutdc_controller': {'state_estimator', 'tdc_controller'},
        'pneutdc_actuator': {'actuator_compensator'},
        'pneutdc_analysis': {
            'recorder',
            'transmissibility',
            'pneutdc-sim',
            'pneutdc-transmissibility',
        },
        'pneutdc_bringup': {'pneutdc-launch', 'pneutdc-demo'},
    }
    for pkg, names in expected.items():
        missing = names - set(console_scripts(pkg, monkeypatch))
        assert not missing, f'{pkg}/setup.py lacks console scripts {sorted(missing)}'


# -- the launch file, against stand-ins with the real launch / launch_ros signatures -------

#: Constructor signatures of the real API, read from the ROS 2 sources (each entry cites its
#: repository, path and commit).
LAUNCH_API = json.loads((Path(__file__).with_name('launch_api.json')).read_text())['callables']


def api_signature(name: str) -> inspect.Signature:
    """The signature ``name`` accepts, its own parameters and those of the classes it forwards to.

    Keywords the class sets on its base itself (``sets_on_base``) cannot be passed through.
    """
    spec = LAUNCH_API[name]
    params = [
        inspect.Parameter(
            p,
            inspect.Parameter.POSITIONAL_OR_KEYWORD,
            default=inspect.Parameter.empty if p in spec['required'] else None,
        )
        for p in spec['positional']
    ]
    own = set(spec['positional']) | set(spec['keyword'])
    taken = set(spec.get('sets_on_base', ()))
    keywords = list(spec['keyword'])
    base = spec['forwards']
    while base is not None:
        parent = LAUNCH_API[base]
        keywords += [k for k in parent['keyword'] if k not in own and k not in taken]
        own |= set(parent['keyword'])
        taken |= set(parent.get('sets_on_base', ()))
        base = parent['forwards']
    params += [
        inspect.Parameter(
            k,
            inspect.Parameter.KEYWORD_ONLY,
            default=inspect.Parameter.empty if k in spec['required'] else None,
        )
        for k in keywords
    ]
    return inspect.Signature(params)


class _Recorded:
    """Stand-in launch entity: takes exactly the arguments the real class takes, and keeps them.

    Anything else raises TypeError, as the real constructor would (unknown keyword, a missing
    required one, too many positional arguments).
    """

    api: str = ''

    def __init__(self, *args, **kwargs):
        bound = api_signature(self.api).bind(*args, **kwargs)
        self.args = args
        self.kwargs = kwargs
        self.arguments = bound.arguments


class FakeLaunchDescription(_Recorded):
    api = 'launch.LaunchDescription'

    @property
    def entities(self):
        return list(self.arguments.get('initial_entities') or [])


class FakeDeclareLaunchArgument(_Recorded):
    api = 'launch.actions.DeclareLaunchArgument'

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        choices, default = self.arguments.get('choices'), self.arguments.get('default_value')
        if choices is not None and not choices:
            raise RuntimeError('Provided choices arg is empty.')  # as the real one
        if choices is not None and isinstance(default, str) and default not in choices:
            raise RuntimeError(f'Provided default_value "{default}" is not in "{choices}".')

    @property
    def name(self):
        return self.arguments['name']


class FakeOpaqueFunction(_Recorded):
    api = 'launch.actions.OpaqueFunction'

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if not callable(self.arguments['function']):
            raise TypeError("OpaqueFunction expected a callable for 'function'")


class FakeShutdown(_Recorded):
    api = 'launch.actions.Shutdown'


class FakeNode(_Recorded):
    api = 'launch_ros.actions.Node'

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if not isinstance(self.arguments.get('parameters', []), list):
            raise TypeError("Node: 'parameters' must be a list")  # ensure_argument_type


def stub_launch_modules() -> dict[str, types.ModuleType]:
    """The modules ``launch``, ``launch.actions``, ``launch_ros``, ``launch_ros.actions``."""
    launch = types.ModuleType('launch')
    launch.LaunchDescription = FakeLaunchDescription
    actions = types.ModuleType('launch.actions')
    actions.DeclareLaunchArgument = FakeDeclareLaunchArgument
    actions.OpaqueFunction = FakeOpaqueFunction
    actions.Shutdown = FakeShutdown
    launch.actions = actions
    launch_ros = types.ModuleType('launch_ros')
    ros_actions = types.ModuleType('launch_ros.actions')
    ros_actions.Node = FakeNode
    launch_ros.actions = ros_actions
    return {
        'launch': launch,
        'launch.actions': actions,
        'launch_ros': launch_ros,
        'launch_ros.actions': ros_actions,
    }


def evaluate_launch_file(
    path: Path, monkeypatch: pytest.MonkeyPatch, **arguments: str
) -> tuple[list[FakeDeclareLaunchArgument], list[FakeNode]]:
    """Import a launch file with stub modules; run it as ``ros2 launch ... k:=v`` would.

    Declared defaults fill the launch configurations, the given ``arguments`` override them
    (rejected, as by ``ros2 launch``, if not declared or not among the declared choices),
    and the ``OpaqueFunction`` is called with a context holding them.
    """
    for name, module in stub_launch_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('pneutdc_launch_under_test', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert isinstance(description, FakeLaunchDescription)
    declared = [e for e in description.entities if isinstance(e, FakeDeclareLaunchArgument)]
    config = {d.name: d.arguments.get('default_value', '') for d in declared}
    choices = {d.name: d.arguments.get('choices') for d in declared}
    for key, value in arguments.items():
        if key not in config:
            raise KeyError(f'launch argument {key!r} is not declared')
        if choices[key] and value not in choices[key]:
            raise ValueError(f'{key}:={value} is not one of {choices[key]}')
        config[key] = value
    context = types.SimpleNamespace(launch_configurations=config)
    nodes: list[FakeNode] = []
    for entity in description.entities:
        if isinstance(entity, FakeOpaqueFunction):
            nodes += entity.kwargs['function'](context)
    assert all(isinstance(n, FakeNode) for n in nodes)
    return declared, nodes


@pytest.fixture
def ament_prefix(tmp_path, monkeypatch):
    """An install prefix holding pneutdc_bringup's ament index entry and its config."""
    prefix = tmp_path / 'prefix'
    (prefix / 'share/ament_index/resource_index/packages').mkdir(parents=True)
    (prefix / 'share/ament_index/resource_index/packages/pneutdc_bringup').touch()
    (prefix / 'share/pneutdc_bringup/config').mkdir(parents=True)
    (prefix / 'share/pneutdc_bringup/config/pneutdc.yaml').write_text('{}\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    return prefix


def _by_executable(nodes):
    out = {n.kwargs['executable']: n for n in nodes}
    assert len(out) == len(nodes), 'an executable is started twice'
    return out


def test_launch_file_documents_colcon_and_the_pip_equivalent():
    doc = ast.get_docstring(ast.parse(LAUNCH_FILE.read_text()))
    assert 'colcon' in doc and 'pneutdc-launch' in doc and 'ros2 launch' in doc


def test_launch_file_default_graph(ament_prefix, monkeypatch):
    declared, nodes = evaluate_launch_file(LAUNCH_FILE, monkeypatch)
    assert {d.name for d in declared} >= {'mode', 'clock_mode', 'rig', 'record', 'namespace'}
    assert {d.name for d in declared} >= {'duration'}
    by = _by_executable(nodes)
    assert set(by) == {'plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator'}
    yaml_path = str(ament_prefix / 'share/pneutdc_bringup/config/pneutdc.yaml')
    for exe, node in by.items():
        pkg = node.kwargs['package']
        assert exe in LAUNCH_EXECUTABLES[pkg], f'{pkg} has no executable {exe}'
        assert node.kwargs['name'] == exe  # the parameter file is keyed by node name
        params = node.kwargs['parameters']
        assert len(params) == 2 and params[0] == yaml_path and isinstance(params[1], dict)
        assert 'namespace' not in node.kwargs
        assert node.kwargs['additional_env']['OPENBLAS_NUM_THREADS'] == '1'
    chain = 'state_estimator,tdc_controller,actuator_compensator'
    assert by['plant_sim'].kwargs['parameters'][1] == {
        'clock_mode': 'lockstep',
        'wait_for_active': chain,  # lockstep: the plant waits for the managed chain
    }
    tdc = by['tdc_controller'].kwargs['parameters'][1]
    assert tdc == {'enabled': True, 'activation_requires_input': False}
    est = by['state_estimator'].kwargs['parameters'][1]
    assert est['qos_overrides./payload/accel.subscription.reliability'] == 'reliable'
    assert isinstance(by['plant_sim'].kwargs.get('on_exit'), FakeShutdown)
    assert nodes[-1] is by['plant_sim'], 'the plant starts last, after its consumers'


def test_launch_file_passive_realtime_with_duration(ament_prefix, monkeypatch):
    _, nodes = evaluate_launch_file(
        LAUNCH_FILE, monkeypatch, mode='passive', clock_mode='realtime', duration='3.0'
    )
    by = _by_executable(nodes)
    assert by['tdc_controller'].kwargs['parameters'][1] == {'enabled': False}  # realtime
    assert by['plant_sim'].kwargs['parameters'][1] == {'clock_mode': 'realtime', 'duration': 3.0}


def test_launch_file_rig_uses_the_sensor_bridge(ament_prefix, monkeypatch):
    _, nodes = evaluate_launch_file(LAUNCH_FILE, monkeypatch, rig='true')
    by = _by_executable(nodes)
    assert 'plant_sim' not in by
    bridge = by['sensor_bridge']
    assert bridge.kwargs['package'] == 'pneutdc_plant'
    assert isinstance(bridge.kwargs.get('on_exit'), FakeShutdown)


def test_launch_file_record_adds_the_recorder_and_namespace_reaches_all(
    ament_prefix, monkeypatch, tmp_path
):
    bag = str(tmp_path / 'bag')
    _, nodes = evaluate_launch_file(
        LAUNCH_FILE, monkeypatch, record=bag, namespace='/lab1', storage='sqlite3'
    )
    by = _by_executable(nodes)
    rec = by['recorder']
    assert rec.kwargs['package'] == 'pneutdc_analysis'
    assert rec.kwargs['parameters'][1] == {'path': bag, 'storage': 'sqlite3'}
    assert nodes[0] is rec, 'the recorder starts first so it sees the first sample'
    assert {n.kwargs.get('namespace') for n in nodes} == {'lab1'}


def test_launch_file_params_file_argument_and_choices(ament_prefix, monkeypatch):
    _, nodes = evaluate_launch_file(LAUNCH_FILE, monkeypatch, params_file='/etc/lab.yaml')
    assert {n.kwargs['parameters'][0] for n in nodes} == {'/etc/lab.yaml'}
    with pytest.raises(ValueError, match='mode:=fast'):
        evaluate_launch_file(LAUNCH_FILE, monkeypatch, mode='fast')
    with pytest.raises(ValueError, match='clock_mode:=sim'):
        evaluate_launch_file(LAUNCH_FILE, monkeypatch, clock_mode='sim')


def test_launch_stand_ins_take_exactly_the_real_constructor_arguments():
    # Catches a stand-in that accepts anything: each refusal below is one the real API makes.
    FakeNode(
        executable='x',
        package='p',
        name='n',
        namespace='ns',
        parameters=[],
        output='screen',
        additional_env={},
        on_exit=[],
        respawn=True,
        respawn_max_retries=2,
        condition=None,
    )
    with pytest.raises(TypeError):
        FakeNode(package='p')  # executable is required (launch_ros 0.12.0)
    with pytest.raises(TypeError):
        FakeNode(executable='x', node_name='n')  # removed in launch_ros 0.12.0
    with pytest.raises(TypeError):
        FakeNode(executable='x', cmd=['y'])  # the Node builds cmd itself
    with pytest.raises(TypeError):
        FakeNode('p', 'x')  # keyword-only
    with pytest.raises(TypeError):
        FakeNode(executable='x', parameters={'a': 1})  # parameters must be a list
    with pytest.raises(TypeError):
        FakeDeclareLaunchArgument('mode', 'active')  # default_value is keyword-only
    with pytest.raises(TypeError):
        FakeDeclareLaunchArgument(default_value='active')  # the name is required
    with pytest.raises(RuntimeError):
        FakeDeclareLaunchArgument('mode', default_value='fast', choices=['a', 'b'])
    with pytest.raises(RuntimeError):
        FakeDeclareLaunchArgument('mode', default_value='a', choices=[])
    with pytest.raises(TypeError):
        FakeOpaqueFunction(lambda context: [])  # function is keyword-only
    with pytest.raises(TypeError):
        FakeOpaqueFunction(function='launch_setup')  # not callable
    with pytest.raises(TypeError):
        FakeShutdown('the plant finished')  # reason is keyword-only
    with pytest.raises(TypeError):
        FakeLaunchDescription([], [])


@pytest.mark.parametrize(
    ('old', 'new'),
    [
        ("'name': executable,", "'node_name': executable,"),  # a pre-Foxy keyword
        ('Shutdown(reason=', 'Shutdown(message='),  # a keyword Shutdown does not have
        ('OpaqueFunction(function=launch_setup)', 'OpaqueFunction(launch_setup)'),
    ],
)
def test_a_launch_file_that_calls_the_api_wrongly_is_refused(
    ament_prefix, monkeypatch, tmp_path, old, new
):
    # Catches the launch file drifting from the real launch / launch_ros API.
    text = LAUNCH_FILE.read_text()
    assert old in text
    broken = tmp_path / 'broken.launch.py'
    broken.write_text(text.replace(old, new))
    with pytest.raises(TypeError):
        evaluate_launch_file(broken, monkeypatch)


def test_node_processes_get_a_single_threaded_blas(monkeypatch):
    """A BLAS worker pool under SCHED_FIFO livelocks (measured: two realtime plants at
    SCHED_FIFO 50 on two CPUs hung at 100 % CPU); the launcher's environment gives every node
    process one BLAS thread, and numpy imported under it starts no worker thread."""
    from pneutdc_bringup.launcher import graph_environment

    monkeypatch.delenv('OPENBLAS_NUM_THREADS', raising=False)
    env = graph_environment(None)
    assert env['OPENBLAS_NUM_THREADS'] == env['OMP_NUM_THREADS'] == '1'
    code = 'import os, numpy, scipy.linalg; print(len(os.listdir("/proc/self/task")))'
    threads = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True
    )
    assert int(threads.stdout) == 1
    monkeypatch.setenv('OPENBLAS_NUM_THREADS', '2')
    assert graph_environment(None)['OPENBLAS_NUM_THREADS'] == '2', 'an explicit choice stays'
