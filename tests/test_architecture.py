"""The architecture as a test: the import graph computed from the sources.

* no cycle between packages nor between modules (ARCHITECTURE.md draws the one-way paths);
* each package.xml lists exactly the packages its modules import (ROS packages and
  rosdep keys as ``exec_depend``; pip-only modules named in its pip-only comment);
* rclpy only in node modules, the CLI glue and tests (STYLE.md: core apart from the node).
"""
import ast
from pathlib import Path
import re
import sys

from catkin_pkg.package import parse_package
import pytest

SRC = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'setup.py').is_file())

# Modules with a rosdep key of their own (package.xml exec_depend).
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
          'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm'}
# Modules installed by pip only (no rosdep key): package.xml names them in a comment.
PIP_ONLY = {'numba', 'llvmlite', 'rosbags', 'mcap', 'mcap_ros2', 'filterpy', 'control', 'ruamel',
            'mujoco', 'distributed'}
ROS = {'rclpy', 'rcl_interfaces', 'sensor_msgs', 'nav_msgs', 'diagnostic_msgs',
       'rosgraph_msgs', 'geometry_msgs', 'std_msgs', 'builtin_interfaces', 'tf2_msgs',
       'visualization_msgs', 'ament_index_python', 'ntv_msgs'}
# Dependencies that are data, not imports, with the reason.
DATA_DEPENDS = {
    # the bag layer registers ntv_msgs' .msg definitions from its share/ directory
    'ntv_bag': {'ntv_msgs'},
    # the launch files (not modules) import launch, launch_ros and start these executables
    'ntv_bringup': {'launch', 'launch_ros', 'ntv_bag', 'ntv_control', 'ntv_estimation',
                    'ntv_sim', 'ntv_tools'},
}
# Where rclpy may be imported: the nodes and the glue that starts them.
RCLPY_ALLOWED = re.compile(r'(_node|node_main)\.py$')


def _modules(pkg: str) -> dict[str, Path]:
    root = SRC / pkg / pkg
    out = {}
    for path in sorted(root.rglob('*.py')):
        rel = path.relative_to(SRC / pkg).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out['.'.join(parts)] = path
    return out


ALL_MODULES = {name: path for pkg in PACKAGES for name, path in _modules(pkg).items()}


def _imports(module: str, path: Path) -> set[str]:
    """Every module imported anywhere in the file (also inside functions)."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == '__init__.py' else module.rpartition('.')[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                up = package.split('.')
                up = up[:len(up) - node.level + 1]
                base = '.'.join(up + ([base] if base else []))
            found.add(base)
            # `from pkg import mod` imports the module pkg.mod when it is one
            found.update(f'{base}.{a.name}' for a in node.names
                         if f'{base}.{a.name}' in ALL_MODULES)
    return found


IMPORTS = {name: _imports(name, path) for name, path in ALL_MODULES.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph, or None (iterative DFS, colours)."""
    colour = dict.fromkeys(graph, 0)
    for start in graph:
        if colour[start]:
            continue
        stack = [(start, iter(sorted(graph[start])))]
        path = [start]
        colour[start] = 1
        while stack:
            node, children = stack[-1]
            for child in children:
                if colour.get(child) == 1:
                    return path[path.index(child):] + [child]
                if colour.get(child) == 0:
                    colour[child] = 1
                    path.append(child)
                    stack.append((child, iter(sorted(graph[child]))))
                    break
            else:
                colour[node] = 2
                path.pop()
                stack.pop()
    return None


def _module_graph() -> dict[str, set[str]]:
    graph = {}
    for name, imported in IMPORTS.items():
        # importing pkg.mod also runs pkg/__init__, which is a leaf here (docstrings only)
        graph[name] = {m for m in imported if m in ALL_MODULES and m != name}
    return graph


def _package_graph() -> dict[str, set[str]]:
    graph = {pkg: set() for pkg in PACKAGES}
    for name, imported in IMPORTS.items():
        pkg = name.split('.')[0]
        graph[pkg] |= {m.split('.')[0] for m in imported
                       if m.split('.')[0] in graph and m.split('.')[0] != pkg}
    return graph


def test_cycle_finder_finds_a_cycle():
    assert _cycle({'a': {'b'}, 'b': {'c'}, 'c': {'a'}}) == ['a', 'b', 'c', 'a']
    assert _cycle({'a': {'b'}, 'b': set(), 'c': {'a', 'b'}}) is None


def test_no_cycle_between_packages():
    assert _cycle(_package_graph()) is None


def test_no_cycle_between_modules():
    assert _cycle(_module_graph()) is None


def test_init_modules_import_nothing_of_the_project():
    """__init__ files are leaves: importing a module never pulls in its siblings."""
    for name, path in ALL_MODULES.items():
        if path.name == '__init__.py':
            assert not {m for m in IMPORTS[name] if m.split('.')[0] in PACKAGES}, name


@pytest.mark.parametrize('pkg', list(PACKAGES))
def test_package_xml_lists_exactly_its_imports(pkg):
    top = {m.split('.')[0] for name, imported in IMPORTS.items()
           if name.split('.')[0] == pkg for m in imported}
    top.discard(pkg)
    xml_path = SRC / pkg / 'package.xml'
    package = parse_package(str(xml_path))
    declared = {d.name for d in package.exec_depends}
    wanted = ({m for m in top if m in ROS or m in PACKAGES}
              | {ROSDEP[m] for m in top if m in ROSDEP} | DATA_DEPENDS.get(pkg, set()))
    assert declared == wanted, (f'{pkg}: missing {sorted(wanted - declared)}, '
                                f'not imported {sorted(declared - wanted)}')
    comment = ' '.join(re.findall(r'<!--(.*?)-->', xml_path.read_text(), re.S))
    named = {m for m in PIP_ONLY if re.search(rf'\b{m}\b', comment.replace('-', '_'))}
    assert named == {m for m in top if m in PIP_ONLY}, f'{pkg}: pip-only comment'
    unknown = {m for m in top if m not in ROS | set(PACKAGES) | set(ROSDEP) | PIP_ONLY
               and m not in sys.stdlib_module_names and m != '__future__'}
    assert not unknown, f'{pkg} imports {sorted(unknown)}: add them to this test'


def test_rclpy_only_in_nodes_and_cli_glue():
    users = {name for name, imported in IMPORTS.items()
             if any(m == 'rclpy' or m.startswith('rclpy.') for m in imported)}
    assert users, 'no node imports rclpy: the test reads the wrong tree'
    for name in sorted(users):
        assert RCLPY_ALLOWED.search(str(ALL_MODULES[name])), f'{name} imports rclpy'
