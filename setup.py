"""ament_python package definition: `colcon build` and `pip install -e .` both use it."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "jointctl_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="jointctl_ros developers",
    maintainer_email="jointctl-ros@example.org",
    description="Model-based joint-space torque control (PD+gravity, inverse dynamics, "
    "impedance) for ROS 2 arms, with a PyBullet bridge.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller = jointctl_ros.controller_node:main",
            "sim_bridge = sim_bridge.node:main",
            "bringup = jointctl_ros.tools.bringup:main",
            "dashboard = jointctl_ros.dashboard.node:main",
            "jointctl-experiment = jointctl_ros.experiments.cli:main",
            "jointctl-core-demo = jointctl_ros.tools.core_demo:main",
        ],
    },
)
