"""``python -m qlmujoco NAME [options]``: the same as the ``qlmujoco`` console script."""

from qlmujoco.studies.commands import main

raise SystemExit(main(typed_as="python -m qlmujoco"))
