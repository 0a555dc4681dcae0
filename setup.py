"""ament_python package definition: `colcon build` and `pip install -e .` both use it."""

import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "jointctl_ros"
# Read, not imported: the build must not need the package's dependencies.
VERSION = re.search(
    r'^__version__ = "([^"]+)"', (Path(__file__).parent / PACKAGE / "__init__.py").read_text(), re.M
)[1]

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/robots", glob("config/robots/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="jointctl_ros developers",
    maintainer_email="jointctl-ros@example.org",
    description="Model-based joint-space torque control (PD+gravity, inverse dynamics, "
    "impedance) for ROS 2 arms, with a PyBullet bridge.",
    license="Apache-2.0",
    license_files=["LICENSE"],
    classifiers=[
        "License :: OSI Approved :: Apache Software License",
        "Programming Language :: Python :: 3.11",
        "Topic :: Scientific/Engineering",
    ],
    entry_points={
        "console_scripts": [
            "controller = jointctl_ros.controller_node:main",
            "sim_bridge = sim_bridge.node:main",
            "bringup = jointctl_ros.apps.bringup:main",
            "dashboard = jointctl_ros.dashboard.node:main",
            "jointctl-experiment = jointctl_ros.experiments.cli:main",
            "jointctl-core-demo = jointctl_ros.apps.core_demo:main",
        ],
    },
)
