"""Where the robot model and the maps are: ``models/`` at the top of a checkout, ``qlmujoco/models/`` installed.

The files live in the checkout's top-level ``models/`` folder, one folder per robot as in MuJoCo
Menagerie (``models/pioneer3dx/scene.xml`` includes ``pioneer3dx.xml``) beside ``models/maps/``.
A wheel ships the same files as the package data of ``qlmujoco.models`` (``setup.py`` maps that
package to ``models/``), so an installed package finds them inside itself. `find_models_dir`
tries the installed place first and the checkout's second; every other module locates the files
through `qlmujoco.grid.MAPS_DIR` and `qlmujoco.scene.ROBOT_DIR`, which are built on `MODELS_DIR`.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent

MARKER = Path("pioneer3dx") / "pioneer3dx.xml"
"""A file every complete models folder holds: a folder without it (an old checkout's leftover
``__pycache__``, a stray ``models`` folder beside an installed package) is not taken."""


def find_models_dir(package_dir: str | os.PathLike = PACKAGE_DIR) -> Path:
    """The models folder of the package at ``package_dir``: ``package_dir/models`` (an installed
    wheel) if it holds `MARKER`, else ``package_dir/../models`` (a checkout or an editable install)
    if that does, else ``package_dir/models``, so that a missing file's error names where the
    installed package would have it."""
    package_dir = Path(package_dir)
    for folder in (package_dir / "models", package_dir.parent / "models"):
        if (folder / MARKER).is_file():
            return folder
    return package_dir / "models"


MODELS_DIR = find_models_dir()
"""The robot models and maps of this package (`find_models_dir`)."""
