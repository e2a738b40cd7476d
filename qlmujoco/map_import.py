"""Maps from real robots: ROS ``map_server`` occupancy grids and MovingAI benchmark maps, as `GridMap`.

Both are read into a pixel occupancy (free or blocked, each pixel ``resolution`` metres square),
then converted to the package's grid at a chosen cell size (`grid_from_pixels`), and the targets,
given as cells of the converted grid, are checked.

ROS ``map_server`` (the YAML file and its PGM/PNG image; ROS wiki, "map_server", Map format). Keys:
``image`` (relative to the YAML file's folder), ``resolution`` (m per pixel), ``origin`` (x, y,
yaw of the lower-left pixel in the map frame), ``occupied_thresh``, ``free_thresh``, ``negate``
(0 or 1, or true/false), ``mode`` (``trinary``, the default, ``scale`` or ``raw``). A pixel's value
``x`` is the mean of its colour channels, 0..255 (alpha left out; a 16-bit grey image is scaled to
8 bits, a palette image read through its colours). With ``negate`` 0 its occupancy is
``p = (255 - x) / 255``, with 1 ``p = x / 255``. Then, as map_server does:

* ``trinary``: ``p > occupied_thresh`` occupied, ``p < free_thresh`` free, anything else unknown;
* ``scale``: the same, except that a pixel with any transparency (alpha < 255) is unknown and the
  values in between are graded occupancies, not unknown;
* ``raw``: the value itself is the occupancy in percent, the thresholds unused (ROS wiki,
  "map_server", Value Interpretation: "this mode will output x for each pixel"; Nav2's map_server:
  0 free, 1 to 100 occupied, 101 and above unknown). The value is the integer mean of the
  channels, as map_server computes it, flipped to ``255 - x`` by ``negate``: **free exactly where
  it is 0**, occupied (graded) from 1 to 100, unknown above.

A pixel is **free only where map_server would give it occupancy 0**; occupied, unknown and scale
mode's graded pixels all block (unknown space is an obstacle: nothing says the robot may drive there).

MovingAI (Sturtevant, "Benchmarks for Grid-Based Pathfinding", IEEE TCIAIG 4(2), 2012; the format of
the MAPF benchmark's warehouse maps): ``type NAME``, ``height H``, ``width W``, ``map``, then H rows
of W characters. ``.`` and ``G`` (ground) and ``S`` (swamp, passable from ground) are free; ``@``
and ``O`` (out of bounds), ``T`` (trees) and ``W`` (water, not passable from ground) block. The League
of Robot Runners' warehouse maps add ``E`` (an endpoint: a free cell where tasks start or end; their
``S`` marks storage faces, free as MovingAI's swamp is), so ``E`` is free too
(`qlmujoco.warehouse.league` reads their problems with the start kit's own rule). A tile
is ``tile_size`` metres (default: the cell size, one tile per cell).

Conversion to cells (`grid_from_pixels`), image row 0 (the top) becoming grid row 0:

1. **Inflation**: every pixel whose centre lies within ``robot_radius`` of a blocked pixel's centre
   blocks too (default `DEFAULT_ROBOT_RADIUS`, the Pioneer's turning sweep).
2. **Cells**: cell ``(r, c)`` covers the pixels whose square overlaps the cell's square (``cell_size
   / resolution`` pixels a side, need not be whole); the cell is free only if every one of them is
   free after inflation. The robot's centre only ever lies inside the squares of the free cells it
   drives between, so it keeps ``robot_radius`` from every blocked pixel. Cells that reach past the
   image count the pixels outside as unknown (blocked).
3. **Reach**: free cells that no 4-connected path of free cells joins to the first target become
   obstacles (``keep_unreachable=False``; they could never be part of a tour), and a target cut off
   from the first one is an error that says the free space split (inflation can close a doorway).

The grid frame: x along the image's rows downwards, y along its columns. A ROS map point (X, Y)
is at x = top - Y, y = X - origin_x, with top = origin_y + height * resolution (yaw ignored, as
much of ROS does); the converted map's metadata records it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Sequence

import numpy as np

from .grid import Cell, GridMap, MapError, load_map, safe_name

DEFAULT_ROBOT_RADIUS = 0.2725
"""Inflation radius, m: the disc the Pioneer 3-DX sweeps turning in place (`qlmujoco.scene.SWEEP_RADIUS`,
from the chassis mesh)."""
ROS_SUFFIXES = (".yaml", ".yml")
MOVINGAI_SUFFIX = ".map"
ROS_MODES = ("trinary", "scale", "raw")
MOVINGAI_FREE = ".GSE"
MOVINGAI_BLOCKED = "@OTW"


# ----------------------------------------------------------------------------------------------
# ROS map_server


@dataclass(frozen=True)
class RosMapInfo:
    """The fields of a map_server YAML file (see the module docstring)."""

    yaml_path: FilePath
    image: FilePath
    resolution: float
    origin: tuple[float, float, float]
    occupied_thresh: float
    free_thresh: float
    negate: bool
    mode: str


def _yaml_fields(path: FilePath, text: str) -> tuple[dict, dict[str, int]]:
    """(top-level mapping, line of each key) of a YAML text; MapError naming line and column."""
    import yaml

    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        raise MapError(f"{where}: not valid YAML ({getattr(exc, 'problem', None) or exc})") from None
    if not isinstance(data, dict) or node is None:
        raise MapError(f"{path}: not a map_server YAML file (expected key: value lines)")
    lines: dict[str, int] = {}
    for k, _ in node.value:
        key, line = str(k.value), k.start_mark.line + 1
        if key in lines:  # PyYAML keeps the last silently; the package's own map format refuses a repeat
            raise MapError(f"{path}:{line}: key {key!r} given twice (first on line {lines[key]}); give each key once")
        lines[key] = line
    return data, lines


def read_ros_yaml(path: str | FilePath) -> RosMapInfo:
    """The checked fields of a map_server YAML file.

    Raises:
        MapError: naming the file and line: unreadable, not YAML, a missing or bad key (resolution
            not positive, thresholds outside [0, 1] or free above occupied, an unknown mode, a
            malformed origin), an image that does not exist.
    """
    path = FilePath(path)
    text = _read_text(path)
    data, lines = _yaml_fields(path, text)

    def where(key):
        return f"{path}:{lines[key]}" if key in lines else str(path)

    for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh", "negate"):
        if key not in data:
            raise MapError(f"{path}: missing required key {key!r} (map_server needs image, resolution, origin, "
                           "occupied_thresh, free_thresh, negate)")

    def number(key, low, high, open_low=False):
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not (
                (v > low if open_low else v >= low) and v <= high):
            span = f"{'(' if open_low else '['}{low:g}, {high:g}]"
            raise MapError(f"{where(key)}: {key} must be a number in {span}, got {v!r}")
        return float(v)

    resolution = number("resolution", 0.0, math.inf, open_low=True)
    occupied = number("occupied_thresh", 0.0, 1.0)
    free = number("free_thresh", 0.0, 1.0)
    if free > occupied:
        raise MapError(f"{where('free_thresh')}: free_thresh {free:g} is above occupied_thresh {occupied:g}")
    origin = data["origin"]
    if not (isinstance(origin, list) and len(origin) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin)):
        raise MapError(f"{where('origin')}: origin must be [x, y, yaw], three numbers, got {origin!r}")
    negate = data["negate"]
    if negate not in (0, 1, True, False):
        raise MapError(f"{where('negate')}: negate must be 0 or 1, got {negate!r}")
    mode = str(data.get("mode", "trinary"))
    if mode not in ROS_MODES:
        raise MapError(f"{where('mode')}: mode must be one of {', '.join(ROS_MODES)}, got {mode!r}")
    if not isinstance(data["image"], str) or not data["image"]:
        raise MapError(f"{where('image')}: image must be a file name, got {data['image']!r}")
    image = (path.parent / data["image"]).resolve() if not FilePath(data["image"]).is_absolute() else FilePath(data["image"])
    if not image.is_file():
        raise MapError(f"{where('image')}: image {data['image']!r}: no such file ({image})")
    return RosMapInfo(path, image, resolution, tuple(float(v) for v in origin), occupied, free, bool(negate), mode)


def _read_image(info: RosMapInfo) -> tuple[np.ndarray, np.ndarray | None]:
    """(value 0..255 float (H, W): the mean of the colour channels; alpha 0..255 or None)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(info.image) as img:
            img.load()
            mode = img.mode
            if mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
                mode = img.mode
            if mode == "1":
                img = img.convert("L")
                mode = "L"
            a = np.asarray(img)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise MapError(f"{info.yaml_path}: image {info.image.name!r}: cannot read it as an image ({exc})") from None
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        return np.clip(a.astype(np.float64) / 257.0, 0, 255), None
    if mode == "L":
        return a.astype(np.float64), None
    if mode in ("LA", "RGBA"):
        return a[..., :-1].astype(np.float64).mean(axis=2), a[..., -1].astype(np.float64)
    if mode == "RGB":
        return a.astype(np.float64).mean(axis=2), None
    raise MapError(f"{info.yaml_path}: image {info.image.name!r}: pixel mode {mode!r} is not supported "
                   "(use 8- or 16-bit grey, RGB, or either with alpha)")


FREE, OCCUPIED, UNKNOWN = 0, 1, 2


def ros_pixel_classes(info: RosMapInfo) -> np.ndarray:
    """Each pixel FREE, OCCUPIED or UNKNOWN under map_server's rules (module docstring): uint8 (H, W),
    image row 0 first."""
    x, alpha = _read_image(info)
    if info.mode == "raw":
        # map_server's raw value: the channels' integer mean (negated first: 255 - it), published as
        # the occupancy itself, thresholds unused: 0 free, 1..100 occupied (graded), above 100 unknown.
        v = np.floor(x + 1e-9)
        if info.negate:
            v = 255.0 - v
        classes = np.full(x.shape, UNKNOWN, dtype=np.uint8)
        classes[v == 0] = FREE
        classes[(v >= 1) & (v <= 100)] = OCCUPIED
        return classes
    if info.negate:
        x = 255.0 - x
    classes = np.full(x.shape, UNKNOWN, dtype=np.uint8)
    p = (255.0 - x) / 255.0
    classes[p > info.occupied_thresh] = OCCUPIED
    classes[p < info.free_thresh] = FREE
    if info.mode == "scale":
        classes[(classes == UNKNOWN)] = OCCUPIED  # graded occupancy: not free
        if alpha is not None:
            classes[alpha < 255] = UNKNOWN
    return classes


# ----------------------------------------------------------------------------------------------
# MovingAI


def read_movingai(path: str | FilePath) -> np.ndarray:
    """bool (height, width), True where a MovingAI ``.map`` tile blocks (module docstring).

    Raises:
        MapError: naming file, line and column: a missing or bad ``type``/``height``/``width``/``map``
            line, too few or too many rows, a row of the wrong width, an unknown character.
    """
    path = FilePath(path)
    lines = _read_text(path).splitlines()
    header = {}
    for lineno, key in enumerate(("type", "height", "width"), start=1):
        line = lines[lineno - 1].strip() if len(lines) >= lineno else ""
        word, _, value = line.partition(" ")
        if word != key or not value.strip():
            raise MapError(f"{path}:{lineno}: expected '{key} {'NAME' if key == 'type' else 'N'}', got {line!r}")
        if key != "type":
            if not value.strip().isdigit() or int(value) < 1:
                raise MapError(f"{path}:{lineno}: {key} must be a whole number of at least 1, got {value.strip()!r}")
            header[key] = int(value)
    if len(lines) < 4 or lines[3].strip() != "map":
        raise MapError(f"{path}:4: expected 'map', got {lines[3].strip() if len(lines) >= 4 else ''!r}")
    height, width = header["height"], header["width"]
    rows = [line.rstrip("\r\n") for line in lines[4:]]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) < height:
        raise MapError(f"{path}: {len(rows)} map rows after line 4, but line 2 says height {height}")
    if len(rows) > height:
        raise MapError(f"{path}:{5 + height}: a map row past the height {height} that line 2 gives")
    blocked = np.zeros((height, width), dtype=bool)
    for r, row in enumerate(rows):
        lineno = 5 + r
        if len(row) != width:
            raise MapError(f"{path}:{lineno}: {len(row)} characters, but line 3 says width {width}")
        for c, ch in enumerate(row):
            if ch in MOVINGAI_BLOCKED:
                blocked[r, c] = True
            elif ch not in MOVINGAI_FREE:
                raise MapError(f"{path}:{lineno}:{c + 1}: unknown character {ch!r} (MovingAI: '.', 'G', 'S' free, "
                               "and the League's 'E'; '@', 'O', 'T', 'W' blocked)")
    return blocked


# ----------------------------------------------------------------------------------------------
# Conversion


def inflate(blocked: np.ndarray, radius_px: float) -> np.ndarray:
    """``blocked`` grown by a disc: True at every pixel whose centre is within ``radius_px`` pixels
    of a True pixel's centre. Row by row of the disc: a run of half-width ``floor(sqrt(R^2 - dy^2))``
    along each row (prefix sums), shifted by ``dy``."""
    if radius_px < 1:
        return blocked.copy()
    h, w = blocked.shape
    reach = int(math.floor(radius_px))
    padded = np.pad(blocked.astype(np.int32), ((0, 0), (reach + 1, reach)), constant_values=0)
    prefix = np.cumsum(padded, axis=1)
    runs = {}
    out = np.zeros_like(blocked)
    for dy in range(-reach, reach + 1):
        half = int(math.floor(math.sqrt(radius_px * radius_px - dy * dy)))
        if half not in runs:
            cols = np.arange(w) + reach + 1
            runs[half] = (prefix[:, cols + half] - prefix[:, cols - half - 1]) > 0
        run = runs[half]
        if dy >= 0:
            out[dy:] |= run[: h - dy]
        else:
            out[:dy] |= run[-dy:]
    return out


def grid_from_pixels(blocked: np.ndarray, resolution: float, cell_size: float, robot_radius: float) -> np.ndarray:
    """Obstacle cells (bool (rows, cols)) of a pixel occupancy at ``cell_size`` metres per cell: the
    inflation and cell rules of the module docstring."""
    if not cell_size > 0 or not resolution > 0 or not robot_radius >= 0:
        raise ValueError(f"cell size and resolution must be positive and the robot radius non-negative, got "
                         f"{cell_size}, {resolution}, {robot_radius}")
    k = cell_size / resolution  # pixels per cell
    h, w = blocked.shape
    check_conversion_size(h, w, resolution, cell_size)
    inflated = inflate(blocked, robot_radius / resolution)
    rows, cols = int(math.ceil(h / k - 1e-9)), int(math.ceil(w / k - 1e-9))
    prefix = np.zeros((h + 1, w + 1), dtype=np.int64)
    prefix[1:, 1:] = inflated.astype(np.int64).cumsum(0).cumsum(1)
    r0 = np.floor(np.arange(rows) * k + 1e-9).astype(np.int64)
    r1 = np.ceil((np.arange(rows) + 1) * k - 1e-9).astype(np.int64)
    c0 = np.floor(np.arange(cols) * k + 1e-9).astype(np.int64)
    c1 = np.ceil((np.arange(cols) + 1) * k - 1e-9).astype(np.int64)
    beyond = (r1 > h)[:, None] | (c1 > w)[None, :]  # a cell reaching past the image: unknown there
    r1, c1 = np.minimum(r1, h), np.minimum(c1, w)
    count = (prefix[r1][:, c1] - prefix[r0][:, c1] - prefix[r1][:, c0] + prefix[r0][:, c0])
    return (count > 0) | beyond


CONVERSION_BYTES_PER_CELL = 48
"""Peak bytes per converted cell of `grid_from_pixels` (its int64 corner gathers and the result)."""


def check_conversion_size(h: int, w: int, resolution: float, cell_size: float,
                          budget_bytes: float | None = None) -> None:
    """Refuse, before any allocation, a cell size that makes no grid or too large a one.

    Raises:
        ValueError: the cell is larger than the map (every cell would reach past it), or the grid
            would need more than ``budget_bytes`` (default: the MDP's, `mdp.DEFAULT_MEMORY_BUDGET_BYTES`)
            to convert.
    """
    from .mdp import DEFAULT_MEMORY_BUDGET_BYTES

    budget = DEFAULT_MEMORY_BUDGET_BYTES if budget_bytes is None else budget_bytes
    side = min(h, w) * resolution
    if cell_size > side + 1e-12:
        raise ValueError(f"cell size (--cell-size) {cell_size:g} m is larger than the map itself ({w * resolution:g} x "
                         f"{h * resolution:g} m); at most {side:g} m")
    k = cell_size / resolution
    rows, cols = math.ceil(h / k - 1e-9), math.ceil(w / k - 1e-9)
    need = rows * cols * CONVERSION_BYTES_PER_CELL + (h + 1) * (w + 1) * 24
    if need > budget:
        raise ValueError(f"cell size (--cell-size) {cell_size:g} m makes a {rows:,} x {cols:,} grid of the "
                         f"{w * resolution:g} x {h * resolution:g} m map, about {need / 1e9:.1f} GB to convert, above "
                         f"the memory budget of {budget / 1e9:.2f} GB; choose a larger cell size")


def _read_text(path: FilePath) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise MapError(f"{path}: no such map file") from None
    except UnicodeDecodeError as exc:
        raise MapError(f"{path}: not UTF-8 text ({exc})") from None
    except OSError as exc:
        raise MapError(f"{path}: cannot read the map file ({exc.strerror or exc})") from None


def is_imported_format(path: str | FilePath) -> bool:
    """True for a file this module converts (``.yaml``, ``.yml``, ``.map``)."""
    return FilePath(path).suffix.lower() in ROS_SUFFIXES + (MOVINGAI_SUFFIX,)


def import_map(path: str | FilePath, cell_size: float, targets: Sequence[Cell], *,
               robot_radius: float = DEFAULT_ROBOT_RADIUS, tile_size: float | None = None,
               keep_unreachable: bool = False, name: str | None = None) -> GridMap:
    """A ROS map_server YAML (``.yaml``/``.yml``) or MovingAI (``.map``) map as a `GridMap` of
    ``cell_size`` metres per cell with ``targets`` (cells of the converted grid, in target order).

    Raises:
        MapError: naming the file: any error of the readers, a target outside the converted grid,
            on an obstacle cell after conversion, or cut off from the first target.
        ValueError: a non-positive cell size or tile size, or a negative robot radius.
    """
    path = FilePath(path)
    suffix = path.suffix.lower()
    if not (cell_size > 0 and math.isfinite(cell_size)):
        raise ValueError(f"cell size must be a positive number of metres, got {cell_size!r}")
    if not (robot_radius >= 0 and math.isfinite(robot_radius)):
        raise ValueError(f"robot radius must be a non-negative number of metres, got {robot_radius!r}")
    if suffix in ROS_SUFFIXES:
        if tile_size is not None:
            raise ValueError(f"{path}: --tile-size (tile_size) applies to MovingAI .map files only; a ROS map's pixel "
                             "size is its YAML's resolution")
        info = read_ros_yaml(path)
        classes = ros_pixel_classes(info)
        blocked, resolution = classes != FREE, info.resolution
        top = info.origin[1] + classes.shape[0] * info.resolution
        meta = [("source", f"ROS map_server {path.name} ({info.image.name}, {classes.shape[1]} x {classes.shape[0]} "
                           f"pixels of {info.resolution:g} m, mode {info.mode}, negate {int(info.negate)}, "
                           f"thresholds free < {info.free_thresh:g}, occupied > {info.occupied_thresh:g})"),
                ("frame", f"x = {top:g} - Y_ros, y = X_ros {'-' if info.origin[0] >= 0 else '+'} "
                          f"{abs(info.origin[0]):g} (m; origin yaw {info.origin[2]:g} ignored)")]
    elif suffix == MOVINGAI_SUFFIX:
        blocked = read_movingai(path)
        resolution = cell_size if tile_size is None else tile_size
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"tile size must be a positive number of metres, got {tile_size!r}")
        meta = [("source", f"MovingAI {path.name} ({blocked.shape[0]} x {blocked.shape[1]} tiles of {resolution:g} m)")]
    else:
        raise MapError(f"{path}: not a map this package converts (.yaml or .yml for ROS map_server, .map for MovingAI)")
    obstacles = grid_from_pixels(blocked, resolution, cell_size, robot_radius)
    meta.append(("conversion", f"robot radius {robot_radius:g} m inflated; a cell is free only if every pixel it "
                               "overlaps is free after inflation; unknown is an obstacle"
                               + ("" if keep_unreachable else "; free cells cut off from the targets made obstacles")))
    return _with_targets(path, obstacles, targets, cell_size, name or safe_name(path.stem), meta, keep_unreachable)


def _with_targets(path: FilePath, obstacles: np.ndarray, targets: Sequence[Cell], cell_size: float, name: str,
                  meta: list, keep_unreachable: bool) -> GridMap:
    rows, cols = obstacles.shape
    targets = [(int(r), int(c)) for r, c in targets]
    if not targets:
        raise MapError(f"{path}: no target given (--targets ROW,COL ...: cells of the converted {rows} x {cols} grid)")
    for i, (r, c) in enumerate(targets, start=1):
        if not (0 <= r < rows and 0 <= c < cols):
            raise MapError(f"{path}: target {i} at {(r, c)} lies outside the converted {rows} x {cols} grid")
        if obstacles[r, c]:
            raise MapError(f"{path}: target {i} at {(r, c)} is an obstacle cell after conversion (an occupied or "
                           "unknown pixel lies in the cell or within the robot's radius of it)")
    if len(set(targets)) != len(targets):
        raise MapError(f"{path}: two targets share a cell")
    grid_map = GridMap(obstacles=obstacles, targets=tuple(targets), cell_size=cell_size, name=name,
                       metadata=tuple(meta))
    region = grid_map.target_region_mask
    for i, cell in enumerate(targets, start=1):
        if not region[cell]:
            raise MapError(f"{path}: target {i} at {cell} is cut off from target 1 in the converted grid: the free "
                           "space splits there (inflation by the robot's radius can close a passage)")
    if keep_unreachable:
        return grid_map
    return GridMap(obstacles=obstacles | ~region, targets=grid_map.targets, cell_size=cell_size, name=name,
                   metadata=tuple(meta))


def parse_cell(text: str) -> Cell:
    """``"R,C"`` -> (R, C); ValueError when it is not two whole numbers."""
    parts = text.split(",")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"{text!r} is not ROW,COL (two whole numbers, 0-based)")
    return int(parts[0]), int(parts[1])


def load_any_map(path: str, cell_size: float | None = None, targets: Sequence[Cell] | None = None, *,
                 robot_radius: float | None = None, tile_size: float | None = None) -> GridMap:
    """A map in the package's format (a file or a shipped name: `grid.load_map`), or an imported one
    (`import_map`, which needs ``cell_size`` and ``targets``).

    Raises:
        MapError: as the loaders; an imported map without a cell size or targets; conversion options
            given for a map in the package's format (it has its own cell size and targets).
    """
    if is_imported_format(path):
        missing = [o for o, v in (("--cell-size", cell_size), ("--targets", targets)) if not v]
        if missing:
            raise MapError(f"{path}: an imported map needs {' and '.join(missing)} (cell size in metres; targets as "
                           "ROW,COL cells of the converted grid)")
        return import_map(path, cell_size, targets,
                          robot_radius=DEFAULT_ROBOT_RADIUS if robot_radius is None else robot_radius,
                          tile_size=tile_size)
    given = [o for o, v in (("--cell-size", cell_size), ("--targets", targets), ("--robot-radius", robot_radius),
                            ("--tile-size", tile_size)) if v is not None]
    if given:
        raise MapError(f"{path}: {', '.join(given)} apply to imported maps (.yaml, .yml, .map); a map in the package's "
                       "format has its own cell size and targets")
    return load_map(path)
