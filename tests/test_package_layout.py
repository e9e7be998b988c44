"""Install layout of every ament_python package, as `ros2 run <pkg> <exe>` and the ament index
rely on it."""
import configparser
import os
from pathlib import Path

from catkin_pkg.package import parse_package
import pytest

SRC_ROOT = Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
# The executables each package promises (setup.cfg entry_points, README, launch files).
EXECUTABLES = {
    'ntv_bag': ['bag_recorder', 'bag_player'],
    'ntv_bringup': [],
    'ntv_control': ['tilt_controller_node'],
    'ntv_estimation': ['estimator_node'],
    'ntv_gap': [],
    'ntv_ingest': [],
    'ntv_sim': ['sim_node'],
    'ntv_tools': ['ntv'],
}
PACKAGE_EXES = [(pkg, exe) for pkg, exes in EXECUTABLES.items() for exe in exes]


def test_every_package_is_listed():
    assert set(EXECUTABLES) == {p.name for p in SRC_ROOT.iterdir() if (p / 'setup.py').is_file()}


def _prefix(pkg: str) -> Path:
    """Install prefix of pkg: from the ament index when sourced, else this checkout's."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
        return Path(get_package_prefix(pkg))
    except (ImportError, PackageNotFoundError):
        prefix = SRC_ROOT.parent / 'install' / pkg
        if not prefix.is_dir():
            pytest.fail(f'{pkg} is not installed (no {prefix}): run make setup', pytrace=False)
        return prefix


def _declared_console_scripts(pkg: str, prefix: Path) -> set[str]:
    """Console scripts as setuptools recorded them at install time (entry_points.txt)."""
    found = list(prefix.glob(f'lib/python3*/site-packages/{pkg}-*.egg-info/entry_points.txt'))
    assert len(found) <= 1, f'expected one entry_points.txt under {prefix}, found {found}'
    if not found:                   # setuptools writes none for a package without scripts
        return set()
    parser = configparser.ConfigParser()
    parser.read(found[0])
    return set(parser['console_scripts']) if parser.has_section('console_scripts') else set()


@pytest.mark.parametrize('pkg', EXECUTABLES)
def test_declared_executables_match(pkg):
    assert _declared_console_scripts(pkg, _prefix(pkg)) == set(EXECUTABLES[pkg])


@pytest.mark.parametrize('pkg, exe', PACKAGE_EXES)
def test_executable_in_lib_pkg(pkg, exe):
    path = _prefix(pkg) / 'lib' / pkg / exe
    assert path.is_file(), f'{path} missing'
    assert os.access(path, os.X_OK)
    # The shebang interpreter must exist: it is what runs the node without a venv.
    first = path.read_text().splitlines()[0]
    assert first.startswith('#!')
    interpreter = first[2:].split()[0]
    assert os.access(interpreter, os.X_OK), f'{path}: interpreter {interpreter} not executable'


@pytest.mark.parametrize('pkg', EXECUTABLES)
def test_package_xml_format_3(pkg):
    # parse_package also validates (e.g. the maintainer e-mail that catkin_pkg checks).
    package = parse_package(str(SRC_ROOT / pkg / 'package.xml'))
    assert package.package_format == 3
    assert package.name == pkg
    assert package.get_build_type() == 'ament_python'


@pytest.mark.parametrize('pkg', EXECUTABLES)
def test_ament_index_and_share(pkg):
    prefix = _prefix(pkg)
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
    assert (prefix / 'share' / pkg / 'package.xml').is_file()
    for subdir in ('config', 'data'):
        for src in sorted((SRC_ROOT / pkg / subdir).glob('*.yaml')):
            assert (prefix / 'share' / pkg / subdir / src.name).is_file(), src


def test_ntv_on_path_dir():
    """`ntv` also sits in <prefix>/bin, which colcon's PATH hook adds after sourcing."""
    prefix = _prefix('ntv_tools')
    on_path = prefix / 'bin' / 'ntv'
    assert on_path.is_file() and os.access(on_path, os.X_OK)
    assert on_path.read_bytes() == (prefix / 'lib' / 'ntv_tools' / 'ntv').read_bytes()
