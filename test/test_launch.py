"""The launch files: arm2r.launch.py (one arm) and arm2r_multi.launch.py (N arms, one /clock).

launch and launch_ros are not on PyPI, so the files are executed against recording stand-ins
for them, with the real ament_index_python looking up a temporary install prefix built here
(arm2r with its share files and executables under lib/arm2r, as colcon installs it;
robot_state_publisher present or not). What is checked: robot_state_publisher started or not
for auto/true/false, every failure raised before any Node is made (nothing started, no
orphans), the wiring of each node, every parameter given to an arm2r node one that node
declares, and the two-arm graph (one clock, namespaces, frame prefixes).

When the real launch/launch_ros are importable (a ROS install), ``test_real_launch_*`` also
run the files through launch's LaunchService against stand-in executables that record how
they were started.
"""

from __future__ import annotations

import importlib
import importlib.util
import py_compile
import re
import shutil
import stat
import sys
import types
from pathlib import Path

import pytest
import yaml

from arm2r.ros import bringup
from arm2r.ros.common import RCLPY_PARAMETERS

REPO = Path(__file__).resolve().parents[1]
LAUNCH_DIR = REPO / 'launch'
SINGLE = 'arm2r.launch.py'
MULTI = 'arm2r_multi.launch.py'
ARM2R_NODES = {'dynamics', 'kinematics', 'torque_controller'}
RSP = 'robot_state_publisher'


def console_scripts() -> dict[str, str]:
    """setup.py's console scripts: executable name -> module."""
    text = (REPO / 'setup.py').read_text()
    return dict(re.findall(r"'(\w+) = (arm2r\.[\w.]+):main'", text))


# ----------------------------------------------------------------------------- install prefix

def add_package(prefix: Path, package: str, executables: list[str]) -> None:
    """A package as colcon installs it: ament index marker, share/<pkg>, lib/<pkg>/<exe>."""
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True, exist_ok=True)
    (index / package).write_text('')
    (prefix / 'share' / package).mkdir(parents=True, exist_ok=True)
    lib = prefix / 'lib' / package
    lib.mkdir(parents=True, exist_ok=True)
    for exe in executables:
        # Records how it was started (for the real-launch tests), then exits.
        (lib / exe).write_text('#!/bin/sh\nprintf "%s\\n" "$0" "$@" > "$ARM2R_RECORD/$$"\n')
        (lib / exe).chmod(stat.S_IRWXU)


def add_arm2r(prefix: Path) -> Path:
    """arm2r installed in prefix (its share files copied from the repo); the share dir."""
    add_package(prefix, 'arm2r', sorted(console_scripts()))
    share = prefix / 'share' / 'arm2r'
    for sub, pattern in (('config', '*.yaml'), ('urdf', '*.urdf'), ('launch', '*.py')):
        (share / sub).mkdir()
        for path in (REPO / sub).glob(pattern):
            shutil.copy(path, share / sub / path.name)
    return share


@pytest.fixture
def prefix(tmp_path, monkeypatch) -> Path:
    """An install prefix with arm2r (no robot_state_publisher) on AMENT_PREFIX_PATH."""
    root = tmp_path / 'install'
    add_arm2r(root)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(root))
    return root


# ----------------------------------------------------------------------------- stand-ins

class Recorded:
    """A launch entity stand-in: keeps its constructor's arguments."""

    kind = ''
    made: list[Recorded] = []

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs
        Recorded.made.append(self)


def kind(name: str, **methods) -> type:
    return type(name, (Recorded,), {'kind': name, **methods})


def perform(self, context: dict) -> str:
    return context[self.args[0]]


STAND_INS = {
    'launch': {'LaunchDescription': kind('LaunchDescription')},
    'launch.actions': {'DeclareLaunchArgument': kind('DeclareLaunchArgument'),
                       'OpaqueFunction': kind('OpaqueFunction')},
    'launch.substitutions': {'LaunchConfiguration': kind('LaunchConfiguration',
                                                         perform=perform)},
    'launch_ros': {},
    'launch_ros.actions': {'Node': kind('Node')},
}


@pytest.fixture
def stand_ins(monkeypatch):
    """launch / launch_ros replaced by recording stand-ins; Recorded.made emptied."""
    for name, attributes in STAND_INS.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setattr(Recorded, 'made', [])


def load(share: Path, file: str) -> types.ModuleType:
    """The launch file as ros2 launch loads it: a module from its installed path."""
    spec = importlib.util.spec_from_file_location(file.replace('.', '_'),
                                                  share / 'launch' / file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def nodes_made() -> list[Recorded]:
    return [e for e in Recorded.made if e.kind == 'Node']


def run(prefix: Path, file: str, **arguments: str) -> list[Recorded]:
    """generate_launch_description, then its OpaqueFunction in a context of the declared
    arguments (defaults overridden by ``arguments``, each one that the file declares, and in
    its choices, as launch checks); the Node entities returned."""
    module = load(prefix / 'share' / 'arm2r', file)
    entities = module.generate_launch_description().args[0]
    assert not [e for e in entities if e.kind == 'Node'], 'nodes outside the checks'
    declared = {e.args[0]: e.kwargs for e in entities if e.kind == 'DeclareLaunchArgument'}
    assert set(arguments) <= set(declared), set(arguments) - set(declared)
    context = {name: kw['default_value'] for name, kw in declared.items()}
    context.update(arguments)
    for name, value in context.items():
        assert value in declared[name].get('choices', [value]), (name, value)
    (setup,) = [e for e in entities if e.kind == 'OpaqueFunction']
    nodes = setup.kwargs['function'](context)
    assert all(n.kind == 'Node' for n in nodes)
    assert nodes == nodes_made()  # every Node made is returned: none started outside
    return nodes


def by_name(nodes: list[Recorded]) -> dict[tuple[str, str], dict]:
    """(namespace, name) -> the Node's keyword arguments; each pair once."""
    table = {(n.kwargs['namespace'], n.kwargs['name']): n.kwargs for n in nodes}
    assert len(table) == len(nodes), 'two nodes with the same name in one namespace'
    return table


# ----------------------------------------------------------------------------- the checks

def test_launch_files_compile(tmp_path):
    for file in (SINGLE, MULTI):
        py_compile.compile(str(LAUNCH_DIR / file), doraise=True,
                           cfile=str(tmp_path / f'{file}.pyc'))


def test_setup_installs_both_launch_files():
    text = (REPO / 'setup.py').read_text()
    assert "glob('launch/*.py')" in text
    assert {p.name for p in LAUNCH_DIR.glob('*.py')} >= {SINGLE, MULTI}


def declared_names(executable: str) -> set[str]:
    """The parameters the node started by ``executable`` declares (its module's list)."""
    module = importlib.import_module(console_scripts()[executable])
    return {spec.name for spec in module.ALL_PARAMETERS} | set(RCLPY_PARAMETERS)


def yaml_names(params_file: str, namespace: str, name: str) -> set[str]:
    """Parameter names the params file gives node ``/namespace/name`` (rcl's section keys:
    '/**', '/**/name', 'name' at the root, '/namespace/name')."""
    full = '/' + '/'.join(filter(None, [namespace, name]))
    keys = {'/**', f'/**/{name}', full} | ({name} if not namespace else set())
    data = yaml.safe_load(Path(params_file).read_text())
    return {param for key, section in data.items() if key in keys
            for param in (section['ros__parameters'] or {})}


def check_arm2r_node(kwargs: dict, namespace: str, share: Path) -> dict:
    """One arm2r node's wiring; its parameter overrides returned."""
    assert kwargs['package'] == 'arm2r' and kwargs['namespace'] == namespace
    module = console_scripts()[kwargs['executable']]  # an installed console script
    assert (REPO / (module.replace('.', '/') + '.py')).is_file()
    params_file, overrides = kwargs['parameters']
    assert Path(params_file) == share / 'config' / 'arm2r.yaml'
    name = kwargs['name']
    given = set(overrides) | yaml_names(params_file, namespace, name)
    assert 'l1' in given and 'use_sim_time' in given  # the YAML sections were found
    unknown = given - declared_names(kwargs['executable'])
    assert not unknown, f'{name}: parameters it does not declare: {sorted(unknown)}'
    assert overrides['use_sim_time'] is (name != 'dynamics')
    return overrides


def check_arm(table: dict, namespace: str, share: Path, *, clock: bool, lockstep: bool = False,
              rsp: bool) -> None:
    """The nodes of one arm in ``namespace``: arm2r's three, robot_state_publisher iff rsp."""
    names = {name for ns, name in table if ns == namespace}
    assert names == ARM2R_NODES | ({RSP} if rsp else set())
    dynamics = check_arm2r_node(table[namespace, 'dynamics'], namespace, share)
    assert dynamics['publish_clock'] is clock and dynamics['lockstep'] is lockstep
    prefix = f'{namespace}/' if namespace else ''
    kinematics = check_arm2r_node(table[namespace, 'kinematics'], namespace, share)
    assert kinematics['frame_prefix'] == prefix
    controller = table[namespace, 'torque_controller']
    overrides = check_arm2r_node(controller, namespace, share)
    assert overrides['mode'] == 'joint' and overrides['frame_prefix'] == prefix
    remap_from, remap_to = bringup.IK_TO_CONTROLLER.split(':=')
    assert controller['remappings'] == [(remap_from, remap_to)]
    assert not remap_to.startswith('/')  # stays inside the arm's namespace
    if rsp:
        state_publisher = table[namespace, RSP]
        assert state_publisher['package'] == state_publisher['executable'] == RSP
        (params,) = state_publisher['parameters']
        assert params == {
            'robot_description': (REPO / 'urdf' / 'arm2r.urdf').read_text(),
            'use_sim_time': True,
            'frame_prefix': prefix}
        # robot_description has one publisher, the dynamics node (the live model): rsp's
        # start-up copy is remapped aside (a relative name: it stays in the arm's namespace)
        assert state_publisher['remappings'] == [
            ('robot_description', 'robot_state_publisher/robot_description')]


def test_single_arm_auto_without_rsp(prefix, stand_ins):
    table = by_name(run(prefix, SINGLE))
    check_arm(table, '', prefix / 'share' / 'arm2r', clock=True, rsp=False)


def test_single_arm_auto_with_rsp(prefix, stand_ins):
    add_package(prefix, RSP, [RSP])
    table = by_name(run(prefix, SINGLE))
    check_arm(table, '', prefix / 'share' / 'arm2r', clock=True, rsp=True)


@pytest.mark.parametrize('choice', ['true', 'false'])
def test_single_arm_true_false_with_rsp(prefix, stand_ins, choice):
    add_package(prefix, RSP, [RSP])
    table = by_name(run(prefix, SINGLE, use_robot_state_publisher=choice))
    check_arm(table, '', prefix / 'share' / 'arm2r', clock=True, rsp=choice == 'true')


def test_single_arm_false_without_rsp(prefix, stand_ins):
    table = by_name(run(prefix, SINGLE, use_robot_state_publisher='false'))
    check_arm(table, '', prefix / 'share' / 'arm2r', clock=True, rsp=False)


def test_single_arm_arguments(prefix, stand_ins):
    add_package(prefix, RSP, [RSP])
    table = by_name(run(prefix, SINGLE, namespace='/left_arm/', lockstep='true',
                        publish_clock='false'))
    check_arm(table, 'left_arm', prefix / 'share' / 'arm2r', clock=False, lockstep=True,
              rsp=True)


def failure(prefix: Path, file: str, **arguments: str) -> str:
    """The launch's error message; asserts no Node was made before it was raised."""
    with pytest.raises(RuntimeError) as error:
        run(prefix, file, **arguments)
    assert type(error.value).__name__ == 'LaunchSetupError'
    assert nodes_made() == []
    message = str(error.value)
    assert '\n' not in message and len(message) < 300
    return message


@pytest.mark.parametrize('file', [SINGLE, MULTI])
def test_rsp_true_but_missing_starts_nothing(prefix, stand_ins, file):
    message = failure(prefix, file, use_robot_state_publisher='true')
    assert f"package '{RSP}' not found" in message and 'use_robot_state_publisher' in message


@pytest.mark.parametrize('file', [SINGLE, MULTI])
def test_rsp_without_its_executable_starts_nothing(prefix, stand_ins, file):
    add_package(prefix, RSP, [])  # found in the index, executable missing: a broken install
    assert f"'{RSP}' has no executable '{RSP}'" in failure(prefix, file)


@pytest.mark.parametrize('file', [SINGLE, MULTI])
def test_arm2r_missing_starts_nothing(tmp_path, prefix, stand_ins, monkeypatch, file):
    add_package(tmp_path / 'other', RSP, [RSP])
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'other'))  # arm2r not on it
    module = load(prefix / 'share' / 'arm2r', file)  # (loaded by path, as `ros2 launch F`)
    entities = module.generate_launch_description().args[0]
    (setup,) = [e for e in entities if e.kind == 'OpaqueFunction']
    context = {e.args[0]: e.kwargs['default_value'] for e in entities
               if e.kind == 'DeclareLaunchArgument'}
    with pytest.raises(RuntimeError, match="package 'arm2r' not found"):
        setup.kwargs['function'](context)
    assert nodes_made() == []


@pytest.mark.parametrize('file', [SINGLE, MULTI])
@pytest.mark.parametrize('exe', ['dynamics_node', 'kinematics_node', 'torque_controller_node'])
def test_arm2r_executable_missing_starts_nothing(prefix, stand_ins, file, exe):
    (prefix / 'lib' / 'arm2r' / exe).unlink()
    assert f"'arm2r' has no executable '{exe}'" in failure(prefix, file)


@pytest.mark.parametrize('missing', ['config/arm2r.yaml', 'urdf/arm2r.urdf'])
def test_arm2r_file_missing_starts_nothing(prefix, stand_ins, missing):
    (prefix / 'share' / 'arm2r' / missing).unlink()
    assert missing in failure(prefix, SINGLE)


@pytest.mark.parametrize(('arguments', 'reason'), [
    ({'lockstep': 'yes'}, "lockstep:='yes' must be true or false"),
    ({'publish_clock': ''}, 'publish_clock'),
    ({'namespace': '1arm'}, 'is not a ROS namespace'),
    ({'namespace': 'left arm'}, 'is not a ROS namespace'),
    ({'namespace': 'a//b'}, 'is not a ROS namespace'),
])
def test_single_arm_bad_arguments_start_nothing(prefix, stand_ins, arguments, reason):
    assert reason in failure(prefix, SINGLE, **arguments)


def test_use_rsp_choice_checked_by_the_file_too(prefix, stand_ins):
    """launch checks `choices`; the file's own check covers a caller that bypasses it."""
    module = load(prefix / 'share' / 'arm2r', SINGLE)
    with pytest.raises(RuntimeError, match='must be one of auto, true, false'):
        module.use_rsp('yes')


# ----------------------------------------------------------------------------- many arms

@pytest.mark.parametrize('rsp', [True, False])
def test_two_arms_one_clock(prefix, stand_ins, rsp):
    if rsp:
        add_package(prefix, RSP, [RSP])
    nodes = run(prefix, MULTI)
    table = by_name(nodes)
    assert {ns for ns, _ in table} == {'left_arm', 'right_arm'}
    clocks = [kw['namespace'] for kw in table.values()
              if kw['name'] == 'dynamics' and kw['parameters'][1]['publish_clock']]
    assert clocks == ['left_arm']  # exactly one, the first arm named
    share = prefix / 'share' / 'arm2r'
    check_arm(table, 'left_arm', share, clock=True, rsp=rsp)
    check_arm(table, 'right_arm', share, clock=False, rsp=rsp)
    assert len(nodes) == 2 * (3 + rsp)


def test_three_arms_clock_is_the_first_named(prefix, stand_ins):
    add_package(prefix, RSP, [RSP])
    table = by_name(run(prefix, MULTI, arms='c, a/x ,b', use_robot_state_publisher='true'))
    share = prefix / 'share' / 'arm2r'
    for namespace, clock in (('c', True), ('a/x', False), ('b', False)):
        check_arm(table, namespace, share, clock=clock, rsp=True)
    assert table['a/x', RSP]['parameters'][0]['frame_prefix'] == 'a/x/'


def test_multi_arm_false_skips_rsp(prefix, stand_ins):
    add_package(prefix, RSP, [RSP])
    table = by_name(run(prefix, MULTI, use_robot_state_publisher='false'))
    assert RSP not in {name for _, name in table}


@pytest.mark.parametrize(('arms', 'reason'), [
    ('left_arm,left_arm', 'named twice: left_arm'),
    ('left_arm,/left_arm/', 'named twice: left_arm'),
    ('left_arm,', 'every arm needs a non-empty name'),
    ('', 'every arm needs a non-empty name'),
    ('left_arm,9', 'is not a ROS namespace'),
    (','.join(f'arm{i}' for i in range(17)), 'at most 16'),
])
def test_multi_arm_bad_arms_start_nothing(prefix, stand_ins, arms, reason):
    assert reason in failure(prefix, MULTI, arms=arms)


# ----------------------------------------------------------------------------- real launch

def real_launch(prefix: Path, record: Path, file: str, *arguments: str) -> int:
    """`ros2 launch` of an installed file (what ros2launch does), with real launch; the
    stand-in executables write their argv into ``record`` (ARM2R_RECORD)."""
    pytest.importorskip('launch_ros')  # (a bare `import launch` finds the repo's launch/)
    launch = pytest.importorskip('launch')
    record.mkdir()
    service = launch.LaunchService(argv=list(arguments))
    service.include_launch_description(launch.LaunchDescription([
        launch.actions.IncludeLaunchDescription(
            launch.launch_description_sources.AnyLaunchDescriptionSource(
                str(prefix / 'share' / 'arm2r' / 'launch' / file)),
            launch_arguments=[a.split(':=', 1) for a in arguments])]))
    return service.run()


def started(record: Path) -> list[list[str]]:
    """The argv of every stand-in executable that was started."""
    return [p.read_text().split('\n')[:-1] for p in sorted(record.iterdir())]


@pytest.mark.parametrize('file', [SINGLE, MULTI])
def test_real_launch_rsp_true_missing_starts_nothing(prefix, tmp_path, monkeypatch, file):
    record = tmp_path / 'record'
    monkeypatch.setenv('ARM2R_RECORD', str(record))
    assert real_launch(prefix, record, file, 'use_robot_state_publisher:=true') == 1
    assert started(record) == []


def test_real_launch_two_arms(prefix, tmp_path, monkeypatch):
    add_package(prefix, RSP, [RSP])
    record = tmp_path / 'record'
    monkeypatch.setenv('ARM2R_RECORD', str(record))
    assert real_launch(prefix, record, MULTI) == 0
    runs = started(record)
    assert len(runs) == 8
    clocks, prefixes = [], {}
    for argv in runs:
        namespace = next(a.split(':=')[1] for a in argv if a.startswith('__ns:='))
        name = next(a.split(':=')[1] for a in argv if a.startswith('__node:='))
        params = {}
        for i, arg in enumerate(argv):
            if arg == '--params-file':
                data = yaml.safe_load(Path(argv[i + 1]).read_text())
                for section in data.values():
                    params.update(section['ros__parameters'] or {})
        if name == 'dynamics' and params['publish_clock']:
            clocks.append(namespace)
        if name in (RSP, 'kinematics', 'torque_controller'):
            prefixes[namespace, name] = params['frame_prefix']
    assert clocks == ['/left_arm']
    assert prefixes == {(f'/{arm}', name): f'{arm}/' for arm in ('left_arm', 'right_arm')
                        for name in (RSP, 'kinematics', 'torque_controller')}


def test_real_launch_single_arm_auto_without_rsp(prefix, tmp_path, monkeypatch):
    record = tmp_path / 'record'
    monkeypatch.setenv('ARM2R_RECORD', str(record))
    assert real_launch(prefix, record, SINGLE, 'namespace:=left_arm') == 0
    runs = started(record)
    assert sorted(Path(argv[0]).name for argv in runs) == sorted(
        ['dynamics_node', 'kinematics_node', 'torque_controller_node'])
    for argv in runs:
        assert '__ns:=/left_arm' in argv
