"""Packaging of ntv_bringup: the metadata is in setup.cfg (ament_python, built by colcon)."""
from setuptools import setup

setup()
