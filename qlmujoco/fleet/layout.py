"""The multi-robot library: the multi-floor map format and the `Library` graph.

Format (one UTF-8 text file, an extension of `qlmujoco.grid`'s)::

    title: Two-floor library         <- optional `key: value` header lines, before the first floor
    cell_size: 0.5                   <- metres per cell (default 0.5)
    floor: 0                         <- starts the grid of floor 0; floors come in order 0, 1
    ..SSSSS..                           '#' bookshelf (static obstacle), '.' free cell,
    a##.##.b#                           'S' service bay (pick-up), 'E' access channel,
    ..E...E..                           'a'..'z' delivery points (letter order = index 0, 1, ...)
    floor: 1
    ####.####
    ..E...E..

The header is read as a single-floor map's (`qlmujoco.grid.split_header`): a leading UTF-8
byte-order mark is ignored, a key may appear once, ``name:`` follows `qlmujoco.grid.NAME_PATTERN`.
Blank lines may stand between floors, not inside a floor's grid.

Conventions: a cell is ``(floor, row, col)``, 0-based, row 0 the first grid line of its floor;
rows and columns as in `qlmujoco.grid` (row + 1 is "down" the page). Every floor has the same
size. Bays and delivery points are numbered in reading order (floor, row, col) and letter order.

Access channels (the dissertation's elevators): an 'E' at (row, col) on one floor is joined to
the 'E' at the same (row, col) on the other floor. A channel lies on the grid border, on exactly
one side (not in a corner); the move that would leave the grid through that side takes the robot
to the channel cell of the other floor (the authors' code does the same: from floor 0's (8, 2) a
"down" move reaches floor 1's (8, 2)). That is the only way to change floor.

Nodes are the navigable (non-shelf) cells, numbered in (floor, row, col) order. Actions are
``UP, DOWN, LEFT, RIGHT, WAIT`` = 0..4 (row - 1, row + 1, col - 1, col + 1, stay); a move into a
shelf or off the map (other than through a channel) is not available.

Distances: `Library.dist` is the shortest path length in moves (breadth-first search);
`Library.manhattan` is eq. 3.3's Manhattan distance D_M extended across floors through the
nearest channel: ``|a - c|_1 + 1 + |c - b|_1`` minimised over channels ``c`` (the channel ride
counts as one move), ``|a - b|_1`` on one floor. Both are dense N x N tables (N navigable
cells), computed when first used by compiled loops (a 60 x 60 x 2 open layout, 7,200 cells, in
about a second; `qlmujoco.studies.benchmark_layout`). Loading refuses a layout whose tables and
one Q-table would not fit the memory budget (`check_library_size`, 4 GB by default, as the
single-robot MDP's), before any of them is built.

The shipped layout, ``models/maps/fleet/library_2floor.txt``, is the dissertation's Figure 14
(Batista, "Q-Learning-Based UGV Navigation in Warehouse-Like Environments", UFV, 2025).
"""

from __future__ import annotations

import hashlib
import string
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path as FilePath

import numba
import numpy as np

from ..grid import MAPS_DIR, MapError, header_cell_size, header_name, split_header
from ..mdp import DEFAULT_MEMORY_BUDGET_BYTES, check_memory_budget
from .codes import (ACTION_DCOL, ACTION_DROW, ACTION_NAMES, DOWN, LEFT, N_ACTIONS, N_BITS,  # noqa: F401 (exported)
                    N_TASK_STAGES, RIGHT, UP, WAIT)

DELIVERY_LETTERS = string.ascii_lowercase
FLEET_MAPS_DIR = MAPS_DIR / "fleet"
"""Shipped library maps (a folder of their own: the single-floor tools read every ``maps/*.txt``)."""
MAX_FLOORS = 2

Cell3 = tuple[int, int, int]
"""(floor, row, col)."""


@dataclass(frozen=True, eq=False)
class Library:
    """A multi-floor grid with service bays, delivery points and access channels.

    Attributes:
        shelves: bool (floors, rows, cols), True on a bookshelf; read-only.
        bays: service-bay cells (floor, row, col) in reading order.
        delivery: delivery-point cells in letter order (index 0 is 'a').
        channels: (row, col) of each access channel (present on both floors), in reading order.
        cell_size: edge of one square cell in metres.
        name: short name (the file stem unless a ``name:`` header says otherwise).
        metadata: the header lines, (key, value) pairs in file order.
    """

    shelves: np.ndarray
    bays: tuple[Cell3, ...]
    delivery: tuple[Cell3, ...]
    channels: tuple[tuple[int, int], ...] = ()
    cell_size: float = 0.5
    name: str = "library"
    metadata: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        shelves = np.array(self.shelves, dtype=bool)
        shelves.setflags(write=False)
        object.__setattr__(self, "shelves", shelves)
        for attr in ("bays", "delivery"):
            object.__setattr__(self, attr, tuple(tuple(int(v) for v in c) for c in getattr(self, attr)))
        object.__setattr__(self, "channels", tuple((int(r), int(c)) for r, c in self.channels))
        if shelves.ndim != 3 or shelves.size == 0 or not 1 <= shelves.shape[0] <= MAX_FLOORS:
            raise MapError(f"{self.name}: shelves must be a (floors, rows, cols) array with 1 to {MAX_FLOORS} floors")
        if not self.cell_size > 0:
            raise MapError(f"{self.name}: cell_size must be positive, got {self.cell_size}")
        if not self.bays or not self.delivery:
            raise MapError(f"{self.name}: needs at least one service bay and one delivery point")
        special = list(self.bays) + list(self.delivery)
        special += [(f, r, c) for r, c in self.channels for f in range(self.n_floors)]
        if len(set(special)) != len(special):
            raise MapError(f"{self.name}: a cell is used twice among bays, delivery points and channels")
        for cell in special:
            if not self.in_bounds(cell) or shelves[cell]:
                raise MapError(f"{self.name}: {cell} is not a navigable cell")
        if self.channels and self.n_floors != 2:
            raise MapError(f"{self.name}: access channels need exactly two floors")
        for r, c in self.channels:
            _channel_side(r, c, self.rows, self.cols, self.name)

    # -- shape ---------------------------------------------------------------------------------
    @property
    def n_floors(self) -> int:
        return self.shelves.shape[0]

    @property
    def rows(self) -> int:
        return self.shelves.shape[1]

    @property
    def cols(self) -> int:
        return self.shelves.shape[2]

    @property
    def n_cells(self) -> int:
        """All cells of all floors, shelves included (162 for the 9 x 9 x 2 library)."""
        return self.shelves.size

    def in_bounds(self, cell: Cell3) -> bool:
        f, r, c = cell
        return 0 <= f < self.n_floors and 0 <= r < self.rows and 0 <= c < self.cols

    # -- nodes ---------------------------------------------------------------------------------
    @cached_property
    def cells(self) -> np.ndarray:
        """int (N, 3): (floor, row, col) of each node, in node order; read-only."""
        out = np.argwhere(~self.shelves).astype(np.int64)
        out.setflags(write=False)
        return out

    @property
    def n_nodes(self) -> int:
        return self.cells.shape[0]

    @cached_property
    def node_of(self) -> np.ndarray:
        """int (floors, rows, cols): node id of each cell, -1 on shelves; read-only."""
        out = np.full(self.shelves.shape, -1, dtype=np.int64)
        out[tuple(self.cells.T)] = np.arange(self.n_nodes)
        out.setflags(write=False)
        return out

    def node(self, cell: Cell3) -> int:
        """Node id of a navigable cell (ValueError for a shelf or a cell off the map)."""
        if not self.in_bounds(cell) or self.node_of[tuple(cell)] < 0:
            raise ValueError(f"{cell} is not a navigable cell of {self.name}")
        return int(self.node_of[tuple(cell)])

    def cell(self, node: int) -> Cell3:
        f, r, c = self.cells[node]
        return (int(f), int(r), int(c))

    @cached_property
    def bay_nodes(self) -> np.ndarray:
        return _frozen(np.array([self.node(c) for c in self.bays], dtype=np.int64))

    @cached_property
    def delivery_nodes(self) -> np.ndarray:
        return _frozen(np.array([self.node(c) for c in self.delivery], dtype=np.int64))

    @cached_property
    def channel_nodes(self) -> np.ndarray:
        """int (n_channels, 2): node of each channel on floor 0 and on floor 1."""
        return _frozen(np.array([[self.node((f, r, c)) for f in (0, 1)] for r, c in self.channels],
                                dtype=np.int64).reshape(-1, 2))

    @cached_property
    def central_bay(self) -> int:
        """Index (into `bays`) of the middle bay, the dissertation's "central service bay"."""
        return (len(self.bays) - 1) // 2

    # -- moves ---------------------------------------------------------------------------------
    @cached_property
    def next_node(self) -> np.ndarray:
        """int (N, 5): the node each action leads to, -1 where it is not available; read-only."""
        out = np.full((self.n_nodes, N_ACTIONS), -1, dtype=np.int64)
        for n, (f, r, c) in enumerate(self.cells):
            out[n, WAIT] = n
            for a in (UP, DOWN, LEFT, RIGHT):
                r2, c2 = r + ACTION_DROW[a], c + ACTION_DCOL[a]
                if 0 <= r2 < self.rows and 0 <= c2 < self.cols:
                    out[n, a] = self.node_of[f, r2, c2]
                elif (r, c) in self.channels and _channel_side(r, c, self.rows, self.cols, self.name) == a:
                    out[n, a] = self.node_of[1 - f, r, c]
        return _frozen(out)

    @cached_property
    def available(self) -> np.ndarray:
        """bool (N, 5): True where the action is available."""
        return _frozen(self.next_node >= 0)

    def neighbours(self, node: int) -> list[int]:
        """Nodes one move away (channel partner included), in action order."""
        return [int(m) for m in self.next_node[node, :WAIT] if m >= 0]

    # -- distances -----------------------------------------------------------------------------
    @cached_property
    def dist(self) -> np.ndarray:
        """int (N, N): shortest path length in moves between nodes (a breadth-first search from
        every node, compiled), -1 between nodes that no path joins; read-only."""
        return _frozen(_all_pairs_bfs(self.next_node))

    @cached_property
    def manhattan(self) -> np.ndarray:
        """float (N, N): eq. 3.3's D_M, across floors through the nearest channel (module doc);
        inf between floors that no channel joins; read-only."""
        channels = np.array(self.channels, dtype=np.int64).reshape(-1, 2)
        return _frozen(_manhattan(np.ascontiguousarray(self.cells), channels))

    @cached_property
    def content_hash(self) -> str:
        """SHA-256 (hex) of what training depends on: shelves, bays, delivery points, channels."""
        h = hashlib.sha256()
        h.update(f"{self.shelves.shape};".encode())
        h.update(np.packbits(self.shelves).tobytes())
        h.update(repr((self.bays, self.delivery, self.channels)).encode())
        return h.hexdigest()

    def to_text(self) -> str:
        """The library in the file format (header lines included)."""
        grids = [[["#" if s else "." for s in row] for row in floor] for floor in self.shelves]
        for f, r, c in self.bays:
            grids[f][r][c] = "S"
        for i, (f, r, c) in enumerate(self.delivery):
            grids[f][r][c] = DELIVERY_LETTERS[i]
        for r, c in self.channels:
            for g in grids:
                g[r][c] = "E"
        lines = [f"{k}: {v}" for k, v in self.metadata]
        for f, g in enumerate(grids):
            lines.append(f"floor: {f}")
            lines += ["".join(row) for row in g]
        return "\n".join(lines) + "\n"


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@numba.njit(cache=True)
def _bfs_into(next_node, source, out, queue):
    """Breadth-first search over ``next_node`` (int (N, A), -1 for no move) from ``source``:
    fills ``out`` (int (N,), all -1 on entry) with the moves to every node."""
    out[source] = 0
    queue[0] = source
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        for a in range(next_node.shape[1]):
            v = next_node[u, a]
            if v >= 0 and out[v] < 0:
                out[v] = out[u] + 1
                queue[tail] = v
                tail += 1


@numba.njit(cache=True)
def _all_pairs_bfs(next_node):
    """int (N, N): moves between every pair of nodes, one BFS per source, -1 where unreachable."""
    n = next_node.shape[0]
    out = np.empty((n, n), dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    for s in range(n):
        out[s, :] = -1
        _bfs_into(next_node, s, out[s], queue)
    return out


@numba.njit(cache=True)
def _manhattan(cells, channels):
    """float (N, N): eq. 3.3's D_M between the nodes at ``cells`` (int (N, 3) floor, row, col),
    through the nearest of ``channels`` (int (K, 2) row, col) between floors; inf with none."""
    n = cells.shape[0]
    out = np.empty((n, n), dtype=np.float64)
    via = np.empty((n, channels.shape[0]), dtype=np.int64)  # moves from each node to each channel
    for i in range(n):
        for k in range(channels.shape[0]):
            via[i, k] = abs(cells[i, 1] - channels[k, 0]) + abs(cells[i, 2] - channels[k, 1])
    for i in range(n):
        for j in range(n):
            if cells[i, 0] == cells[j, 0]:
                out[i, j] = abs(cells[i, 1] - cells[j, 1]) + abs(cells[i, 2] - cells[j, 2])
            else:
                best = np.inf
                for k in range(channels.shape[0]):
                    best = min(best, via[i, k] + 1 + via[j, k])
                out[i, j] = best
    return out


@numba.njit(cache=True)
def _component_labels(next_node):
    """int (N,): the connected component of every node (0, 1, ... in order of their first node)."""
    n = next_node.shape[0]
    dist = np.full(n, -1, dtype=np.int64)
    labels = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    k = 0
    for s in range(n):
        if labels[s] < 0:
            _bfs_into(next_node, s, dist, queue)
            for v in range(n):
                if dist[v] >= 0 and labels[v] < 0:
                    labels[v] = k
            k += 1
    return labels


LIBRARY_BYTES_PER_NODE_PAIR = 8 + 8
"""Bytes per (node, node) pair: the int64 `Library.dist` and the float64 `Library.manhattan`."""
LIBRARY_BYTES_PER_STATE = 8 * N_ACTIONS + 12
"""Bytes per dense state (`rules.n_states`) of training and running one policy: the float64
Q-table (40), the trainer's boolean visited sets (8: the table's, the level's, one per phase),
the stage-4 transfer's temporary (2.5) and the executor's visited set (1), rounded up. Checked
against the peak resident memory of loading, training (curriculum, episode_scale 0.002) and one
`executor.run_policy` on open 30 x 30 x 2 and 40 x 40 x 2 layouts: 378 MB measured for 389 MB
estimated, 609 to 753 MB for 763 MB."""


def _size_counts(library: "Library") -> tuple[int, int]:
    """(navigable cells, dense states of `rules.n_states`), from the shelves alone."""
    n_nodes = int(library.shelves.size - np.count_nonzero(library.shelves))
    return n_nodes, n_nodes * len(library.bays) * len(library.delivery) * N_TASK_STAGES * N_BITS


def estimate_library_bytes(library: "Library") -> int:
    """Bytes that the library's distance tables and the training of one Q-table on it hold at
    their peak, computed from its counts before anything is allocated."""
    n_nodes, n_states = _size_counts(library)
    return n_nodes * n_nodes * LIBRARY_BYTES_PER_NODE_PAIR + n_states * LIBRARY_BYTES_PER_STATE


def check_library_size(library: "Library", memory_budget_bytes: float = DEFAULT_MEMORY_BUDGET_BYTES,
                       source: str | None = None) -> int:
    """The library's navigable-cell count, after checking that its tables and one Q-table fit
    ``memory_budget_bytes`` (default 4 GB, the single-robot MDP's budget, with its message).

    Raises:
        MapError: naming the source, the layout's size, the bytes and the budget, when they would not fit.
    """
    n_nodes, n_states = _size_counts(library)
    floors, rows, cols = library.shelves.shape
    size = (f"{source or library.name}: library {library.name!r} ({floors} floor{'s' if floors > 1 else ''} of "
            f"{rows} x {cols} cells, {n_nodes:,} navigable, {len(library.bays)} bays, {len(library.delivery)} "
            f"delivery points) has {n_states:,} states and {n_nodes ** 2:,} pairs of navigable cells")
    check_memory_budget(size, estimate_library_bytes(library), memory_budget_bytes,
                        "a smaller layout or fewer bays and delivery points", error=MapError)
    return n_nodes


def _channel_side(r: int, c: int, rows: int, cols: int, where: str) -> int:
    """The action that leaves the grid from border cell (r, c): a channel's crossing move."""
    sides = [a for a, on in ((UP, r == 0), (DOWN, r == rows - 1), (LEFT, c == 0), (RIGHT, c == cols - 1)) if on]
    if len(sides) != 1:
        raise MapError(
            f"{where}: access channel at row {r}, col {c} must lie on exactly one side of the grid "
            f"border (it is on {len(sides)}), so that its crossing move is defined"
        )
    return sides[0]


CODES = {"#": "bookshelf", ".": "free", "S": "service bay", "E": "access channel"}


def parse_library(text: str, source: str = "<string>", name: str | None = None,
                  memory_budget_bytes: float = DEFAULT_MEMORY_BUDGET_BYTES) -> Library:
    """Parse library text (module doc); errors name ``source``, the 1-based line and column.

    The header is read by `qlmujoco.grid.split_header`, as a single-floor map's: a leading UTF-8
    byte-order mark is ignored and a key may appear once. The layout's size is checked
    (`check_library_size`) before any table over its cells is built.

    Raises:
        MapError: a repeated header key, a header after a grid, a floor out of order, an unknown
            character, ragged rows, a blank line inside a floor's grid, floors of different
            sizes, a duplicated or missing delivery letter, no bay, an unpaired or misplaced
            channel, a bad cell_size or name, a layout over the memory budget, or navigable
            cells cut off from the rest (the first bay, delivery point or channel among them is
            named, else the first cell).
    """
    metadata, header_line, body = split_header(text, source, body_keys=("floor",))
    meta = dict(metadata)
    cell_size = header_cell_size(meta, header_line, source)
    floors = _floor_rows(body, source)
    codes = _floor_codes(floors, source)
    at = _Positions(floors)
    bays = [tuple(int(v) for v in cell) for cell in np.argwhere(codes == ord("S"))]
    if not bays:
        raise MapError(f"{source}: no service bay (mark bays with 'S')")
    letters = _delivery_letters(codes, at, source)
    channel_cells = {f: [(int(r), int(c)) for r, c in np.argwhere(codes[f] == ord("E"))] for f in range(len(floors))}
    channels = _pair_channels({f: cells for f, cells in channel_cells.items() if cells}, len(floors),
                              codes.shape[1], codes.shape[2], at, source)
    library = Library(
        shelves=codes == ord("#"),
        bays=tuple(bays),
        delivery=tuple(letters[ch] for ch in sorted(letters)),
        channels=channels,
        cell_size=cell_size,
        name=header_name(meta, header_line, source, name, "library"),
        metadata=tuple(metadata),
    )
    check_library_size(library, memory_budget_bytes, source)
    _check_connected(library, at, source)
    return library


def _floor_rows(body: list[tuple[int, str]], source: str) -> list[tuple[int, list[tuple[int, str]]]]:
    """The body's floors: (line of ``floor: N``, [(line, row text)]), blank lines between floors skipped."""
    floors: list[tuple[int, list[tuple[int, str]]]] = []
    blank = 0  # line of a blank line after a grid row of the current floor
    for lineno, line in body:
        if not line:
            if floors and floors[-1][1]:
                blank = blank or lineno
            continue
        if ":" in line:
            key, value = (part.strip() for part in line.split(":", 1))
            if key != "floor":
                raise MapError(f"{source}:{lineno}: header line {line!r} after the first 'floor:' line")
            if value != str(len(floors)):
                raise MapError(f"{source}:{lineno}: expected 'floor: {len(floors)}' (floors in order from 0), got {line!r}")
            if len(floors) == MAX_FLOORS:
                raise MapError(f"{source}:{lineno}: at most {MAX_FLOORS} floors")
            floors.append((lineno, []))
            blank = 0
            continue
        if not floors:
            raise MapError(f"{source}:{lineno}:1: grid line before any 'floor: 0' line")
        if blank:
            raise MapError(f"{source}:{blank}: blank line inside the grid of floor {len(floors) - 1} (a floor's "
                           "rows must follow one another; remove the blank line)")
        floors[-1][1].append((lineno, line))
    if not floors:
        raise MapError(f"{source}: no floor (start each floor's grid with a 'floor: N' line)")
    for lineno, rows in floors:
        if not rows:
            raise MapError(f"{source}:{lineno}: floor has no grid lines")
    return floors


class _Positions:
    """(line, column) in the file of each cell (floor, row, col), for error messages."""

    def __init__(self, floors):
        self.lines = [[lineno for lineno, _ in rows] for _, rows in floors]

    def __call__(self, cell) -> tuple[int, int]:
        f, r, c = (int(v) for v in cell)
        return self.lines[f][r], c + 1


def _floor_codes(floors, source: str) -> np.ndarray:
    """uint8 (floors, rows, cols): the character code of every cell, after checking the floors'
    sizes and that every character is one of the format's."""
    first_line, first_text = floors[0][1][0]
    n_rows, n_cols = len(floors[0][1]), len(first_text)
    codes = np.empty((len(floors), n_rows, n_cols), dtype=np.uint8)
    for f, (flineno, rows) in enumerate(floors):
        if len(rows) != n_rows:
            raise MapError(f"{source}:{flineno}: floor {f} has {len(rows)} rows, floor 0 has {n_rows}")
        for lineno, line in rows:
            if len(line) != n_cols:
                raise MapError(
                    f"{source}:{lineno}: ragged row: {len(line)} cells where the first grid row "
                    f"(line {first_line}) has {n_cols}"
                )
        joined = "".join(line for _, line in rows)
        try:
            codes[f] = np.frombuffer(joined.encode("ascii"), dtype=np.uint8).reshape(n_rows, n_cols)
            bad = None
        except UnicodeEncodeError as exc:
            bad = exc.start
        if bad is None:
            known = np.isin(codes[f], np.frombuffer(("".join(CODES) + DELIVERY_LETTERS).encode(), dtype=np.uint8))
            bad = None if known.all() else int(np.flatnonzero(~known)[0])
        if bad is not None:
            r, c = divmod(bad, n_cols)
            lineno, line = rows[r]
            raise MapError(
                f"{source}:{lineno}:{c + 1}: unknown character {line[c]!r} (use '#' bookshelf, "
                "'.' free, 'S' service bay, 'E' access channel, 'a'..'z' delivery points)"
            )
    return codes


def _delivery_letters(codes: np.ndarray, at: _Positions, source: str) -> dict[str, Cell3]:
    """{letter: cell} of the delivery points, after checking each letter appears once, without gaps."""
    letters: dict[str, Cell3] = {}
    is_letter = (codes >= ord("a")) & (codes <= ord("z"))
    for cell in np.argwhere(is_letter):  # reading order
        cell = tuple(int(v) for v in cell)
        ch = chr(codes[cell])
        if ch in letters:
            (lineno, col), (l0, c0) = at(cell), at(letters[ch])
            raise MapError(
                f"{source}:{lineno}:{col}: delivery point {ch!r} appears twice (first at line {l0}, column {c0})"
            )
        letters[ch] = cell
    if not letters:
        raise MapError(f"{source}: no delivery point (mark them with 'a', 'b', ...)")
    for ch in DELIVERY_LETTERS[: DELIVERY_LETTERS.index(max(letters)) + 1]:
        if ch not in letters:
            raise MapError(f"{source}: delivery letters have a gap: {ch!r} is missing below {max(letters)!r}")
    return letters


def _check_connected(library: Library, at: _Positions, source: str) -> None:
    """MapError unless every navigable cell is reachable from every other. The working part is
    the component holding the most bays and delivery points (then the most cells); the first
    bay, delivery point or channel outside it is named, else its first cell."""
    labels = _component_labels(library.next_node)
    if labels.max() == 0:
        return
    special = [(f"service bay {i + 1}", c) for i, c in enumerate(library.bays)]
    special += [(f"delivery point {DELIVERY_LETTERS[i]!r}", c) for i, c in enumerate(library.delivery)]
    special += [(f"access channel at row {r}, col {c}", (f, r, c)) for r, c in library.channels
                for f in range(library.n_floors)]
    special_count = np.bincount([labels[library.node(c)] for _, c in special], minlength=labels.max() + 1)
    sizes = np.bincount(labels)
    main = max(range(len(sizes)), key=lambda k: (special_count[k], sizes[k], -k))
    outside = [(what, c) for what, c in sorted(special, key=lambda wc: wc[1]) if labels[library.node(c)] != main]
    if outside:
        what, cell = outside[0]
    else:
        what, cell = "cell", library.cell(int(np.flatnonzero(labels != main)[0]))
    lineno, col = at(cell)
    raise MapError(
        f"{source}:{lineno}:{col}: {what} (floor {cell[0]}, row {cell[1]}, col {cell[2]}) is cut off from the "
        f"rest of the library (the {int(sizes[main])} navigable cells joined to {int(special_count[main])} of "
        f"the {len(special)} bays, delivery points and channel cells): every navigable cell must be reachable"
    )


def _pair_channels(channel_cells, n_floors, n_rows, n_cols, at, source) -> tuple[tuple[int, int], ...]:
    """Check that every 'E' has a partner at the same cell of the other floor and lies on one side."""
    all_cells = sorted({rc for cells in channel_cells.values() for rc in cells})
    for r, c in all_cells:
        f0 = min(f for f, cells in channel_cells.items() if (r, c) in cells)
        lineno, col = at((f0, r, c))
        if n_floors != 2:
            raise MapError(f"{source}:{lineno}:{col}: access channel 'E' needs a second floor to lead to")
        for f in range(2):
            if (r, c) not in channel_cells.get(f, []):
                raise MapError(
                    f"{source}:{lineno}:{col}: access channel at row {r}, col {c} has no partner "
                    f"'E' at the same cell of floor {f}"
                )
        try:
            _channel_side(r, c, n_rows, n_cols, "")
        except MapError as exc:
            raise MapError(f"{source}:{lineno}:{col}{exc}") from None
    return tuple(all_cells)


def load_library(path: str | FilePath = "library_2floor",
                 memory_budget_bytes: float = DEFAULT_MEMORY_BUDGET_BYTES) -> Library:
    """Load a library file, or a shipped one by name (``"library_2floor"`` ->
    ``models/maps/fleet/library_2floor.txt``).

    Raises:
        MapError: naming the file: missing, a folder, unreadable, not UTF-8, or any error of
            `parse_library`.
    """
    p = FilePath(path)
    if not p.exists() and p.suffix == "" and (FLEET_MAPS_DIR / f"{p.name}.txt").exists():
        p = FLEET_MAPS_DIR / f"{p.name}.txt"
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        shipped = ", ".join(sorted(f.stem for f in FLEET_MAPS_DIR.glob("*.txt")))
        raise MapError(f"{path}: no such library file (shipped libraries: {shipped})") from None
    except UnicodeDecodeError as exc:
        raise MapError(f"{path}: not UTF-8 text ({exc})") from None
    except OSError as exc:  # a folder, no permission, an I/O error
        raise MapError(f"{path}: cannot read the library file ({exc.strerror or exc})") from None
    return parse_library(text, source=str(path), name=p.stem, memory_budget_bytes=memory_budget_bytes)
