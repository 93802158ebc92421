"""ament_python package `navhd_sim`: the micro:bot simulator (ROS-free) and its ROS 2 node."""
from setuptools import find_packages, setup

PACKAGE = "navhd_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="NavHD developers",
    maintainer_email="navhd@example.org",
    description="Differential-drive micro:bot simulator: ultrasound sensors, chasing obstacles.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "sim_node = navhd_sim.sim_node:main",
        ],
    },
)
