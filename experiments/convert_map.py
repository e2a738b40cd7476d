"""``python -m experiments.convert_map``: a ROS map_server (.yaml) or MovingAI (.map) map in the package's format (``--help`` for the options).

The code is `qlmujoco.studies.convert_map`; installed, the same command is ``qlmujoco convert_map``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("convert_map"))
