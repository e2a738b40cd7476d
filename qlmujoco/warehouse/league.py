"""The League of Robot Runners' problem files, read as their start kit reads them, and written back.

Source read (not copied): MAPF-Competition/Start-Kit (MIT licence), the 2023 League at tag
``2023-archive`` (cdd0356; the tree before the 2024 example problems, cbcc693's parent ad5b572,
holds the same problems): ``src/driver.cpp``, ``src/Grid.cpp``, ``inc/common.h``
(``read_int_vec``), ``inc/CompetitionSystem.h`` and ``src/CompetitionSystem.cpp``; the current
(2026) League at 9bc75d9: ``src/TaskManager.cpp``, ``inc/TaskManager.h``, ``src/driver.cpp``,
``default_planner/scheduler.cpp``.

A problem is a JSON file whose paths are relative to its own folder:

* ``mapFile``: a MovingAI map (``type``, ``height H``, ``width W``, ``map``, then H rows of W
  characters). The start kit blocks '@' and 'T' and frees every other character; the shipped
  maps use '.', '@', 'T', 'E' (endpoints, free) and 'S' (storage faces, free). This reader
  blocks '@' and 'T', frees '.', 'E', 'S', 'G', and refuses any other character (the start kit
  would free it, MovingAI would not: a map that uses one is ambiguous). Cell index
  ``row * W + col``.
* ``agentFile``: first line the number of agents, then one linearised start cell a line (lines
  starting with '#' are comments; only the first comma-separated value of a line is read). Every
  robot starts facing east (heading 0), as ``State(loc, 0, 0)``.
* ``teamSize``: how many robots, the first of the agents file.
* ``taskFile``: first line the number of tasks, then one task a line: 2023 one cell; 2026 the
  task's errands, cells separated by commas.
* ``numTasksReveal``: 2023 an integer (default 1), the tasks each robot holds; 2026 a number, the
  pool holds ``int(numTasksReveal * teamSize)`` tasks.
* ``taskAssignmentStrategy`` (2023 only): ``"roundrobin"`` (``InfAssignSystem``) or
  ``"greedy"`` (``TaskAssignSystem``); ``"roundrobin_fixed"`` (per-robot lists) is refused.
  The 2026 format has none: the entrant schedules; we use the start kit's default scheduler,
  made deterministic (`qlmujoco.warehouse.problem`, ``"nearest"``).
* 2026 also: ``version``, ``agentCounter``, ``agentSize`` and ``delayConfig`` (execution delays),
  recorded in `Problem.extra` and `Problem.delay`, not simulated.

Every error is one line naming the file and the field (`ProblemError`), raised before any work.
"""

from __future__ import annotations

import json
from pathlib import Path as FilePath

import numpy as np

from .problem import Problem, ProblemError

BLOCKED = "@T"
FREE = ".ESG"
REQUIRED = ("mapFile", "agentFile", "teamSize", "taskFile")
STRATEGIES_2023 = {"roundrobin": "roundrobin", "greedy": "greedy"}


def _text(path: FilePath, field: str, json_path: FilePath) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise ProblemError(f"{json_path}: {field}: {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(f"{json_path}: {field}: {path} cannot be read ({exc})") from None


def read_map(path: FilePath, json_path: FilePath) -> tuple[int, int, np.ndarray, tuple[str, ...]]:
    """(height, width, free bool (H*W,), rows) of a League map; ProblemError naming line and column."""
    lines = _text(path, "mapFile", json_path)
    where = f"{json_path}: mapFile {path}"
    header = {}
    for lineno, key in enumerate(("type", "height", "width"), start=1):
        words = lines[lineno - 1].split() if len(lines) >= lineno else []
        if len(words) != 2 or words[0] != key:
            raise ProblemError(f"{where}:{lineno}: expected '{key} VALUE', got {' '.join(words)!r}")
        if key != "type":
            if not words[1].isdigit() or int(words[1]) < 1:
                raise ProblemError(f"{where}:{lineno}: {key} must be a whole number of at least 1, got {words[1]!r}")
            header[key] = int(words[1])
    if len(lines) < 4 or lines[3].strip() != "map":
        raise ProblemError(f"{where}:4: expected 'map'")
    h, w = header["height"], header["width"]
    rows = [r.rstrip("\r") for r in lines[4:]]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != h:
        raise ProblemError(f"{where}: {len(rows)} map rows, but its height line says {h}")
    free = np.zeros(h * w, dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != w:
            raise ProblemError(f"{where}:{5 + r}: {len(row)} characters, but its width line says {w}")
        for c, ch in enumerate(row):
            if ch in FREE:
                free[r * w + c] = True
            elif ch not in BLOCKED:
                raise ProblemError(f"{where}:{5 + r}:{c + 1}: unknown character {ch!r} (League: '@', 'T' blocked; "
                                   f"'.', 'E', 'S', 'G' free)")
    return h, w, free, tuple(rows)


def _numbered_lines(path: FilePath, field: str, json_path: FilePath) -> list[tuple[int, str]]:
    """(line number, text) of the count line and every data line, comments ('#') left out."""
    out = [(i + 1, line.strip()) for i, line in enumerate(_text(path, field, json_path))]
    return [(i, s) for i, s in out if s and not s.startswith("#")]


def _count(lines, path, field, json_path) -> int:
    if not lines or not lines[0][1].split(",")[0].strip().isdigit():
        raise ProblemError(f"{json_path}: {field}: {path}: the first line must be the count of entries")
    return int(lines[0][1].split(",")[0])


def _cell(text: str, lineno: int, path, field, json_path, free: np.ndarray) -> int:
    try:
        v = int(text)
    except ValueError:
        raise ProblemError(f"{json_path}: {field}: {path}:{lineno}: {text!r} is not a cell index") from None
    if not 0 <= v < free.shape[0]:
        raise ProblemError(f"{json_path}: {field}: {path}:{lineno}: cell {v} is off the map (0 to {free.shape[0] - 1})")
    if not free[v]:
        raise ProblemError(f"{json_path}: {field}: {path}:{lineno}: cell {v} is blocked")
    return v


def read_agents(path: FilePath, json_path: FilePath, free: np.ndarray) -> np.ndarray:
    """int32 (count,): every start cell of an agents file (its count line says how many)."""
    lines = _numbered_lines(path, "agentFile", json_path)
    n = _count(lines, path, "agentFile", json_path)
    if len(lines) - 1 < n:
        raise ProblemError(f"{json_path}: agentFile: {path} holds {len(lines) - 1} agents, its first line says {n}")
    starts = [_cell(s.split(",")[0].strip(), i, path, "agentFile", json_path, free) for i, s in lines[1:n + 1]]
    starts = np.array(starts, dtype=np.int32)
    values, counts = np.unique(starts, return_counts=True)
    if (counts > 1).any():
        raise ProblemError(f"{json_path}: agentFile: {path}: cell {int(values[counts > 1][0])} holds two agents")
    return starts


def read_tasks(path: FilePath, json_path: FilePath, free: np.ndarray) -> tuple[tuple[int, ...], ...]:
    """Every task of a tasks file, each a tuple of errand cells."""
    lines = _numbered_lines(path, "taskFile", json_path)
    n = _count(lines, path, "taskFile", json_path)
    if n < 1:
        raise ProblemError(f"{json_path}: taskFile: {path}: no tasks (its first line says {n})")
    if len(lines) - 1 < n:
        raise ProblemError(f"{json_path}: taskFile: {path} holds {len(lines) - 1} tasks, its first line says {n}")
    return tuple(tuple(_cell(v.strip(), i, path, "taskFile", json_path, free) for v in s.split(",") if v.strip())
                 for i, s in lines[1:n + 1])


def read_league(path: str | FilePath, robots: int | None = None) -> Problem:
    """The problem of a League JSON file (module docstring), 2023 or 2026 format.

    Args:
        path: the JSON file.
        robots: if given, the team size asked for instead of ``teamSize`` (the first ``robots``
            of the agents file; more than it holds is a ProblemError).
    """
    json_path = FilePath(path)
    try:
        data = json.loads(json_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProblemError(f"{json_path}: no such problem file") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ProblemError(f"{json_path}: not a readable JSON problem ({exc})") from None
    if not isinstance(data, dict):
        raise ProblemError(f"{json_path}: a problem file is a JSON object")
    for key in REQUIRED:
        if key not in data:
            raise ProblemError(f"{json_path}: {key}: missing (a League problem needs {', '.join(REQUIRED)})")
    for key in ("mapFile", "agentFile", "taskFile"):
        if not isinstance(data[key], str) or not data[key]:
            raise ProblemError(f"{json_path}: {key}: must be a path relative to the problem file")
    if not isinstance(data["teamSize"], int) or isinstance(data["teamSize"], bool) or data["teamSize"] < 1:
        raise ProblemError(f"{json_path}: teamSize: must be a whole number of at least 1, got {data['teamSize']!r}")
    fmt = "league2023" if "taskAssignmentStrategy" in data else "league2026"
    reveal = data.get("numTasksReveal", 1)
    if isinstance(reveal, bool) or not isinstance(reveal, (int, float)) or not reveal > 0 or \
            (fmt == "league2023" and reveal != int(reveal)):
        kind = "a whole number" if fmt == "league2023" else "a number"
        raise ProblemError(f"{json_path}: numTasksReveal: must be {kind} above 0, got {reveal!r}")
    if fmt == "league2023":
        strategy = data["taskAssignmentStrategy"]
        if strategy not in STRATEGIES_2023:
            raise ProblemError(f"{json_path}: taskAssignmentStrategy: {strategy!r} is not one of "
                               f"{', '.join(STRATEGIES_2023)} (roundrobin_fixed is not read)")
        assignment = STRATEGIES_2023[strategy]
    else:
        assignment = "nearest"
    base = json_path.parent
    h, w, free, rows = read_map(base / data["mapFile"], json_path)
    starts = read_agents(base / data["agentFile"], json_path, free)
    tasks = read_tasks(base / data["taskFile"], json_path, free)
    if fmt == "league2023" and any(len(t) != 1 for t in tasks):
        raise ProblemError(f"{json_path}: taskFile: a 2023 task is one cell a line")
    team = data["teamSize"] if robots is None else robots
    if team > free.sum():
        raise ProblemError(f"{json_path}: teamSize: {team} robots, but the map has {int(free.sum())} free cells")
    if team > starts.shape[0]:
        raise ProblemError(f"{json_path}: teamSize: {team} robots, but agentFile holds {starts.shape[0]}")
    if fmt == "league2026" and int(reveal * team) < 1:
        raise ProblemError(f"{json_path}: numTasksReveal: {reveal} x {team} robots reveals no task")
    delay = data.get("delayConfig")
    extra = {k: v for k, v in data.items() if k not in REQUIRED + ("numTasksReveal", "taskAssignmentStrategy",
                                                                   "delayConfig")}
    return Problem(name=json_path.stem, source=str(json_path), format=fmt, height=h, width=w, free=free, letters=rows,
                   starts=starts, team_size=team, tasks=tasks, reveal=float(reveal), assignment=assignment,
                   action_model="rotation", follow="any", delay=delay, extra=extra)


def write_league(problem: Problem, folder: str | FilePath, name: str | None = None) -> FilePath:
    """Write ``problem`` as a League problem in ``folder`` (map, agents, tasks and JSON, in the
    format it was read in; ``"ours"`` problems as 2026 when a task has several errands or the
    assignment is "nearest", else 2023); returns the JSON file."""
    if problem.height == 0:
        raise ValueError("write_league: only grid problems have a League form")
    folder = FilePath(folder)
    name = name or problem.name
    for sub in ("maps", "agents", "tasks"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    rows = problem.letters or tuple("".join("." if problem.free[r * problem.width + c] else "@"
                                            for c in range(problem.width)) for r in range(problem.height))
    (folder / "maps" / f"{name}.map").write_text(
        f"type octile\nheight {problem.height}\nwidth {problem.width}\nmap\n" + "\n".join(rows) + "\n")
    (folder / "agents" / f"{name}.agents").write_text(
        f"{problem.starts.shape[0]}\n" + "".join(f"{int(s)}\n" for s in problem.starts))
    (folder / "tasks" / f"{name}.tasks").write_text(
        f"{len(problem.tasks)}\n" + "".join(",".join(str(v) for v in t) + "\n" for t in problem.tasks))
    data = {"mapFile": f"maps/{name}.map", "agentFile": f"agents/{name}.agents", "teamSize": problem.team_size,
            "taskFile": f"tasks/{name}.tasks"}
    as_2023 = problem.format == "league2023" or (problem.format == "ours" and problem.assignment != "nearest"
                                                  and all(len(t) == 1 for t in problem.tasks))
    if as_2023:
        data |= {"numTasksReveal": int(problem.reveal), "taskAssignmentStrategy": problem.assignment}
    else:
        data |= {"numTasksReveal": problem.reveal, **problem.extra}
        if problem.delay is not None:
            data["delayConfig"] = problem.delay
    path = folder / f"{name}.json"
    path.write_text(json.dumps(data, indent=4) + "\n")
    return path
