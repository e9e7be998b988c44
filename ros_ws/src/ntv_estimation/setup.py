"""Packaging of ntv_estimation (ament_python; built by colcon, see tools/build_ws.sh)."""
from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'ntv_estimation'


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
    description='Ground force estimation from two IMUs and the tilt potentiometer, and its ROS 2 node.',
    license='Apache-2.0',
    entry_points={
        # The modules may not exist yet: a console script only imports at run time.
        'console_scripts': [
            'estimator_node = ntv_estimation.estimator_node:main',
        ],
    },
)
