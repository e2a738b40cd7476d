"""``python -m experiments.speed_study``: chapter 4.4: cruise speed and controller against energy and tracking error (``--help`` for the options).

The code is `qlmujoco.studies.speed_study`; installed, the same command is ``qlmujoco speed_study``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("speed_study"))
