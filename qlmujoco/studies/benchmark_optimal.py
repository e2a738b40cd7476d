"""Speed of the exact optimum from every start: prints times, asserts only that both ways agree.

The exact optimum of a multi-target grid MDP (`qlmujoco.exact`) was once a Dijkstra search per
start pose (`exact.optimal_actions`); it is now one backward pass over the whole state space
(`exact.optimal_costs`) and a walk along the cost-to-go from each start
(`exact.optimal_actions_from_costs`). This benchmark times both on a walled room with many
targets, whose state space (cells x headings x visited-target subsets) is large enough for the
difference to show: the per-start search on a seeded sample of ``--sample`` starts (extrapolated
to all of them, the baseline), against the pass plus every walk (measured), as the ratio of the
two in one run. The sampled starts' optimal costs must equal the pass's (the run stops otherwise).

Run: ``python -m experiments.benchmark_optimal [--targets 12] [--sample 6]``. The kernels are
loaded (or compiled) before any timing starts; the load average is printed beside the times.
"""

from __future__ import annotations

import os
import time

import numpy as np

from . import commands
from .common import OneLineParser, count

ROOM_ROWS, ROOM_COLS = 12, 20
ROOM_TARGETS = ((1, 1), (1, 9), (1, 18), (3, 4), (3, 14), (5, 2), (5, 10), (5, 17), (8, 6), (8, 13), (10, 1), (10, 18))
"""A 12 x 20 walled room with a short inner wall (column 7, rows 3 to 6) and up to 12 targets."""


def room_map(n_targets: int = len(ROOM_TARGETS)):
    """The benchmark's room with its first ``n_targets`` targets, as a `qlmujoco.grid` map."""
    from qlmujoco.grid import parse_map

    rows = [["#"] * ROOM_COLS] + [["#"] + ["."] * (ROOM_COLS - 2) + ["#"] for _ in range(ROOM_ROWS - 2)] + [["#"] * ROOM_COLS]
    for r in (3, 4, 5, 6):
        rows[r][7] = "#"
    targets = " ".join(f"{r},{c}" for r, c in ROOM_TARGETS[:n_targets])
    text = f"name: room{n_targets}\ntargets: {targets}\n" + "\n".join("".join(r) for r in rows) + "\n"
    return parse_map(text, name=f"room{n_targets}")


def main(argv=None) -> None:
    from qlmujoco import build_mdp
    from qlmujoco.evaluate import all_start_poses
    from qlmujoco.exact import optimal_actions, optimal_actions_from_costs, optimal_costs

    ap = OneLineParser(prog=commands.prog("benchmark_optimal"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--targets", type=count("--targets"), default=len(ROOM_TARGETS),
                    help=f"targets in the room, 1 to {len(ROOM_TARGETS)} (default {len(ROOM_TARGETS)}: 3.9 M states)")
    ap.add_argument("--sample", type=count("--sample"), default=6,
                    help="starts timed with a Dijkstra each, evenly spaced over all starts (default 6)")
    args = ap.parse_args(argv)
    if args.targets > len(ROOM_TARGETS):
        ap.error(f"--targets must be 1 to {len(ROOM_TARGETS)}, got {args.targets}")
    grid_map = room_map(args.targets)
    mdp = build_mdp(grid_map, "lars2023")
    s0s = [mdp.start_state(p.row, p.col, p.heading) for p in all_start_poses(grid_map)]
    print(f"{grid_map.rows} x {grid_map.cols}, {grid_map.n_targets} targets, {mdp.n_states:,} states, "
          f"{len(s0s)} start poses; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs", flush=True)
    small_map = room_map(1)  # compile or load the kernels on a small room before any timing
    small = build_mdp(small_map, "lars2023")
    pose = all_start_poses(small_map)[0]
    s_small = small.start_state(pose.row, pose.col, pose.heading)
    optimal_actions(small, s_small)
    optimal_actions_from_costs(small, optimal_costs(small), s_small)
    sample = s0s[:: max(1, len(s0s) // args.sample)][: args.sample]
    t0 = time.perf_counter()
    per_start = [optimal_actions(mdp, s)[1] for s in sample]
    dijkstra_s = (time.perf_counter() - t0) / len(sample)
    t0 = time.perf_counter()
    costs = optimal_costs(mdp)
    backward_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for s in s0s:
        optimal_actions_from_costs(mdp, costs, s)
    walk_s = time.perf_counter() - t0
    if not np.allclose([costs[s] for s in sample], per_start):
        raise SystemExit("benchmark_optimal: the backward pass and the per-start Dijkstra disagree on a sampled start")
    before, after = dijkstra_s * len(s0s), backward_s + walk_s
    print(f"before: a Dijkstra per start, {dijkstra_s:.2f} s x {len(s0s)} starts = {before:.0f} s "
          f"(extrapolated from {len(sample)} sampled starts)")
    print(f"after: one backward pass {backward_s:.2f} s + {len(s0s)} walks {walk_s:.3f} s = {after:.2f} s; "
          f"ratio {before / after:.0f}x; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
