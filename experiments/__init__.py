"""Runnable studies: ``python -m experiments.NAME``.

Importing qlmujoco first sets ``MUJOCO_GL=egl`` (unless set) before any experiment imports mujoco,
so off-screen rendering works on a machine with no display.
"""

import qlmujoco  # noqa: F401
