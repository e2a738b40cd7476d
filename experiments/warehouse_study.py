"""``python -m experiments.warehouse_study``: lifelong warehouse fleets, throughput against robots and its upper bound (``--help`` for the options).

The code is `qlmujoco.studies.warehouse_study`; installed, the same command is ``qlmujoco warehouse_study``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("warehouse_study"))
