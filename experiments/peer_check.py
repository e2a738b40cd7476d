"""``python -m experiments.peer_check``: our PIBT and LaCAM against pymapf's (``--help`` for the options).

The code is `qlmujoco.studies.peer_check`; installed, the same command is ``qlmujoco peer_check``
(pymapf comes with ``pip install qlmujoco[peers]``).
"""

from qlmujoco.studies.commands import run

if __name__ == "__main__":
    raise SystemExit(run("peer_check"))
