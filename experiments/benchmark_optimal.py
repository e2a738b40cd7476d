"""``python -m experiments.benchmark_optimal``: the exact optimum's speed, per-start Dijkstra against one backward pass (``--help`` for the options).

The code is `qlmujoco.studies.benchmark_optimal`; installed, the same command is ``qlmujoco benchmark_optimal``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("benchmark_optimal"))
