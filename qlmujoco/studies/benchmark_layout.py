"""Speed of loading a fleet layout: prints times, asserts nothing.

For open two-floor layouts of growing size (every cell navigable but the bays' and delivery
points' own, two channels) it times `qlmujoco.fleet.layout.parse_library` (the load: header,
grid, size check, the move table and connectivity) and the first use of each N x N table, `Library.dist` (a
compiled breadth-first search from every node) and `Library.manhattan`, beside the plain-Python
breadth-first search over `Library.neighbours` that the package used before (the baseline, run
up to ``--baseline-max`` cells per floor side, as the ratio of the two in one run). Then it times
the refusal of a 1000 x 1000 x 2 layout, whose tables would need terabytes, by the memory budget.

Run: ``python -m experiments.benchmark_layout [--sides 20 30 40 60]``. The compiled loops are
loaded (or compiled) on a small layout before any timing starts. The machine may be shared: the
load average is printed beside the times.
"""

from __future__ import annotations

import os
import string
import time

import numpy as np

from . import commands
from qlmujoco.cli import OneLineParser
from qlmujoco.fleet.layout import parse_library
from qlmujoco.grid import MapError


def open_layout(side: int, n_bays: int = 5, n_delivery: int = 15) -> str:
    """Two open ``side`` x ``side`` floors: bays along floor 0's first row, delivery points
    alternating between the floors along their middle row, channels at columns 2 and side - 3 of
    the last row."""
    if side < 2 * ((n_delivery + 1) // 2) + 2 or side < n_bays + 2:
        raise ValueError(f"side {side} is too small for {n_bays} bays and {n_delivery} delivery points")
    grids = [[["."] * side for _ in range(side)] for _ in range(2)]
    for i in range(n_bays):
        grids[0][0][1 + i] = "S"
    for i in range(n_delivery):
        grids[i % 2][side // 2][1 + 2 * (i // 2)] = string.ascii_lowercase[i]
    for c in (2, side - 3):
        for g in grids:
            g[side - 1][c] = "E"
    lines = [f"name: open_{side}"]
    for f, g in enumerate(grids):
        lines += [f"floor: {f}"] + ["".join(row) for row in g]
    return "\n".join(lines) + "\n"


def python_bfs(library) -> np.ndarray:
    """The baseline: all-pairs distances by a breadth-first search per source in plain Python."""
    from collections import deque

    out = np.full((library.n_nodes, library.n_nodes), -1, dtype=np.int64)
    for s in range(library.n_nodes):
        out[s, s] = 0
        queue = deque([s])
        while queue:
            u = queue.popleft()
            for v in library.neighbours(u):
                if out[s, v] < 0:
                    out[s, v] = out[s, u] + 1
                    queue.append(v)
    return out


def bench_side(side: int, baseline: bool) -> None:
    text = open_layout(side)
    t0 = time.perf_counter()
    library = parse_library(text)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    library.dist
    t_dist = time.perf_counter() - t0
    t0 = time.perf_counter()
    library.manhattan
    t_man = time.perf_counter() - t0
    line = (f"{side:>4} x {side} x 2, {library.n_nodes:>6,} cells: load {t_load:6.3f} s, then dist {t_dist:6.3f} s "
            f"and manhattan {t_man:6.3f} s; all {t_load + t_dist + t_man:6.3f} s")
    if baseline:
        t0 = time.perf_counter()
        reference = python_bfs(library)
        t_py = time.perf_counter() - t0
        same = "same table" if np.array_equal(reference, library.dist) else "TABLES DIFFER"
        line += f"; plain-Python BFS {t_py:7.2f} s ({t_py / t_dist:,.0f}x the compiled one, {same})"
    print(line, flush=True)


def bench_refusal(side: int = 1000) -> None:
    text = open_layout(side)
    t0 = time.perf_counter()
    try:
        parse_library(text, source=f"open_{side}.txt")
        print(f"{side} x {side} x 2 was accepted (not expected with the default budget)")
    except MapError as exc:
        print(f"{side} x {side} x 2 refused in {time.perf_counter() - t0:.3f} s: {exc}")


def main(argv=None) -> None:
    ap = OneLineParser(prog=commands.prog("benchmark_layout"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--sides", type=int, nargs="+", default=[20, 30, 40, 60], help="floor sides (default 20 30 40 60)")
    ap.add_argument("--baseline-max", type=int, default=30,
                    help="largest side the plain-Python baseline runs on (default 30: about a minute)")
    args = ap.parse_args(argv)
    if any(s < 18 for s in args.sides):
        ap.error("--sides must be at least 18 (room for 5 bays and 15 delivery points)")
    t0 = time.perf_counter()
    parse_library(open_layout(18)).dist  # compile or load the kernels
    library = parse_library(open_layout(18))
    library.manhattan
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s; load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs")
    for side in args.sides:
        bench_side(side, side <= args.baseline_max)
    bench_refusal()


if __name__ == "__main__":
    main()
