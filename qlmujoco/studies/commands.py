"""Every command of qlmujoco, by name: ``qlmujoco NAME [options]`` (the console script),
``python -m qlmujoco NAME [options]``, or ``python -m experiments.NAME [options]`` in a checkout.

``qlmujoco --help`` lists them; ``qlmujoco NAME --help`` gives a command's options. Each command is
the ``main`` of one module of `qlmujoco.studies`, imported only when it runs.
"""

from __future__ import annotations

import importlib
import sys
from typing import Sequence

COMMANDS: dict[str, tuple[str, dict, str]] = {
    "lars_map1": ("grid_study", {"map_name": "lars_map1", "schedule": "lars2023", "reward": "lars2023"},
                  "Table 2: LARS 2023 map 1, Q-learning against Dijkstra, A*, BFS and the exact optimum"),
    "lars_map2": ("grid_study", {"map_name": "lars_map2", "schedule": "lars2023", "reward": "lars2023"},
                  "Table 3: LARS 2023 map 2, the same study"),
    "cba_library": ("grid_study", {"map_name": "cba_library", "schedule": "cba2022", "reward": "cba2022"},
                    "Table 1: the library floor with the CBA 2022 schedule and rewards"),
    "grid_study": ("grid_study", {}, "the same study on any map (--map FILE_OR_NAME)"),
    "energy_study": ("energy_study", {}, "chapter 4: every planner's battery energy, fits, robustness, sweep"),
    "speed_study": ("speed_study", {}, "chapter 4.4: cruise speed and controller against energy and tracking error"),
    "scaling_study": ("scaling_study", {}, "section 2.2.4: how far tabular QL scales with map size and targets"),
    "diagonal_study": ("diagonal_study", {}, "section 4.2: diagonal moves against the orthogonal model, grid and MuJoCo"),
    "warehouse_study": ("warehouse_study", {}, "lifelong warehouse fleets: throughput against robots and its upper bound"),
    "convert_map": ("convert_map", {}, "a ROS map_server (.yaml) or MovingAI (.map) map in the package's format"),
    "library_multiagent": ("library_multiagent", {}, "chapter 3: many robots in the two-floor library, Tables 6-8"),
    "library_h2": ("library_multiagent_h2", {}, "chapter 3's H2: fleet success against training episodes, CL+TL vs plain QL"),
    "render_video": ("render_video", {}, "headless MP4 of one run"),
    "manoeuvres": ("manoeuvres", {}, "what a cell, a turn and a corner cost the simulated Pioneer"),
    "drive_loop_ablation": ("drive_loop_ablation", {}, "each part of the firmware's drive loop switched on alone"),
    "benchmark": ("benchmark", {}, "speed benchmark: training, planning, physics, rendering"),
    "benchmark_physics": ("benchmark_physics", {}, "closed-loop physics speed, time-step study"),
    "benchmark_render": ("benchmark_render", {}, "off-screen rendering frame rate"),
    "benchmark_layout": ("benchmark_layout", {}, "fleet layout loading: distance tables, memory-budget refusal"),
    "benchmark_optimal": ("benchmark_optimal", {}, "the exact optimum from every start: Dijkstra per start against one backward pass"),
    "benchmark_mapf": ("benchmark_mapf", {}, "large-fleet planners: PIBT and LaCAM step time at 100 to 1,000 robots"),
    "peer_check": ("peer_check", {}, "our PIBT and LaCAM against pymapf's on the same one-shot instances"),
    "report": ("report", {}, "one REPORT.md from every results/*/summary.json"),
    "all": ("run_all", {}, "every experiment with its defaults, then the report"),
    "update_readme": ("update_readme", {}, "refill the README's generated blocks from results/ (in a checkout)"),
    "api_docs": ("api_docs", {}, "the API reference as HTML, from the docstrings (pdoc), in build/api"),
}
"""Command name -> (module of `qlmujoco.studies`, keyword arguments of its ``main``, one line of help)."""


_RUNNING: list[str] = []
"""How each running command was typed (its ``prog``), innermost last."""


def prog(name: str) -> str:
    """The command line that started command ``name``, for its ``--help`` and error lines:
    ``qlmujoco NAME``, ``python -m qlmujoco NAME``, or (called from Python or
    ``experiments/NAME.py``) ``python -m experiments.NAME``."""
    return _RUNNING[-1] if _RUNNING else f"python -m experiments.{name}"


def run(name: str, argv: Sequence[str] | None = None, typed_as: str | None = None) -> int:
    """Run command ``name`` with ``argv`` (default ``sys.argv[1:]``); returns its exit status.

    ``typed_as`` is how the user started it (default ``python -m experiments.NAME``). A study's
    ``main`` returns its results (for callers in Python) or an exit status; errors leave it as
    ``SystemExit``, which passes through.
    """
    module_name, kwargs, _ = COMMANDS[name]
    module = importlib.import_module(f"qlmujoco.studies.{module_name}")
    _RUNNING.append(typed_as or f"python -m experiments.{name}")
    try:
        result = module.main(list(sys.argv[1:] if argv is None else argv), **kwargs)
    finally:
        _RUNNING.pop()
    return result if isinstance(result, int) else 0


def usage(typed_as: str = "qlmujoco") -> str:
    width = max(map(len, COMMANDS))
    lines = [f"usage: {typed_as} NAME [options]   ({typed_as} NAME --help for a command's options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, _, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None, typed_as: str = "qlmujoco") -> int:
    """The ``qlmujoco`` console script: ``qlmujoco NAME [options]`` (``typed_as`` is how it was
    started, ``python -m qlmujoco`` from `qlmujoco.__main__`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(typed_as))
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"{typed_as}: unknown command {name!r}\n\n{usage(typed_as)}", file=sys.stderr)
        return 2
    return run(name, rest, typed_as=f"{typed_as} {name}")
