"""``python -m experiments.library_h2``: chapter 3's H2 at equal budgets, fleet success against every training episode (``--help`` for the options).

The code is `qlmujoco.studies.library_multiagent_h2`; installed, the same command is ``qlmujoco library_h2``.
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("library_h2"))
