"""Named lifelong problems: the League's shipped ones and our own, each a `Problem`.

* League problems (`qlmujoco.warehouse.league`), shipped under ``MAPS_DIR / "league"`` (provenance
  and licence in its README): ``warehouse_small`` (the 2023 League's 33 x 57 warehouse, the
  800-robot agents file, so that ``--robots`` takes its first N), ``warehouse_small_10`` ...
  ``warehouse_small_800``, ``random_20``, ``random_50``, ``random_100`` (2023), ``maze-example_40``
  (2026). A path to any League JSON file is read the same way.
* ``library``: the two-floor library of chapter 3 (`qlmujoco.fleet.layout`, Figure 14) as a
  non-grid graph, its book stream made endless: task k is (service bay, delivery point), both
  drawn uniformly with seed 0 (10,000 tasks, cycled); pick-up then delivery, assigned nearest
  first ("nearest", one task in the pool per robot), grid4 moves; ``extra["channels"]`` holds each
  channel's two landing nodes (the lifts of `qlmujoco.warehouse.lifts`). Its starts: every free node in a
  seeded random order (a robot's start is not a bay or a delivery point where others exist).
* ``wh_RxC_sS`` (e.g. ``wh_30x30_s0``): a seeded warehouse of `qlmujoco.layouts.warehouse_layout`
  (R x C cells, seed S): tasks are (pick face, station), the pick face drawn uniformly from the
  free cells next to a shelf, the station from the free cells of the first and last columns (the
  stations 'E', the faces 'S' in its letters); 10,000 tasks, "nearest", reveal 1.5 (as the 2026
  League's examples), rotation model; starts every free non-station cell in a seeded order.
"""

from __future__ import annotations

import re
from pathlib import Path as FilePath

import numpy as np

from ..grid import MAPS_DIR
from .league import read_league
from .problem import Problem, ProblemError

LEAGUE_DIR = MAPS_DIR / "league"
OUR_TASKS = 10_000
WAREHOUSE_PATTERN = re.compile(r"^wh_(\d+)x(\d+)_s(\d+)$")


def league_files() -> dict[str, FilePath]:
    """Shipped League problem name -> its JSON file."""
    out = {p.stem: p for p in sorted(LEAGUE_DIR.glob("*.domain/*.json"))}
    if "warehouse_small_800" in out:
        out["warehouse_small"] = out["warehouse_small_800"]
    return out


def problem_names() -> list[str]:
    return sorted(league_files()) + ["library", "wh_RxC_sS"]


def load_problem(name_or_path: str, robots: int | None = None) -> Problem:
    """The problem named ``name_or_path`` (module docstring) or read from that League JSON file.

    Args:
        robots: the team size asked for (default the problem's own).

    Raises:
        ProblemError: one line naming the file or name and the field.
    """
    text = str(name_or_path)
    files = league_files()
    if text.endswith(".json") or FilePath(text).is_file():
        problem = read_league(text, robots)
    elif text in files:
        problem = read_league(files[text], robots)
        if text == "warehouse_small":
            problem = _renamed(problem, "warehouse_small")
    elif text == "library":
        problem = library_problem()
    elif WAREHOUSE_PATTERN.match(text):
        r, c, s = (int(v) for v in WAREHOUSE_PATTERN.match(text).groups())
        problem = warehouse_problem(r, c, s)
    else:
        raise ProblemError(f"--problem {text}: not a file nor a known problem ({', '.join(problem_names())})")
    if robots is not None and problem.format == "ours":
        problem.robots(robots)  # ProblemError when there are fewer starts
        problem = _with_team(problem, robots)
    return problem


def _renamed(p: Problem, name: str) -> Problem:
    from dataclasses import replace

    return replace(p, name=name)


def _with_team(p: Problem, n: int) -> Problem:
    from dataclasses import replace

    return replace(p, team_size=n)


def library_problem(seed: int = 0, n_tasks: int = OUR_TASKS) -> Problem:
    """The two-floor library as an endless stream of (bay, delivery point) tasks (module docstring)."""
    from ..fleet.layout import WAIT, load_library

    lib = load_library("library_2floor")
    adjacency = np.asarray(lib.next_node[:, :WAIT], dtype=np.int32).copy()
    rng = np.random.default_rng(seed)
    bays = np.asarray(lib.bay_nodes)
    delivery = np.asarray(lib.delivery_nodes)
    tasks = tuple((int(b), int(d)) for b, d in zip(rng.choice(bays, n_tasks), rng.choice(delivery, n_tasks)))
    starts = rng.permutation(lib.n_nodes).astype(np.int32)
    return Problem(name="library", source=f"qlmujoco.warehouse.problems.library_problem(seed={seed})", format="ours",
                   height=0, width=0, free=np.ones(lib.n_nodes, dtype=bool), letters=(), starts=starts,
                   team_size=min(16, lib.n_nodes), tasks=tasks, reveal=1.0, assignment="nearest",
                   action_model="grid4", follow="any", adjacency=adjacency,
                   extra={"library": lib.name, "bays": bays.tolist(), "delivery": delivery.tolist(),
                          "channels": np.asarray(lib.channel_nodes).tolist()})


def warehouse_problem(rows: int, cols: int, seed: int, n_tasks: int = OUR_TASKS) -> Problem:
    """A seeded `qlmujoco.layouts` warehouse with pick faces and stations (module docstring)."""
    from ..layouts import pick_faces, warehouse_layout

    if rows < 8 or cols < 8:
        raise ProblemError(f"--problem wh_{rows}x{cols}_s{seed}: a warehouse needs at least 8 x 8 cells")
    grid = warehouse_layout(rows, cols, 1, seed)
    blocked = np.asarray(grid.obstacles, dtype=bool)
    faces = pick_faces(blocked)
    stations = np.zeros_like(blocked)
    stations[:, [0, cols - 1]] = ~blocked[:, [0, cols - 1]]
    faces &= ~stations
    letters = tuple("".join("@" if blocked[r, c] else "E" if stations[r, c] else "S" if faces[r, c] else "."
                            for c in range(cols)) for r in range(rows))
    rng = np.random.default_rng(seed)
    face_cells, station_cells = np.flatnonzero(faces), np.flatnonzero(stations)
    if face_cells.size == 0 or station_cells.size == 0:
        raise ProblemError(f"--problem wh_{rows}x{cols}_s{seed}: the layout has no pick face or no station")
    tasks = tuple((int(f), int(s)) for f, s in zip(rng.choice(face_cells, n_tasks), rng.choice(station_cells, n_tasks)))
    free = ~blocked.ravel()
    pool = np.flatnonzero(free & ~stations.ravel())
    starts = rng.permutation(pool).astype(np.int32)
    return Problem(name=f"wh_{rows}x{cols}_s{seed}", source=f"qlmujoco.layouts.warehouse_layout({rows}, {cols}, 1, {seed})",
                   format="ours", height=rows, width=cols, free=free, letters=letters, starts=starts,
                   team_size=min(50, starts.shape[0]), tasks=tasks, reveal=1.5, assignment="nearest",
                   action_model="rotation", follow="any")
