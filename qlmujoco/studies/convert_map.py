"""Write a ROS map_server or MovingAI map in the package's own map format, for reuse.

    python -m experiments.convert_map FILE.yaml|FILE.map --cell-size 0.5 --targets R,C R,C ... -o map.txt

The conversion is `qlmujoco.map_import.import_map` (its docstring states every rule: thresholds,
negate, modes, unknown as obstacle, inflation by ``--robot-radius``, the cell rule, unreachable
cells). The written file loads with `qlmujoco.load_map` (or ``--map map.txt`` of any study) and
gives the same map: its header records the source and the conversion. It prints the converted
grid's size, its free cells and how many cells the conversion blocked.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path as FilePath

from . import commands
from qlmujoco.cli import OneLineParser
from qlmujoco.files import write_text
from qlmujoco.grid import MapError, check_name, parse_map
from qlmujoco.map_import import DEFAULT_ROBOT_RADIUS, import_map

from .grid_tours import _cell, _non_negative, _positive


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("convert_map"), description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="a ROS map_server .yaml (or .yml) file, or a MovingAI .map file")
    ap.add_argument("--cell-size", type=_positive, required=True, metavar="M", help="cell size of the grid, m")
    ap.add_argument("--targets", type=_cell, nargs="+", required=True, metavar="R,C",
                    help="targets as cells of the converted grid, in target order")
    ap.add_argument("--robot-radius", type=_non_negative, default=DEFAULT_ROBOT_RADIUS, metavar="M",
                    help=f"inflation radius, m (default {DEFAULT_ROBOT_RADIUS}: the Pioneer's turning sweep)")
    ap.add_argument("--tile-size", type=_positive, default=None, metavar="M",
                    help="size of a MovingAI tile, m (default: the cell size)")
    ap.add_argument("--keep-unreachable", action="store_true",
                    help="keep free cells cut off from the targets free (default: made obstacles)")
    ap.add_argument("--name", default=None, help="map name (default: the source's stem)")
    ap.add_argument("-o", "--out", type=FilePath, required=True, help="output map file (.txt)")
    args = ap.parse_args(argv)
    if args.out.exists() and args.out.is_dir():
        ap.error(f"--out {args.out}: is a folder, not a file")
    if args.name is not None:
        try:
            check_name(args.name, "--name")
        except MapError as exc:
            ap.error(str(exc))
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        grid_map = import_map(args.source, args.cell_size, args.targets, robot_radius=args.robot_radius,
                              tile_size=args.tile_size, keep_unreachable=args.keep_unreachable, name=args.name)
    except (MapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    header = (("name", grid_map.name), ("cell_size", f"{grid_map.cell_size!r}"))
    grid_map = replace(grid_map, metadata=header + grid_map.metadata)
    text = grid_map.to_text()
    again = parse_map(text, source=str(args.out))
    if again.content_hash != grid_map.content_hash:  # a guard on to_text, never expected
        raise RuntimeError("the converted map does not read back the same from its text")
    try:
        write_text(args.out, text)
    except OSError as exc:
        print(f"error: --out {args.out}: cannot write there ({exc.strerror or exc})", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {grid_map.rows} x {grid_map.cols} cells of {grid_map.cell_size:g} m, "
          f"{len(grid_map.free_cells)} free, {grid_map.n_targets} targets")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
