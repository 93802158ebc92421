"""Executables are found the way `ros2 run PKG EXE` finds them: ament prefix + lib/PKG/EXE."""

from __future__ import annotations

import os
import subprocess
from importlib.metadata import distribution
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

PACKAGES = ("navhd", "navhd_sim", "navhd_bringup")


def ros2_run_path(package: str, executable: str) -> Path:
    """What `ros2 run` resolves (ros2run.api.get_executable_path, without the CLI)."""
    return Path(get_package_prefix(package)) / "lib" / package / executable


@pytest.mark.parametrize("package", PACKAGES)
def test_every_console_script_is_where_ros2_run_looks(package):
    scripts = [
        ep.name for ep in distribution(package).entry_points.select(group="console_scripts")
    ]
    assert scripts, f"{package} declares no executables"
    for exe in scripts:
        path = ros2_run_path(package, exe)
        assert path.exists(), f"ros2 run {package} {exe}: {path} missing"
        assert os.access(path, os.X_OK), f"{path} is not executable"
    share = Path(get_package_share_directory(package))
    assert (share / "package.xml").read_text().count(f"<name>{package}</name>") == 1


def test_navhd_msgs_is_in_the_index():
    share = Path(get_package_share_directory("navhd_msgs"))
    assert (share / "msg" / "RangeArray.msg").is_file()


def test_navhd_cli_runs_from_its_ros2_run_path():
    out = subprocess.run(
        [str(ros2_run_path("navhd_bringup", "navhd")), "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert "train" in out.stdout and "export" in out.stdout
