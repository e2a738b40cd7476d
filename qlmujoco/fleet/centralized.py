"""The centralized yardstick: the library's book streams served with centrally planned motion.

Section 3.5 of the dissertation expects that "transitioning from a decentralized to a centralized
multi-agent system could significantly improve efficiency". This module measures it: the same
task streams as the Q-learning fleet, the same queue rule for giving books to robots, but the
robots' motion planned centrally by the multi-agent path finding algorithms of `qlmujoco.mapf`
(space-time A*, prioritized planning, conflict-based search; their graph model and the follow
rule are stated there, `qlmujoco.mapf.adjacency` and `qlmujoco.mapf.reservation`).

* `run_centralized`: a whole task stream, re-planning at every assignment event, with the fleet's
  queue rule.
* `bound.lower_bound`: one robot serving the whole book stream alone on shortest paths (a bound
  on every method's total steps).
* ``python -m qlmujoco.fleet.centralized``: the planners on the evaluation task streams.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..mapf.adjacency import UNREACHABLE, Adjacency, check_adjacency
from ..mapf.cbs import cbs
from ..mapf.reservation import FOLLOW_RULES, ReservationTable, check_follow, follow_sign
from ..mapf.space_time_astar import space_time_astar
from . import kernels
from .bound import books_and_starts, lower_bound
from .executor import FleetRun, run_from_positions
from .layout import Library
from .rules import MAX_FLEET_STEPS
from .tasks import CARRY, RETURN, TO_BAY, Books, Task, node_kinds

METHODS = ("prioritized", "cbs")
"""Centralized motion planners of `run_centralized`."""


def library_adjacency(library: Library) -> Adjacency:
    """The library's move graph (channel rides included) as an `Adjacency`."""
    return check_adjacency([library.neighbours(n) for n in range(library.n_nodes)])


@dataclass(frozen=True)
class PlanStats:
    """How the planner of one `run_centralized` run went.

    Attributes:
        events: times at which at least one robot had an event (pick-up, delivery, finish) or
            the start; each is one task-assignment event that re-plans.
        cbs_calls: joint CBS searches started (method "cbs").
        cbs_fallbacks: of them, those that did not solve within the budget (or were infeasible)
            and fell back to prioritized planning.
        cbs_seconds: wall time in CBS, s.
        astar_calls: single-robot space-time A* calls (prioritized planning, fallbacks, retries).
        stalled: times a robot found no path for its leg (it stepped aside to a node no other
            robot is bound for, or kept its plan, and tried again when other plans changed), or
            was sent aside by the CBS goal rule.
        seconds: wall time of the whole run, s.
    """

    events: int = 0
    cbs_calls: int = 0
    cbs_fallbacks: int = 0
    cbs_seconds: float = 0.0
    astar_calls: int = 0
    stalled: int = 0
    seconds: float = 0.0


@dataclass(frozen=True, eq=False)
class CentralizedRun:
    """`run_centralized`'s `executor.FleetRun` plus the planner's `PlanStats`."""

    run: FleetRun
    stats: PlanStats


class _FleetPlanner:
    """The state of one `run_centralized` run: the queue-rule arrays of `kernels` (the same
    functions decide events as in the fleet executor), each robot's current plan, and the
    planners. Invariant: the active robots' plans (each robot resting at its plan's end, unless
    the plan is a return leg that ends with the robot leaving) never conflict. Every plan is made
    against all the other plans, so a robot that finds no new path can keep its old one."""

    def __init__(self, library: Library, books: Books, starts: np.ndarray, method: str, budget_s, max_nodes,
                 max_steps: int, handover: str = "ours", follow: str = "index"):
        self.library = library
        self.adj = library_adjacency(library)
        self.method, self.budget_s, self.max_nodes, self.max_steps = method, budget_s, max_nodes, max_steps
        n = len(starts)
        self.pos = np.array(starts, dtype=np.int64)
        self.p, self.d, self.stage, self.active, self.qptr = kernels.queue_state(n)
        self.book_bay, self.book_dp = books.bay.copy(), books.delivery.copy()
        self.bay_nodes, self.dp_nodes = library.bay_nodes, library.delivery_nodes
        self.kind = node_kinds(library, handover)
        self.follow = follow
        # plans[i] = (t0, path, vanish): node at time t0 + k is path[k]; None once done.
        self.plans: list[tuple[int, list[int], bool] | None] = [(0, [int(s)], False) for s in starts]
        self.version = 0  # bumped whenever a plan changes or a robot leaves
        self.stalled: dict[int, int] = {}  # robot -> version at its last failed attempt
        self._dist: dict[frozenset, np.ndarray] = {}
        self.counts = dict(events=0, cbs_calls=0, cbs_fallbacks=0, cbs_seconds=0.0, astar_calls=0, stalled=0)

    # -- queue rule ----------------------------------------------------------------------------
    def start(self) -> None:
        kernels.start_robots(self.pos, self.p, self.d, self.stage, self.active, self.qptr, self.book_bay,
                             self.book_dp, self.bay_nodes, self.dp_nodes, self.kind)
        for i in np.flatnonzero(~self.active):
            self.plans[i] = None

    def events(self) -> list[int]:
        """Apply the queue rule to every active robot in index order; robots with an event."""
        out = []
        for i in range(len(self.pos)):
            if self.active[i]:
                event = kernels.apply_event(i, self.pos, self.stage, self.p, self.d, self.active, self.qptr,
                                            self.book_bay, self.book_dp, self.bay_nodes, self.dp_nodes, self.kind)
                if event != kernels.NO_EVENT:
                    out.append(i)
                if event == kernels.FINISH:
                    self.plans[i] = None
                    self.stalled.pop(i, None)
                    self.version += 1
        return out

    def goal(self, i: int) -> tuple[frozenset[int], bool]:
        """(goal nodes, vanish) of robot i's stage: its bay, its delivery point, or any bay (and
        it leaves the floor there)."""
        if self.stage[i] == TO_BAY:
            return frozenset((int(self.bay_nodes[self.p[i]]),)), False
        if self.stage[i] == CARRY:
            return frozenset((int(self.dp_nodes[self.d[i]]),)), False
        if self.stage[i] == RETURN:
            return frozenset(int(b) for b in self.bay_nodes), True
        raise AssertionError(f"robot {i} is done")

    def dist(self, goals: frozenset[int]) -> np.ndarray:
        out = self._dist.get(goals)
        if out is None:
            out = self.library.dist[:, sorted(goals)].min(axis=1).astype(np.int64)
            out[out < 0] = UNREACHABLE
            self._dist[goals] = out
        return out

    # -- plans ---------------------------------------------------------------------------------
    def at(self, i: int, t: int) -> int:
        t0, path, _ = self.plans[i]
        return path[min(t - t0, len(path) - 1)]

    def others(self, i: int, t: int) -> ReservationTable:
        """Reservations of every active robot but i, their plans from time t on."""
        table = ReservationTable()
        for j, plan in enumerate(self.plans):
            if j == i or plan is None:
                continue
            t0, path, vanish = plan
            table.add_path(path[min(t - t0, len(path) - 1):], t, vanish, follow_sign(self.follow, i, j))
        return table

    def plan_alone(self, i: int, t: int) -> bool:
        """Prioritized step: robot i's next leg against all the others' plans (Silver 2005).

        If there is none (typically its goal is where another robot waits), the robot steps aside
        instead: to the nearest node it can rest on that is no other robot's goal (usually where
        it stands), as token passing parks robots off the others' task endpoints (Ma et al.
        2017). It then counts as stalled and tries again when another plan changes. If even that
        fails it keeps its old plan. Returns whether the leg was planned."""
        goals, vanish = self.goal(i)
        others = self.others(i, t)
        start = int(self.pos[i])
        self.counts["astar_calls"] += 1
        path = space_time_astar(self.adj, start, goals, others, start_time=t, max_time=self.max_steps,
                                dist=self.dist(goals), vanish=vanish)
        if path is not None:
            self._set_plan(i, t, path, vanish)
            self.stalled.pop(i, None)
            return True
        if i not in self.stalled:
            self.counts["stalled"] += 1
        aside = frozenset(range(self.library.n_nodes)) - self.goal_nodes(exclude=i)
        self.counts["astar_calls"] += 1
        path = space_time_astar(self.adj, start, aside, others, start_time=t, max_time=self.max_steps,
                                dist=self.dist(aside))
        if path is not None:
            self._set_plan(i, t, path, False)
        self.stalled[i] = self.version
        return False

    def goal_nodes(self, exclude: int = -1) -> frozenset[int]:
        """The bays and delivery points that active robots (but ``exclude``) are bound for."""
        out = set()
        for j in np.flatnonzero(self.active):
            if j != exclude and self.stage[j] != RETURN:
                out |= self.goal(int(j))[0]
        return frozenset(out)

    def _set_plan(self, i: int, t: int, path: list[int], vanish: bool) -> None:
        """Adopt a plan; the version changes only if the robot's motion does."""
        old = self.plans[i]
        if old is not None:
            t0, old_path, old_vanish = old
            if old_vanish == vanish and old_path[min(t - t0, len(old_path) - 1):] == path:
                return
        self.plans[i] = (t, path, vanish)
        self.version += 1

    def retry_stalled(self, t: int) -> None:
        """Robots without a path try again, in index order, if some plan changed since their last
        attempt."""
        for i in sorted(self.stalled):
            if self.stalled.get(i, self.version) < self.version:
                self.plan_alone(i, t)

    def replan(self, t: int, robots: list[int]) -> None:
        """Re-plan at an assignment event of ``robots`` (time t)."""
        self.counts["events"] += 1
        if self.method == "cbs" and self.plan_jointly(t):
            return
        for i in robots:
            self.plan_alone(i, t)
        self.retry_stalled(t)

    def plan_jointly(self, t: int) -> bool:
        """CBS over all active robots from where they stand; False (plans unchanged) if it did not
        finish within the budget. Two robots bound for the same bay or delivery point cannot both
        rest there: the one nearer to it (then the lower index) keeps it, the others may rest on
        any node nobody else is bound for, normally where they stand, until a later event."""
        robots = [int(i) for i in np.flatnonzero(self.active)]
        goals, vanish = zip(*(self.goal(i) for i in robots))
        goals = list(goals)
        claimed: dict[int, int] = {}
        by_distance = sorted(range(len(robots)), key=lambda k: (int(self.dist(goals[k])[self.pos[robots[k]]]), k))
        for k in by_distance:
            if not vanish[k]:
                claimed.setdefault(next(iter(goals[k])), k)
        losers = [k for k in range(len(robots)) if not vanish[k] and claimed[next(iter(goals[k]))] != k]
        if losers:
            free = frozenset(range(self.library.n_nodes)) - frozenset(claimed)
            for k in losers:
                goals[k] = free
        self.counts["cbs_calls"] += 1
        result = cbs(self.adj, [int(self.pos[i]) for i in robots], goals, start_time=t, budget_s=self.budget_s,
                     max_nodes=self.max_nodes, vanish=vanish, follow=self.follow)
        self.counts["cbs_seconds"] += result.seconds
        if result.status != "solved":
            self.counts["cbs_fallbacks"] += 1
            return False
        for k, (i, path) in enumerate(zip(robots, result.paths)):
            self._set_plan(i, t, path, vanish[k])
        self.counts["stalled"] += sum(1 for k in losers if robots[k] not in self.stalled)
        self.stalled = {robots[k]: self.version for k in losers}
        return True


def run_centralized_detailed(
    library: Library,
    books: Books | Task,
    n_robots: int,
    method: str,
    *,
    budget_s: float | None,
    max_steps: int = MAX_FLEET_STEPS,
    starts: Sequence[int] | None = None,
    max_nodes: int | None = None,
    handover: str = "ours",
    follow: str = "index",
) -> CentralizedRun:
    """`run_centralized` with the planner's `PlanStats`."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 1):
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if budget_s is not None and not budget_s > 0:
        raise ValueError(f"budget_s must be positive or None, got {budget_s}")
    books, starts = books_and_starts(library, books, starts)
    if starts is None:
        raise ValueError("starts: give the robots' start nodes (a Task, or starts=)")
    if len(starts) != n_robots:
        raise ValueError(f"n_robots is {n_robots} but {len(starts)} start nodes were given")
    t_begin = time.perf_counter()
    check_follow(follow)
    fleet = _FleetPlanner(library, books, starts, method, budget_s, max_nodes, int(max_steps), handover, follow)
    fleet.start()
    positions = [fleet.pos.copy()]
    t = 0
    if fleet.active.any():
        fleet.replan(0, [int(i) for i in np.flatnonzero(fleet.active)])
    while fleet.active.any() and t < max_steps:
        t += 1
        for i in np.flatnonzero(fleet.active):
            fleet.pos[i] = fleet.at(i, t)
        positions.append(fleet.pos.copy())
        moved = fleet.events()
        if not fleet.active.any():
            break
        if moved:
            fleet.replan(t, [i for i in moved if fleet.active[i]])
        elif fleet.stalled:
            fleet.retry_stalled(t)
    failure = "" if not fleet.active.any() else f"step cap: not finished within {max_steps} steps"
    run = run_from_positions(library, books, np.array(positions), max_steps=max_steps, failure=failure,
                             handover=handover, follow=follow)
    stats = PlanStats(**fleet.counts, seconds=time.perf_counter() - t_begin)
    return CentralizedRun(run, stats)


def run_centralized(
    library: Library,
    books: Books | Task,
    n_robots: int,
    method: str,
    *,
    budget_s: float | None,
    max_steps: int = MAX_FLEET_STEPS,
    starts: Sequence[int] | None = None,
    max_nodes: int | None = None,
    handover: str = "ours",
    follow: str = "index",
) -> FleetRun:
    """Serve a book stream with centrally planned motion and the fleet's queue rule.

    Books go to robots by `tasks.QUEUE_RULE`, applied by the same `kernels` functions as in the
    fleet executor, and the trajectory is scored by `executor.run_from_positions`: the comparison
    with the Q-learning fleet is of motion only. Every event (the start, a pick-up, a delivery
    with the next book handed out, a robot finishing) is an assignment event and re-plans:

    * ``"prioritized"``: each robot with an event, in index order, plans its next leg with
      `space_time_astar` against all the other robots' remaining plans, each resting at its
      plan's end (the online form of prioritized planning, Silver 2005; the rest reservations
      follow token passing, Ma, Li, Kumar and Koenig 2017, "Lifelong multi-agent path finding for
      online pickup and delivery tasks", AAMAS). Since every plan respects every other plan
      and its rest, a robot that finds no path can keep the one it has: it waits at its end and
      tries again whenever another plan changes. Then every such waiting robot tries again.
    * ``"cbs"``: all active robots re-planned jointly by `cbs` (optimal sum of costs for the
      robots' current legs) within ``budget_s`` / ``max_nodes``; if it does not finish, the
      prioritized step above instead (a *fallback*, counted in `PlanStats`).

    A leg ends on the robot's goal, where it must be able to rest (a bay, a delivery point), or,
    for the return leg, on any bay, where it leaves the floor (`tasks.QUEUE_RULE`). Plans are
    per leg: the next leg is planned when the event happens.

    Args:
        library: the map.
        books: the book stream (`tasks.Books`), or a `tasks.Task` (books and start nodes).
        n_robots: fleet size; must equal the number of start nodes.
        method: "prioritized" or "cbs".
        budget_s: CBS wall-time budget per assignment event, s (None: none). A wall-clock budget
            depends on the machine and its load, so the fallback count may vary between runs;
            ``max_nodes`` gives a reproducible budget.
        max_steps: step cap; a run not finished by then fails.
        starts: the start nodes when ``books`` is a bare `Books`.
        max_nodes: CBS budget in high-level expansions per event (None: none).
        handover: the queue rule's hand-over (`tasks.HANDOVER_RULES`); a hand-over on floor 0
            (the authors' rule) is an assignment event like the others.
        follow: the follow rule (`qlmujoco.mapf.reservation`): ``"index"`` (default) the fleet executor's, checked
            by `executor.run_from_positions`; ``"any"`` lets robots follow in any order.

    Returns:
        An `executor.FleetRun`; it never hangs: the loop stops at ``max_steps``.
    """
    return run_centralized_detailed(library, books, n_robots, method, budget_s=budget_s, max_steps=max_steps,
                                    starts=starts, max_nodes=max_nodes, handover=handover, follow=follow).run


def main(argv: list[str] | None = None) -> int:
    """``python -m qlmujoco.fleet.centralized``: the planners on the evaluation task streams."""

    from .layout import load_library
    from .tasks import evaluation_tasks

    from ..cli import OneLineParser

    parser = OneLineParser(prog="python -m qlmujoco.fleet.centralized",
                                     description="Prioritized planning and CBS on the library's task streams.")
    parser.add_argument("--library", default="library_2floor", help="library file or shipped name")
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 16])
    parser.add_argument("--runs", type=int, default=100, help="task streams per fleet size")
    parser.add_argument("--books", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--max-nodes", type=int, default=50, help="CBS expansions per event (reproducible)")
    parser.add_argument("--budget-s", type=float, default=None, help="CBS wall-time budget per event, s")
    parser.add_argument("--follow", choices=FOLLOW_RULES, default="index",
                        help="robots follow only a lower index, as the learned executor's (default), or any")
    args = parser.parse_args(argv)
    try:
        library = load_library(args.library)
    except ValueError as exc:  # MapError: missing, a folder, unreadable, malformed, over the memory budget
        parser.error(f"--library: {exc}")
    print(f"{'robots':>6} {'method':>11} {'success':>8} {'steps/robot':>11} {'total':>7} {'bound':>7} "
          f"{'fallbacks':>9} {'s/run':>6}")
    for n in args.robots:
        task_list = evaluation_tasks(library, n, args.runs, args.books, args.seed)
        bound = np.mean([lower_bound(library, t) for t in task_list])
        for method in args.methods:
            out = [run_centralized_detailed(library, t, n, method, budget_s=args.budget_s, max_nodes=args.max_nodes,
                                            follow=args.follow)
                   for t in task_list]
            ok = [o.run for o in out if o.run.success]
            calls = sum(o.stats.cbs_calls for o in out)
            fallbacks = f"{sum(o.stats.cbs_fallbacks for o in out) / calls:9.1%}" if calls else f"{'-':>9}"
            steps = np.mean([r.mean_steps for r in ok]) if ok else float("nan")
            total = np.mean([r.total_steps for r in ok]) if ok else float("nan")
            print(f"{n:6d} {method:>11} {len(ok) / len(out):8.0%} {steps:11.2f} {total:7.1f} {bound:7.1f} "
                  f"{fallbacks} {np.mean([o.stats.seconds for o in out]):6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
