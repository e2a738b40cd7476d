"""``python -m experiments.scaling_study``: section 2.2.4: how far tabular QL scales with map size and targets (``--help`` for the options).

The code is `qlmujoco.studies.scaling_study`; installed, the same command is ``qlmujoco scaling_study``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("scaling_study"))
