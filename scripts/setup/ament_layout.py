"""Lay out the venv as an ament prefix, so that `ros2 run PKG EXE` look-ups work without the CLI.

`ros2 run` finds an executable as `ament_index_python.get_package_prefix(PKG)/lib/PKG/EXE`. An
editable pip install puts console scripts in `<venv>/bin` and skips setup.py's data_files, so this
writes what colcon would have: the `share/ament_index/resource_index/packages/PKG` marker,
`share/PKG/package.xml`, and `lib/PKG/EXE` for each console script the package declares (a symlink
to the script pip made in `bin/`). Idempotent.
"""

from __future__ import annotations

import shutil
import sys
from importlib.metadata import distribution
from pathlib import Path

# ament package name -> its source folder (holding package.xml) in this repo
PACKAGES = {"navhd": "src", "navhd_sim": "sim_node", "navhd_bringup": "bringup"}


def lay_out(prefix: Path, repo: Path) -> list[Path]:
    made = []
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    for pkg, folder in PACKAGES.items():
        (index / pkg).touch()
        share = prefix / "share" / pkg
        share.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(repo / folder / "package.xml", share / "package.xml")
        for data in ("launch", "config", "sros2", "zenoh"):  # setup.py's share/PKG/ folders
            source, target = repo / folder / data, share / data
            if source.is_dir():
                if target.is_symlink() or target.is_file():
                    target.unlink()
                elif target.is_dir():
                    shutil.rmtree(target)
                target.symlink_to(source)
        lib = prefix / "lib" / pkg
        lib.mkdir(parents=True, exist_ok=True)
        scripts = distribution(pkg).entry_points.select(group="console_scripts")
        declared = {ep.name for ep in scripts}
        for old in lib.iterdir():  # an executable the package no longer declares
            if old.is_symlink() and old.name not in declared:
                old.unlink()
        for ep in scripts:
            script = prefix / "bin" / ep.name
            if not script.exists():
                raise SystemExit(f"{pkg}: console script {script} is missing; reinstall {folder}/")
            link = lib / ep.name
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(script)
            made.append(link)
    return made


if __name__ == "__main__":
    links = lay_out(Path(sys.prefix), Path(sys.argv[1]).resolve())
    print(f"ament index: {len(links)} executable(s) under {sys.prefix}/lib/<pkg>/")
