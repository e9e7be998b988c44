"""Packaging of ntv_tools: the metadata is in setup.cfg; this adds the copy of `ntv` to bin/."""
import os
import shutil

from setuptools import setup
from setuptools.command.install_scripts import install_scripts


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


setup(cmdclass={'install_scripts': InstallScriptsAlsoToBin})
