"""ament_python package `navhd_bringup`: launch files, parameters and the process runner."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "navhd_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*_launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/sros2", glob("sros2/*.xml")),
        (f"share/{PACKAGE}/zenoh", glob("zenoh/*.json5")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="NavHD developers",
    maintainer_email="navhd@example.org",
    description="Bring-up of the NavHD stack: sim, policy, learner and bridge.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "navhd = navhd_bringup.cli:main",
            "bringup = navhd_bringup.runner:main",
        ],
    },
)
