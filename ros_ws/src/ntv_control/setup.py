"""Packaging of ntv_control: the metadata is in setup.cfg (ament_python, built by colcon)."""
from setuptools import setup

setup()
