"""``python -m experiments.benchmark_mapf``: lifelong step time of PIBT and LaCAM (``--help`` for the options).

The code is `qlmujoco.studies.benchmark_mapf`; installed, the same command is ``qlmujoco benchmark_mapf``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("benchmark_mapf"))
