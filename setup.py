"""The package list, which pyproject.toml cannot give: every ``qlmujoco*`` package found in the
checkout, and ``qlmujoco.models`` read from the top-level ``models/`` folder (MuJoCo Menagerie's
layout), so that a wheel ships the robot model and the maps inside the package
(`qlmujoco.model_files`). Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(packages=find_packages(include=["qlmujoco*"]) + ["qlmujoco.models"], package_dir={"qlmujoco.models": "models"})
