"""``python -m experiments.diagonal_study``: diagonal moves against the orthogonal model, on grid and in MuJoCo (``--help`` for the options).

The code is `qlmujoco.studies.diagonal_study`; installed, the same command is ``qlmujoco diagonal_study``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("diagonal_study"))
