"""Install layout of ntv_control: what `ros2 run ntv_control <exe>` and the ament index rely on."""
import configparser
import os
from pathlib import Path

from catkin_pkg.package import parse_package
import pytest

PKG = 'ntv_control'
SRC = Path(__file__).resolve().parents[1]
# The executables this package promises (setup.py entry_points, README, launch files).
EXECUTABLES = ['tilt_controller_node']


def _prefix() -> Path:
    """Install prefix of PKG: from the ament index when sourced, else this checkout's."""
    try:
        from ament_index_python.packages import get_package_prefix, PackageNotFoundError
        return Path(get_package_prefix(PKG))
    except (ImportError, PackageNotFoundError):
        prefix = SRC.parents[1] / 'install' / PKG
        if not prefix.is_dir():
            pytest.fail(f'{PKG} is not installed (no {prefix}): run make setup', pytrace=False)
        return prefix


def _declared_console_scripts(prefix: Path) -> set[str]:
    """Console scripts as setuptools recorded them at install time (entry_points.txt)."""
    found = list(prefix.glob(f'lib/python3*/site-packages/{PKG}-*.egg-info/entry_points.txt'))
    assert len(found) == 1, f'expected one entry_points.txt under {prefix}, found {found}'
    parser = configparser.ConfigParser()
    parser.read(found[0])
    return set(parser['console_scripts']) if parser.has_section('console_scripts') else set()


def test_declared_executables_match():
    assert _declared_console_scripts(_prefix()) == set(EXECUTABLES)


@pytest.mark.parametrize('exe', EXECUTABLES)
def test_executable_in_lib_pkg(exe):
    path = _prefix() / 'lib' / PKG / exe
    assert path.is_file(), f'{path} missing'
    assert os.access(path, os.X_OK)
    # The shebang interpreter must exist: it is what runs the node without a venv.
    first = path.read_text().splitlines()[0]
    assert first.startswith('#!')
    interpreter = first[2:].split()[0]
    assert os.access(interpreter, os.X_OK), f'{path}: interpreter {interpreter} not executable'


def test_package_xml_format_3():
    # parse_package also validates (e.g. the maintainer e-mail that catkin_pkg checks).
    package = parse_package(str(SRC / 'package.xml'))
    assert package.package_format == 3
    assert package.name == PKG
    assert package.get_build_type() == 'ament_python'
    deps = {d.name for d in package.exec_depends}
    assert {'rclpy', 'ntv_msgs'} <= deps


def test_ament_index_and_share():
    prefix = _prefix()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    assert (prefix / 'share' / PKG / 'package.xml').is_file()
    for subdir in ('config', 'data'):
        for src in sorted((SRC / subdir).glob('*.yaml')):
            assert (prefix / 'share' / PKG / subdir / src.name).is_file(), src
