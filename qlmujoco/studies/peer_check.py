"""Peer check: our PIBT and LaCAM against pymapf's on the same one-shot instances.

pymapf (PyPI, an optional extra: ``pip install qlmujoco[peers]``) implements PIBT and LaCAM in
pure Python. On a seeded ``--size`` x ``--size`` `qlmujoco.layouts.warehouse_layout`, for each
fleet size ``--instances`` seeded instances (starts and goals distinct free cells) are solved by

- ``pibt/same``, ours and theirs with the same priorities: the paper's eta + epsilon with
  epsilon_i = i / (n + 1) (pymapf's own tie-break, ours as ``tiebreak="index"``), and the same
  order among equally near cells, theirs without its random shuffle (north, south, west, east,
  stay: ``candidate_rank``); the same step cap (free cells + 4 n + 8). What still differs is what
  each does when a pushed robot finds no cell: ours makes it stay (the paper's Algorithm 1),
  pymapf undoes the branch and leaves the robot undecided for later;
- ``pibt``, each with its own random tie-breaks (seed 0);
- ``lacam``, each with a ``--time-limit`` (10 s).

Every plan, theirs and ours, is checked by `qlmujoco.mapf.validator.check_plan` (written apart
from every planner), and must start at the starts and end with every robot on its goal; a plan
that fails is a failure, and one of theirs is printed as a finding. The table gives per fleet
size and method the success count with its 95 % Wilson interval, the mean sum of costs over the
instances every method solved (the only fair mean) and the median time per instance with the
median per-instance ratio theirs / ours. For ``pibt/same`` it also counts the instances where the
two sums of costs are equal, ours lower, theirs lower.

Run: ``python -m experiments.peer_check [--robots 8 16 32 64] [--instances 20]``; the kernels
are loaded before any timing; the load average is printed with the times.
"""

from __future__ import annotations

import random
import time
from contextlib import contextmanager
from types import SimpleNamespace

import numpy as np

from . import commands
from .common import OneLineParser, count, describe_load, finite, markdown_table
from qlmujoco.layouts import warehouse_layout
from qlmujoco.mapf import lacam, pibt, validator
from qlmujoco.mapf.graph import grid_graph
from qlmujoco.intervals import wilson_interval

PYMAPF_RANK = (3, 1, 2, 0, 4)
"""Our candidate slots (east, south, west, north, stay) ranked in pymapf's neighbour order
(north, south, west, east, then stay)."""
METHODS = ("pibt/same", "pibt", "lacam")


def instances(size: int, n: int, count_: int, seed: int):
    """The map (bool free (size, size)) and ``count_`` (starts, goals) pairs of ``n`` robots."""
    free = ~warehouse_layout(size, size, 1, seed=seed).obstacles
    cells = np.flatnonzero(free.ravel())
    out = []
    for k in range(count_):
        rng = np.random.default_rng([seed, n, k])
        out.append((rng.choice(cells, n, replace=False), rng.choice(cells, n, replace=False)))
    return free, out


class _InOrder(random.Random):
    """A random source whose shuffle keeps the order (pymapf's PIBT then sorts stably by distance)."""

    def shuffle(self, x, *args) -> None:
        return None


@contextmanager
def _pymapf_in_order():
    """pymapf's PIBT with its candidate shuffle switched off (it draws ``random.Random(seed)``)."""
    import pymapf.algorithms.pibt as their_pibt

    saved = their_pibt.random
    their_pibt.random = SimpleNamespace(Random=_InOrder)
    try:
        yield
    finally:
        their_pibt.random = saved


def theirs(method: str, free: np.ndarray, starts, goals, time_limit_s: float):
    """pymapf's plan as int (T + 1, n) row-major nodes (each robot parked on its last cell), or None."""
    import pymapf

    w = free.shape[1]
    problem = pymapf.MAPFProblem(pymapf.GridMap((~free).astype(int).tolist()),
                                 [pymapf.Agent(f"r{i}", divmod(int(s), w), divmod(int(g), w))
                                  for i, (s, g) in enumerate(zip(starts, goals))])
    if method == "pibt/same":
        with _pymapf_in_order():
            solution = pymapf.PIBT(seed=0).solve(problem)
    elif method == "pibt":
        solution = pymapf.PIBT(seed=0).solve(problem)
    else:
        solution = pymapf.LaCAM(time_limit=time_limit_s, seed=0).solve(problem)
    if solution is None:
        return None
    paths = [solution.paths[f"r{i}"] for i in range(len(starts))]
    t = max(len(p) for p in paths)
    return np.array([[p[min(k, len(p) - 1)][0] * w + p[min(k, len(p) - 1)][1] for p in paths] for k in range(t)])


def ours(method: str, graph, starts, goals, time_limit_s: float):
    if method == "pibt/same":
        return pibt.solve(graph, starts, goals, tiebreak="index", candidate_rank=PYMAPF_RANK)
    if method == "pibt":
        return pibt.solve(graph, starts, goals, seed=0)
    return lacam.solve(graph, starts, goals, seed=0, time_limit_s=time_limit_s)


def sum_of_costs(paths: np.ndarray, goals) -> int:
    """Sum over robots of the time of their last arrival on the goal."""
    away = paths != np.asarray(goals)[None, :]
    last = np.where(away.any(axis=0), paths.shape[0] - np.argmax(away[::-1], axis=0), 0)
    return int(last.sum())


def judge(graph, paths, starts, goals) -> tuple[bool, str]:
    """(valid, what is wrong): the validator's verdict plus the plan's two ends."""
    if paths is None:
        return False, "no plan"
    found = validator.check_plan(graph, "grid4", paths)
    if found:
        v = found[0]
        return False, f"{len(found)} violations, first: {v.kind} at step {v.step}, robots {v.robots} ({v.detail})"
    if not (np.array_equal(paths[0], starts) and np.array_equal(paths[-1], goals)):
        return False, "the plan does not join the starts to the goals"
    return True, ""


def run_instance(graph, free, starts, goals, time_limit_s: float) -> list[dict]:
    """Every method, ours and theirs, on one instance: one record each."""
    records = []
    for method in METHODS:
        for who, solver in (("ours", lambda m: ours(m, graph, starts, goals, time_limit_s)),
                            ("pymapf", lambda m: theirs(m, free, starts, goals, time_limit_s))):
            t0 = time.perf_counter()
            paths = solver(method)
            seconds = time.perf_counter() - t0
            valid, why = judge(graph, paths, starts, goals)
            records.append({"method": method, "who": who, "solved": valid, "why": why, "seconds": seconds,
                            "soc": sum_of_costs(paths, goals) if valid else None, "produced": paths is not None})
    return records


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate k / n (`qlmujoco.intervals.wilson_interval`);
    (0, 1) when nothing was tried."""
    return (0.0, 1.0) if n == 0 else wilson_interval(k, n)


def table_rows(n: int, per_instance: list[list[dict]]) -> list[list]:
    """The table's rows for one fleet size (module docstring)."""
    everyone = [recs for recs in per_instance if all(r["solved"] for r in recs)]
    rows = []
    for method in METHODS:
        pair = [[r for r in recs if r["method"] == method] for recs in per_instance]
        mine = [p[0] for p in pair]
        their = [p[1] for p in pair]
        line = [n, method]
        for side in (mine, their):
            k = sum(r["solved"] for r in side)
            lo, hi = wilson(k, len(side))
            line.append(f"{k}/{len(side)} [{lo:.2f}, {hi:.2f}]")
        for who in (0, 1):
            socs = [[r for r in recs if r["method"] == method][who]["soc"] for recs in everyone]
            line.append(f"{np.mean(socs):.1f}" if socs else "-")
        t_mine = np.median([r["seconds"] for r in mine]) * 1000
        t_their = np.median([r["seconds"] for r in their]) * 1000
        ratio = np.median([b["seconds"] / max(a["seconds"], 1e-9) for a, b in zip(mine, their)])
        line += [f"{t_mine:.1f}", f"{t_their:.0f}", f"{ratio:.0f}x"]
        if method == "pibt/same":
            both = [(a["soc"], b["soc"]) for a, b in zip(mine, their) if a["solved"] and b["solved"]]
            line.append(f"{sum(a == b for a, b in both)} / {sum(a < b for a, b in both)} / "
                        f"{sum(a > b for a, b in both)}")
        else:
            line.append("-")
        rows.append(line)
    return rows


HEADER = ["robots", "method", "ours solved [95 %]", "pymapf solved [95 %]", "ours SoC", "pymapf SoC",
          "ours ms", "pymapf ms", "pymapf / ours", "SoC equal / ours lower / theirs lower"]


def main(argv=None) -> list[dict]:
    ap = OneLineParser(prog=commands.prog("peer_check"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=count("--robots"), nargs="+", default=[8, 16, 32, 64],
                    help="fleet sizes (default 8 16 32 64)")
    ap.add_argument("--instances", type=count("--instances"), default=20, help="instances per fleet size (default 20)")
    ap.add_argument("--size", type=count("--size", low=10), default=30, help="warehouse side in cells (default 30)")
    ap.add_argument("--seed", type=count("--seed", low=0), default=0, help="map and instance seed (default 0)")
    ap.add_argument("--time-limit", type=finite("--time-limit", 0), default=10.0,
                    help="LaCAM's time limit per instance in seconds, both sides (default 10)")
    args = ap.parse_args(argv)
    try:
        import pymapf  # noqa: F401
    except ImportError:
        ap.error("pymapf is not installed: pip install 'qlmujoco[peers]' (or pip install 'pymapf>=0.9')")
    free, _ = instances(args.size, 1, 1, args.seed)
    if 2 * max(args.robots) > free.sum():
        ap.error(f"--robots: {max(args.robots)} robots need {2 * max(args.robots)} free cells, the {args.size} x "
                 f"{args.size} warehouse has {int(free.sum())}")
    graph = grid_graph(free)
    t0 = time.perf_counter()
    run_instance(graph, free, *instances(args.size, 2, 1, args.seed)[1][0], 1.0)  # load the kernels
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s; {args.size} x {args.size} warehouse (seed "
          f"{args.seed}), {int(free.sum())} free cells; {describe_load()}", flush=True)
    rows, records = [], []
    for n in args.robots:
        per_instance = []
        for k, (starts, goals) in enumerate(instances(args.size, n, args.instances, args.seed)[1]):
            recs = run_instance(graph, free, starts, goals, args.time_limit)
            for r in recs:
                r.update(robots=n, instance=k)
                if r["who"] == "pymapf" and r["produced"] and not r["solved"]:
                    print(f"FINDING: pymapf {r['method']} at {n} robots, instance {k}: {r['why']}", flush=True)
            per_instance.append(recs)
            records += recs
        rows += table_rows(n, per_instance)
        print(markdown_table(HEADER, rows[-len(METHODS):]).split("\n", 2)[2], f"   ({describe_load()})", flush=True)
    print()
    print(markdown_table(HEADER, rows))
    print(f"\n{describe_load()}")
    return records


if __name__ == "__main__":
    main()
