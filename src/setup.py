"""ament_python package `navhd`: the ROS-free NavHD core and its ROS 2 nodes."""
from setuptools import find_packages, setup

PACKAGE = "navhd"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="NavHD developers",
    maintainer_email="navhd@example.org",
    description="Hyperdimensional-computing navigation policies, learners and ROS 2 nodes.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "policy_node = navhd.nodes.policy_node:main",
            "learner_node = navhd.nodes.learner_node:main",
            "bridge_node = navhd.nodes.bridge_node:main",
            "teleop_node = navhd.nodes.teleop_node:main",
            "demonstrator_node = navhd.nodes.demonstrator_node:main",
            "recorder_node = navhd.nodes.recorder_node:main",
            "viz_node = navhd.nodes.viz_node:main",
        ],
    },
)
