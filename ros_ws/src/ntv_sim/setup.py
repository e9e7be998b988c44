"""Packaging of ntv_sim: the metadata is in setup.cfg (ament_python, built by colcon)."""
from setuptools import setup

setup()
