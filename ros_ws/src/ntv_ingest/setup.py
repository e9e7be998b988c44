"""Packaging of ntv_ingest: the metadata is in setup.cfg (ament_python, built by colcon)."""
from setuptools import setup

setup()
