"""Grid maps: the plain-text map format and the `GridMap` value type.

Format (one file per map, UTF-8 text)::

    title: LARS 2023, map 1          <- optional `key: value` header lines
    cell_size: 0.5                   <- metres per cell (default 0.5)
    ..........                       <- the grid: one character per cell
    ......##..                          `#` obstacle, `.` free,
    .#.#.2##..                          `1`..`9` targets, in target order

A leading UTF-8 byte-order mark is ignored; a header key may appear once; ``name:`` must match
`NAME_PATTERN` (it ends up in output file names); the grid's rows follow one another (no blank
line inside the grid). `split_header` reads the header of this format and of the fleet's library
format (`qlmujoco.fleet.layout`).

Any number of targets: instead of digits in the grid, a ``targets:`` header lists the target
cells in target order as ``ROW,COL`` pairs (0-based) separated by spaces, e.g.
``targets: 6,2 4,5 14,3``; a map uses one or the other. Errors in that list name the line and
the column of the entry. The tabular MDP holds fewer targets than a map may have
(`qlmujoco.mdp.MAX_TABULAR_TARGETS` and its memory budget); `qlmujoco.tour` plans tours of any number.

Conventions (those of the dissertation's maps and its authors' code): a cell is ``(row, col)``, 0-based, row 0 is the
first grid line. Rows run along +x and columns along +y; the centre of cell ``(row, col)`` is at
``x = s * (row + 0.5)``, ``y = s * (col + 0.5)`` for cell size ``s``. Heading 0 faces +x (row + 1),
1 faces +y (col + 1), 2 faces -x, 3 faces -y; a left turn adds one (+90 degrees).
The border of the grid is a wall.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path as FilePath

import numba
import numpy as np

from .model_files import MODELS_DIR

MAX_DIGIT_TARGETS = 9
"""Most targets a grid can mark with digits (``1``..``9``); more go in a ``targets:`` header."""
TARGET_ENTRY = re.compile(r"(\d+),(\d+)")
"""One entry of the ``targets:`` header: ROW,COL."""

NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}")
"""A map name: 1 to 100 letters, digits, '_', '-' or '.', not starting with '.' or '-'. Names end up
in output file names, so a name holds no path separator and is never '.' or '..'."""

HEADING_DROW = (1, 0, -1, 0)
HEADING_DCOL = (0, 1, 0, -1)
"""Cell step for a forward move at each heading: heading h moves (row, col) by
(HEADING_DROW[h], HEADING_DCOL[h])."""

@numba.njit(cache=True)
def _flood_fill(obstacles, start_r, start_c):
    """bool mask of the free cells 4-connected to the free cell (start_r, start_c), by an
    explicit-stack flood fill (linear in the number of cells)."""
    rows, cols = obstacles.shape
    if not (0 <= start_r < rows and 0 <= start_c < cols):
        raise ValueError("flood fill: start cell outside the grid")
    seen = np.zeros((rows, cols), dtype=np.bool_)
    stack = np.empty(rows * cols, dtype=np.int64)
    seen[start_r, start_c] = True
    stack[0] = start_r * cols + start_c
    top = 1
    while top > 0:
        top -= 1
        r, c = stack[top] // cols, stack[top] % cols
        for k in range(4):
            r2, c2 = r + HEADING_DROW[k], c + HEADING_DCOL[k]
            if 0 <= r2 < rows and 0 <= c2 < cols and not obstacles[r2, c2] and not seen[r2, c2]:
                seen[r2, c2] = True
                stack[top] = r2 * cols + c2
                top += 1
    return seen


MAPS_DIR = MODELS_DIR / "maps"
"""The shipped maps: ``models/maps/`` of a checkout, ``qlmujoco/models/maps/`` installed (`qlmujoco.model_files`)."""

Cell = tuple[int, int]


class MapError(ValueError):
    """A map file or map text that cannot be used; the message names source, line and column."""


@dataclass(frozen=True, eq=False)
class GridMap:
    """A rectangular occupancy grid with ordered target cells.

    Attributes:
        obstacles: bool array (rows, cols), True where a shelf or wall stands; read-only.
        targets: target cells in target order (bit i of the visited set is ``targets[i]``).
        cell_size: edge of one square cell in metres.
        name: short name (the file stem unless a ``name:`` header says otherwise), matching
            `NAME_PATTERN` (it is used in output file names).
        metadata: the header lines, as (key, value) pairs in file order.
    """

    obstacles: np.ndarray
    targets: tuple[Cell, ...]
    cell_size: float = 0.5
    name: str = "map"
    metadata: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        obstacles = np.array(self.obstacles, dtype=bool)
        obstacles.setflags(write=False)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "targets", tuple((int(r), int(c)) for r, c in self.targets))
        check_name(self.name, "GridMap")
        if obstacles.ndim != 2 or obstacles.size == 0:
            raise MapError(f"{self.name}: obstacles must be a non-empty 2-D array")
        if not self.cell_size > 0:
            raise MapError(f"{self.name}: cell_size must be positive, got {self.cell_size}")
        if not self.targets:
            raise MapError(f"{self.name}: no targets: a map needs at least one")
        if len(set(self.targets)) != len(self.targets):
            raise MapError(f"{self.name}: two targets share a cell")
        for cell in self.targets:
            if not self.in_bounds(cell) or obstacles[cell]:
                raise MapError(f"{self.name}: target {cell} is not a free cell")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.obstacles.shape  # type: ignore[return-value]

    @property
    def rows(self) -> int:
        return self.obstacles.shape[0]

    @property
    def cols(self) -> int:
        return self.obstacles.shape[1]

    @property
    def n_targets(self) -> int:
        return len(self.targets)

    def in_bounds(self, cell: Cell) -> bool:
        r, c = cell
        return 0 <= r < self.obstacles.shape[0] and 0 <= c < self.obstacles.shape[1]

    def is_free(self, cell: Cell) -> bool:
        """True if ``cell`` lies inside the grid and holds no obstacle."""
        return self.in_bounds(cell) and not self.obstacles[cell]

    @property
    def free_cells(self) -> list[Cell]:
        """Free cells in row-major order."""
        return [(int(r), int(c)) for r, c in np.argwhere(~self.obstacles)]

    def neighbours(self, cell: Cell) -> list[Cell]:
        """Free 4-connected neighbours of ``cell``, in heading order (+x, +y, -x, -y)."""
        r, c = cell
        out = []
        for dr, dc in zip(HEADING_DROW, HEADING_DCOL):
            n = (r + dr, c + dc)
            if self.is_free(n):
                out.append(n)
        return out

    def target_index(self, cell: Cell) -> int | None:
        """Index of the target at ``cell`` in target order, or None."""
        try:
            return self.targets.index((int(cell[0]), int(cell[1])))
        except ValueError:
            return None

    def cell_to_world(self, cell: Cell) -> tuple[float, float]:
        """World (x, y) in metres of the centre of ``cell``."""
        return (self.cell_size * (cell[0] + 0.5), self.cell_size * (cell[1] + 0.5))

    def world_to_cell(self, x: float, y: float) -> Cell:
        """The cell containing world point (x, y) in metres (it may lie outside the grid)."""
        return (int(np.floor(x / self.cell_size)), int(np.floor(y / self.cell_size)))

    @property
    def extent(self) -> tuple[float, float]:
        """Size of the map in metres along x (rows) and y (cols)."""
        return (self.rows * self.cell_size, self.cols * self.cell_size)

    def reachable_mask(self, cell: Cell) -> np.ndarray:
        """bool (rows, cols): True at the free cells joined to ``cell`` through free 4-connected
        cells (all False if ``cell`` is not free)."""
        if not self.is_free(cell):
            return np.zeros(self.shape, dtype=bool)
        return _flood_fill(self.obstacles, int(cell[0]), int(cell[1]))

    def reachable_from(self, cell: Cell) -> set[Cell]:
        """Free cells connected to ``cell`` through free 4-connected cells (empty if not free)."""
        return {(int(r), int(c)) for r, c in np.argwhere(self.reachable_mask(cell))}

    @cached_property
    def target_region_mask(self) -> np.ndarray:
        """bool (rows, cols), read-only: True at the free cells joined to the targets (computed once)."""
        mask = self.reachable_mask(self.targets[0])
        mask.setflags(write=False)
        return mask

    @cached_property
    def target_region(self) -> frozenset[Cell]:
        """Free cells joined to the targets by free 4-connected cells (computed once)."""
        return frozenset((int(r), int(c)) for r, c in np.argwhere(self.target_region_mask))

    def in_target_region(self, cell: Cell) -> bool:
        """True if ``cell`` is a free cell joined to the targets."""
        return self.in_bounds(cell) and bool(self.target_region_mask[cell])

    @cached_property
    def content_hash(self) -> str:
        """SHA-256 (hex) of what planning depends on: shape, obstacles, targets and cell size."""
        h = hashlib.sha256()
        h.update(f"{self.rows}x{self.cols};{self.cell_size!r};".encode())
        h.update(np.packbits(self.obstacles).tobytes())
        h.update(repr(self.targets).encode())
        return h.hexdigest()

    def to_text(self) -> str:
        """The map in the file format (header lines included): targets as digits when there are at
        most `MAX_DIGIT_TARGETS`, else in a ``targets:`` header."""
        grid = [["#" if o else "." for o in row] for row in self.obstacles]
        header = [f"{k}: {v}" for k, v in self.metadata if k != "targets"]
        if self.n_targets <= MAX_DIGIT_TARGETS:
            for i, (r, c) in enumerate(self.targets):
                grid[r][c] = str(i + 1)
        else:
            header.append("targets: " + " ".join(f"{r},{c}" for r, c in self.targets))
        return "\n".join(header + ["".join(row) for row in grid]) + "\n"


def check_name(name: str, where: str) -> str:
    """Return ``name`` if it matches `NAME_PATTERN`, else raise MapError naming ``where``."""
    if not NAME_PATTERN.fullmatch(name):
        raise MapError(
            f"{where}: map name {name!r} is not allowed: use 1 to 100 letters, digits, '_', '-' "
            "or '.', starting with a letter, digit or '_' (the name is used in output file names)"
        )
    return name


def safe_name(stem: str) -> str:
    """``stem`` (a file name's stem) made into an allowed map name: other characters become '_'."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", stem)
    if not name:
        return "map"
    if not NAME_PATTERN.match(name):  # starts with '.' or '-'
        name = "_" + name
    return name[:100]


def split_header(text: str, source: str, body_keys: tuple[str, ...] = ()) -> tuple[list[tuple[str, str]], dict[str, int], list[tuple[int, str]]]:
    """Split map text into its header and its body: the one header reader of every map format
    (`parse_map` and the fleet's `qlmujoco.fleet.layout.parse_library`).

    A leading UTF-8 byte-order mark is ignored. The header is the ``key: value`` lines before the
    first other non-blank line, or before the first line whose key is in ``body_keys`` (the
    library's ``floor``); blank lines in it are skipped; keys and values are stripped.

    Returns:
        (the header's (key, value) pairs in file order, the line number of each key, the body's
        lines as (line number, text without trailing whitespace), blank lines included).

    Raises:
        MapError: naming the line, when a header key appears twice.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    metadata: list[tuple[str, str]] = []
    header_line: dict[str, int] = {}
    lines = text.splitlines()
    for lineno, raw in enumerate(lines, start=1):
        line = raw.rstrip()
        if not line:
            continue
        key, colon, value = line.partition(":")
        key = key.strip()
        if not colon or key in body_keys:
            return metadata, header_line, [(n, r.rstrip()) for n, r in enumerate(lines[lineno - 1:], start=lineno)]
        if key in header_line:
            raise MapError(f"{source}:{lineno}: header key {key!r} repeated (first on line {header_line[key]})")
        metadata.append((key, value.strip()))
        header_line[key] = lineno
    return metadata, header_line, []


def header_cell_size(meta: dict[str, str], header_line: dict[str, int], source: str) -> float:
    """The ``cell_size`` header in metres (0.5 when absent); MapError naming its line unless it is
    a positive finite number."""
    if "cell_size" not in meta:
        return 0.5
    where = f"{source}:{header_line['cell_size']}"
    try:
        cell_size = float(meta["cell_size"])
    except ValueError:
        raise MapError(f"{where}: cell_size must be a number, got {meta['cell_size']!r}") from None
    if not (cell_size > 0 and np.isfinite(cell_size)):
        raise MapError(f"{where}: cell_size must be a positive number, got {meta['cell_size']!r}")
    return cell_size


def header_name(meta: dict[str, str], header_line: dict[str, int], source: str, stem: str | None,
                default: str) -> str:
    """The ``name`` header (which must match `NAME_PATTERN`), else ``stem`` made safe by
    `safe_name`, else ``default``."""
    if "name" in meta:
        return check_name(meta["name"], f"{source}:{header_line['name']}")
    return safe_name(stem) if stem else default


def _grid_rows(body: list[tuple[int, str]], source: str) -> list[tuple[int, str]]:
    """The grid rows of a map's body: trailing blank lines dropped, a blank line inside refused."""
    while body and body[-1][1] == "":
        body = body[:-1]
    for lineno, line in body:
        if not line:
            raise MapError(f"{source}:{lineno}: blank line inside the grid (the grid's rows must follow one "
                           "another; remove the blank line)")
    return body


def _unknown_character(rows: list[tuple[int, str]], flat: int, width: int, source: str) -> MapError:
    r, c = divmod(flat, width)
    lineno, line = rows[r]
    return MapError(
        f"{source}:{lineno}:{c + 1}: unknown character {line[c]!r} (use '#' obstacle, '.' free, '1'..'9' targets)"
    )


def _parse_grid(rows: list[tuple[int, str]], source: str) -> tuple[np.ndarray, dict[int, tuple[Cell, int, int]]]:
    """(obstacles, {target number: (cell, line, column)}) of the grid rows, vectorised over cells."""
    width = len(rows[0][1])
    for lineno, line in rows:
        if len(line) != width:
            raise MapError(
                f"{source}:{lineno}: ragged row: {len(line)} cells where the first grid row "
                f"(line {rows[0][0]}) has {width}"
            )
    joined = "".join(line for _, line in rows)
    try:
        codes = np.frombuffer(joined.encode("ascii"), dtype=np.uint8).reshape(len(rows), width)
    except UnicodeEncodeError as exc:
        raise _unknown_character(rows, exc.start, width, source) from None
    obstacles = codes == ord("#")
    digits = (codes >= ord("1")) & (codes <= ord("9"))
    unknown = ~(obstacles | digits | (codes == ord(".")))
    if unknown.any():
        raise _unknown_character(rows, int(np.flatnonzero(unknown)[0]), width, source)
    found: dict[int, tuple[Cell, int, int]] = {}
    for flat in np.flatnonzero(digits):  # row-major: file order
        r, c = divmod(int(flat), width)
        number, lineno = int(codes[r, c]) - ord("0"), rows[r][0]
        if number in found:
            _, l0, c0 = found[number]
            raise MapError(
                f"{source}:{lineno}:{c + 1}: target {number} appears twice (first at line {l0}, column {c0})"
            )
        found[number] = ((r, c), lineno, c + 1)
    return obstacles, found


def _check_target_numbers(found: dict[int, tuple[Cell, int, int]], source: str) -> None:
    if not found:
        raise MapError(f"{source}: no target (mark targets with '1'..'9', or list them in a 'targets:' header)")
    for number in range(1, max(found) + 1):
        if number not in found:
            raise MapError(f"{source}: target numbers have a gap: {number} is missing below {max(found)}")


def _header_targets(raw_line: str, lineno: int, obstacles: np.ndarray, source: str) -> dict[int, tuple[Cell, int, int]]:
    """{target number: (cell, line, column)} of a ``targets:`` header line, each entry checked:
    ROW,COL, inside the grid, on a free cell, not a repeat."""
    found: dict[int, tuple[Cell, int, int]] = {}
    seen: dict[Cell, int] = {}
    rows, cols = obstacles.shape
    value_start = raw_line.index(":") + 1
    for number, entry in enumerate(re.finditer(r"\S+", raw_line[value_start:]), start=1):
        col = value_start + entry.start() + 1
        where = f"{source}:{lineno}:{col}"
        match = TARGET_ENTRY.fullmatch(entry.group())
        if not match:
            raise MapError(f"{where}: target entry {entry.group()!r} is not ROW,COL (two whole numbers, 0-based)")
        cell = (int(match.group(1)), int(match.group(2)))
        if not (cell[0] < rows and cell[1] < cols):
            raise MapError(f"{where}: target {number} at {cell} lies outside the {rows} x {cols} grid")
        if obstacles[cell]:
            raise MapError(f"{where}: target {number} at {cell} is an obstacle cell ('#' in the grid)")
        if cell in seen:
            raise MapError(f"{where}: target {number} at {cell} repeats target {seen[cell]}")
        seen[cell] = number
        found[number] = (cell, lineno, col)
    return found


def _targets(text_lines: list[str], header_line: dict[str, int], obstacles: np.ndarray,
             digits: dict[int, tuple[Cell, int, int]], source: str) -> dict[int, tuple[Cell, int, int]]:
    """The map's targets: from the ``targets:`` header when there is one (the grid may then hold
    no digit), else the grid's digits."""
    if "targets" not in header_line:
        _check_target_numbers(digits, source)
        return digits
    lineno = header_line["targets"]
    if digits:
        _, l0, c0 = digits[min(digits)]
        raise MapError(f"{source}:{l0}:{c0}: a target digit in the grid, but line {lineno} lists the targets in a "
                       "'targets:' header: use one or the other")
    found = _header_targets(text_lines[lineno - 1], lineno, obstacles, source)
    if not found:
        raise MapError(f"{source}:{lineno}: the 'targets:' header lists no target (write ROW,COL pairs)")
    return found


def parse_map(text: str, source: str = "<string>", name: str | None = None) -> GridMap:
    """Parse map text; errors name ``source``, the 1-based line and column.

    A leading UTF-8 byte-order mark is ignored. The map's name is its ``name:`` header (which must
    match `NAME_PATTERN`), else ``name`` made safe by `safe_name`, else ``"map"``.

    Raises:
        MapError: unknown character, ragged rows, a blank line inside the grid, empty map, no
            target, a duplicated target number, a gap in target numbers, a bad ``targets:`` entry
            (not ROW,COL, outside the grid, on an obstacle, a repeat) or digits beside that header,
            a bad or repeated header value, a name that is not allowed, or targets that are not all
            connected to one another through free cells.
    """
    metadata, header_line, body = split_header(text, source)
    rows = _grid_rows(body, source)
    if not rows:
        raise MapError(f"{source}: empty map (no grid lines)")
    meta = dict(metadata)
    cell_size = header_cell_size(meta, header_line, source)
    obstacles, digits = _parse_grid(rows, source)
    text_lines = (text[1:] if text.startswith("\ufeff") else text).splitlines()  # numbered as split_header numbers them
    found = _targets(text_lines, header_line, obstacles, digits, source)
    grid_map = GridMap(
        obstacles=obstacles,
        targets=tuple(found[n][0] for n in sorted(found)),
        cell_size=cell_size,
        name=header_name(meta, header_line, source, name, "map"),
        metadata=tuple(metadata),
    )
    region = grid_map.target_region_mask
    for number, (cell, lineno, col) in sorted(found.items()):
        if not region[cell]:
            raise MapError(
                f"{source}:{lineno}:{col}: target {number} at {cell} is cut off from target 1 "
                "(no 4-connected path of free cells joins them)"
            )
    return grid_map


def load_map(path: str | FilePath) -> GridMap:
    """Load a map file, or a shipped map by name (``"lars_map1"`` -> ``MAPS_DIR / "lars_map1.txt"``).

    Raises:
        MapError: naming the file: missing, unreadable, not UTF-8, or any error of `parse_map`.
    """
    p = FilePath(path)
    if not p.exists() and p.suffix == "" and (MAPS_DIR / f"{p.name}.txt").exists():
        p = MAPS_DIR / f"{p.name}.txt"
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        shipped = ", ".join(sorted(f.stem for f in MAPS_DIR.glob("*.txt")))
        raise MapError(f"{path}: no such map file (shipped maps: {shipped})") from None
    except UnicodeDecodeError as exc:
        raise MapError(f"{path}: not UTF-8 text ({exc})") from None
    except OSError as exc:  # a folder, no permission, an I/O error
        raise MapError(f"{path}: cannot read the map file ({exc.strerror or exc})") from None
    return parse_map(text, source=str(path), name=p.stem)
