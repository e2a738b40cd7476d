"""Seeded warehouse-like layouts: shelf blocks in rows, aisles between them, cross-aisles, a free
border, and targets on the pick faces, so that a map can grow while its structure stays the same.

`warehouse_layout` builds a `GridMap` of ``rows x cols`` cells::

    border      free cells along the grid's edge (a perimeter aisle; the grid border is a wall)
    shelf block a solid rectangle of ``shelf_depth`` rows by ``shelf_length`` columns (two racks
                back to back when the depth is 2)
    aisle       ``aisle_width`` free rows between two rows of blocks, running the whole width
    cross-aisle ``cross_aisle_width`` free columns between two blocks of a row, running the whole
                height of the band of blocks

Bands of blocks start after the border and repeat every ``shelf_depth + aisle_width`` rows; a band
that would not leave an aisle before the border is not placed (that space stays free), and
likewise blocks along a band. The seed draws which blocks are left out (each with probability
``block_gap_probability``: a staging area) and the targets: distinct free cells next to a shelf
(a pick face), drawn uniformly; from every free cell when there are fewer pick faces than
targets. Every free cell is joined to every other: each free cell of a band lies in a column of
free cells that reaches an aisle or the border, and the aisles and the border are whole rows and
columns of free cells.

The dissertation's maps (LARS 2023 maps 1 and 2, the CBA 2022 library floor) are not instances
of this family: they were drawn to hold U-shaped obstacles and narrow passages that trap
potential-field planners (dissertation section 2.2.1), not repeating racks. The family follows the
warehouse maps of the MAPF benchmark (Stern et al., "Multi-Agent Pathfinding: Definitions,
Variants, and Benchmarks", SoCS 2019: blocks of shelves with aisles and cross-aisles around them).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .grid import GridMap, MapError


@dataclass(frozen=True)
class WarehouseParams:
    """The layout family's parameters (cells; see the module docstring for each part)."""

    shelf_depth: int = 2
    shelf_length: int = 6
    aisle_width: int = 2
    cross_aisle_width: int = 2
    border: int = 1
    block_gap_probability: float = 0.1

    def __post_init__(self) -> None:
        for name in ("shelf_depth", "shelf_length", "aisle_width", "cross_aisle_width", "border"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"WarehouseParams.{name} must be an integer of at least 1, got {value!r}")
        if not 0 <= self.block_gap_probability < 1:
            raise ValueError(f"WarehouseParams.block_gap_probability must be in [0, 1), got {self.block_gap_probability!r}")


def _starts(n: int, border: int, block: int, gap: int) -> list[int]:
    """First index of each block along an axis of ``n`` cells: blocks of ``block`` cells every
    ``block + gap``, from ``border`` on, each followed by at least ``min(gap, border)`` free cells."""
    out, i = [], border
    while i + block + border <= n:
        out.append(i)
        i += block + gap
    return out


def warehouse_obstacles(rows: int, cols: int, params: WarehouseParams, rng: np.random.Generator) -> np.ndarray:
    """The shelf cells of a ``rows x cols`` layout: bool (rows, cols)."""
    obstacles = np.zeros((rows, cols), dtype=bool)
    for r in _starts(rows, params.border, params.shelf_depth, params.aisle_width):
        for c in _starts(cols, params.border, params.shelf_length, params.cross_aisle_width):
            if rng.random() >= params.block_gap_probability:
                obstacles[r:r + params.shelf_depth, c:c + params.shelf_length] = True
    return obstacles


def pick_faces(obstacles: np.ndarray) -> np.ndarray:
    """bool (rows, cols): free cells with a shelf among their four neighbours."""
    near = np.zeros_like(obstacles)
    near[1:] |= obstacles[:-1]
    near[:-1] |= obstacles[1:]
    near[:, 1:] |= obstacles[:, :-1]
    near[:, :-1] |= obstacles[:, 1:]
    return near & ~obstacles


def warehouse_layout(rows: int, cols: int, n_targets: int, seed: int, params: WarehouseParams = WarehouseParams(),
                     cell_size: float = 0.5, name: str | None = None) -> GridMap:
    """A seeded warehouse layout with ``n_targets`` targets (see the module docstring).

    The same arguments give the same map. Its name is ``wh_<rows>x<cols>_k<targets>_s<seed>``
    unless ``name`` is given; its metadata records the generator's parameters.

    Raises:
        MapError: fewer free cells than targets, or sizes below 1.
    """
    if rows < 1 or cols < 1 or n_targets < 1:
        raise MapError(f"warehouse_layout: rows, cols and n_targets must be at least 1, got {rows}, {cols}, {n_targets}")
    rng = np.random.default_rng(seed)
    obstacles = warehouse_obstacles(rows, cols, params, rng)
    faces = np.flatnonzero(pick_faces(obstacles))
    pool = faces if faces.size >= n_targets else np.flatnonzero(~obstacles)
    if pool.size < n_targets:
        raise MapError(f"warehouse_layout: {rows} x {cols} has {pool.size} free cells, fewer than {n_targets} targets")
    chosen = rng.choice(pool, size=n_targets, replace=False)
    targets = tuple((int(i) // cols, int(i) % cols) for i in chosen)
    meta = (("generator", "qlmujoco.layouts.warehouse_layout"), ("seed", str(seed)),
            ("params", " ".join(f"{k}={v}" for k, v in asdict(params).items())))
    return GridMap(obstacles=obstacles, targets=targets, cell_size=cell_size,
                   name=name or f"wh_{rows}x{cols}_k{n_targets}_s{seed}", metadata=meta)
