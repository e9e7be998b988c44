"""Packaging of ntv_tools (ament_python; built by colcon, see tools/build_ws.sh)."""
from glob import glob
import os
import shutil

from setuptools import find_packages, setup
from setuptools.command.install_scripts import install_scripts

package_name = 'ntv_tools'


def share_yaml(subdir):
    """Install <subdir>/*.yaml of the package root to share/<pkg>/<subdir>/, if any."""
    files = sorted(glob(os.path.join(subdir, '*.yaml')))
    return [(os.path.join('share', package_name, subdir), files)] if files else []


def package_data_files():
    """Data files inside the Python package (e.g. vehicle tables), for importlib.resources."""
    patterns = ('*.yaml', '*.json', '*.csv')
    found = []
    for pattern in patterns:
        found += glob(os.path.join(package_name, '**', pattern), recursive=True)
    return sorted(os.path.relpath(f, package_name) for f in found)


class InstallScriptsAlsoToBin(install_scripts):
    """Install console scripts as usual, and also copy `ntv` to <prefix>/bin/.

    Why: setup.cfg sends every executable to lib/ntv_tools/ (so that
    `ros2 run ntv_tools ntv` works), which is not on PATH. colcon adds <prefix>/bin to
    PATH when that directory holds a file, so this copy, which keeps the shebang of the
    interpreter that ran the install (the venv's python here, /usr/bin/python3 on a ROS
    install), makes `ntv` a plain command after `source install/setup.bash`.
    """

    on_path = ('ntv',)

    def run(self):
        super().run()
        install = self.get_finalized_command('install')
        bin_dir = os.path.join(install.install_base, 'bin')
        for name in self.on_path:
            src = os.path.join(self.install_dir, name)
            if not os.path.exists(src):
                raise FileNotFoundError(
                    f'console script {name!r} was not generated in {self.install_dir}')
            os.makedirs(bin_dir, exist_ok=True)
            dst = os.path.join(bin_dir, name)
            shutil.copy2(src, dst)
            # Recorded so that colcon's re-install removes the file as well.
            self.outfiles.append(dst)


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: package_data_files()},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *share_yaml('config'),
        *share_yaml('data'),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='NTV stack maintainers',
    maintainer_email='maintainers@ntv-stack.org',
    description='The ntv command line and the bag recorder and player nodes.',
    license='Apache-2.0',
    entry_points={
        # The modules may not exist yet: a console script only imports at run time.
        'console_scripts': [
            'bag_recorder = ntv_tools.bag_recorder_node:main',
            'bag_player = ntv_tools.bag_player_node:main',
            'ntv = ntv_tools.cli:main',
        ],
    },
    cmdclass={'install_scripts': InstallScriptsAlsoToBin},
)
