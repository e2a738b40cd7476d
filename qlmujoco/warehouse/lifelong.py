"""The lifelong simulator: it owns the clock, the tasks and the rules; planners only propose moves.

Each step t = 0 .. T - 1 (the League of Robot Runners' loop, ``BaseSystem::simulate``):

1. tasks are revealed and assigned as the problem says (`qlmujoco.warehouse.problem`); each
   robot's goal is its current task's current errand, its own node when it has none;
2. the planner is called with the time limit (default 1 s, the League's ``planTimeLimit``). A
   `PlanningTimeout`, or an answer later than the limit, makes every robot wait this step
   (counted in ``timeouts``, as the League does);
3. the step is validated (`qlmujoco.mapf.validator`, with the problem's follow rule). A step that
   fails ends the run as a failed run (``valid`` False, its violations kept): nothing is repaired;
4. the robots move; a robot standing on its current errand's node finishes the errand (one per
   robot and step), and the task with its last errand.

Measured: tasks finished, throughput (tasks per step), the upper bound (`qlmujoco.warehouse.bound`),
planning time per step (median and 99th percentile, ms), timeouts, waits per task (robot-steps in
which a robot holding a task neither moved nor turned, over tasks finished), and livelocks: a joint
state (every robot's node and heading, and with lifts the cars' state) that repeats with no
errand finished in between (an errand changes a robot's goal, so the state after it is a new
one: a robot that fetches and comes back the way it went is not in a livelock), counted once per
stretch between two finished errands (the joint states are hashed; the set is cleared at every
finished errand; a step that timed out is not counted). ``visits`` counts robot-steps per node (the congestion heat map).

Lifts: on the two-floor library a ride is one move; with ``lifts`` (a `qlmujoco.fleet.lifts.LiftTimes`)
each access channel is a lift car instead, under `qlmujoco.warehouse.lifts.LIFT_RULES` (calls,
parking, events after the moves, the blackout). The planned step is validated as it is planned,
and the step made of it (parked robots and the robots behind them kept in place) again. Waits
then leave out the robot-steps spent queued or in a car, which ``lift_queue_steps`` and
``lift_car_steps`` count.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from qlmujoco.mapf.graph import PlanningTimeout, distances_to
from qlmujoco.mapf.validator import check_transition

from .bound import upper_bound
from .problem import Problem

DEFAULT_STEPS = 1_000
LEAGUE_STEPS = 5_000
DEFAULT_TIME_LIMIT_S = 1.0
MAX_VIOLATIONS_KEPT = 20


@dataclass(frozen=True, eq=False)
class LifelongResult:
    """What one lifelong run measured (module docstring); plan times in ms, one per step.
    ``positions``, ``headings``, ``tasks_done``, ``goals``: the trajectory kept by
    ``run_lifelong(..., record=True)``, else None."""

    problem: str
    action_model: str
    method: str
    robots: int
    seed: int
    steps: int
    steps_run: int
    tasks_finished: int
    errands_finished: int
    upper_bound: int
    bound_rule: str
    plan_ms: np.ndarray
    timeouts: int
    waits: int
    livelocks: int
    valid: bool
    violations: tuple
    visits: np.ndarray
    ended_early: bool = False
    finished_at: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    positions: np.ndarray | None = None
    headings: np.ndarray | None = None
    tasks_done: np.ndarray | None = None
    goals: np.ndarray | None = None
    lifts: dict | None = None

    @property
    def throughput(self) -> float:
        return self.tasks_finished / self.steps

    @property
    def waits_per_task(self) -> float:
        return self.waits / self.tasks_finished if self.tasks_finished else math.nan

    def record(self) -> dict:
        """The JSON record of the study (issue 21's fields)."""
        ms = self.plan_ms
        return {"problem": self.problem, "action_model": self.action_model, "method": self.method,
                "robots": self.robots, "seed": self.seed, "steps": self.steps, "steps_run": self.steps_run,
                "tasks_finished": self.tasks_finished, "throughput": self.throughput,
                "upper_bound": self.upper_bound, "upper_bound_throughput": self.upper_bound / self.steps,
                "plan_ms_median": float(np.median(ms)) if ms.size else None,
                "plan_ms_p99": float(np.percentile(ms, 99)) if ms.size else None,
                "timeouts": self.timeouts, "waits_per_task": None if math.isnan(self.waits_per_task) else self.waits_per_task,
                "livelocks": self.livelocks, "valid": self.valid, **(self.lifts or {}),
                "violations": [dict(kind=v.kind, step=v.step, robots=list(v.robots), detail=v.detail)
                               for v in self.violations]}


class TaskState:
    """Tasks revealed and assigned as ``problem.assignment`` says (`qlmujoco.warehouse.problem`)."""

    def __init__(self, problem: Problem, graph, n: int):
        self.p, self.graph, self.n = problem, graph, n
        self.tasks = problem.tasks
        self.held = [deque() for _ in range(n)]  # roundrobin/greedy: [task id, errand index] per held task
        self.counter = np.zeros(n, dtype=np.int64)  # roundrobin: tasks given to each robot
        self.queue_next = 0  # greedy: front of the queue; nearest: next task to reveal
        self.pool: dict[int, int] = {}  # nearest: revealed, unassigned task id -> its index in the file
        self.current = [None] * n  # nearest: [task id, errand index] of each robot
        self._dist: dict[int, np.ndarray] = {}
        self._tail: dict[int, int] = {}
        self.tasks_by_robot = np.zeros(n, dtype=np.int64)  # tasks each robot has finished

    def dist_to(self, goal: int) -> np.ndarray:
        """Grid4 distances to ``goal`` from every node of the problem's graph (cached per goal)."""
        table = self._dist.get(goal)
        if table is None:
            if len(self._dist) > 4096:
                self._dist.clear()
            table = self._dist[goal] = distances_to(self.graph, goal)
        return table

    def _task(self, tid: int) -> tuple:
        return self.tasks[tid % len(self.tasks)]

    def refill(self, positions: np.ndarray) -> None:
        """Reveal and assign (step 1 of the module docstring)."""
        rule = self.p.assignment
        if rule == "roundrobin":
            for k in range(self.n):
                while len(self.held[k]) < int(self.p.reveal):
                    self.held[k].append([int(self.counter[k] * self.n + k), 0])
                    self.counter[k] += 1
        elif rule == "greedy":
            for k in range(self.n):
                while len(self.held[k]) < int(self.p.reveal) and self.queue_next < len(self.tasks):
                    self.held[k].append([self.queue_next, 0])
                    self.queue_next += 1
        else:
            size = int(self.p.reveal * self.n)
            while len(self.pool) + sum(c is not None for c in self.current) < size:
                self.pool[self.queue_next] = self.queue_next
                self.queue_next += 1
            for k in range(self.n):
                if self.current[k] is None and self.pool:
                    self.current[k] = [self._nearest(k, int(positions[k])), 0]

    def _nearest(self, k: int, at: int) -> int:
        """The pool task robot k at node ``at`` would finish soonest alone, ties to the lowest id
        (distances are symmetric: one search from ``at`` gives the way to every first errand)."""
        ids = np.array(sorted(self.pool), dtype=np.int64)
        firsts = np.array([self._task(int(i))[0] for i in ids], dtype=np.int64)
        tails = np.array([self._tail_cost(int(i), self._task(int(i))) for i in ids], dtype=np.int64)
        cost = distances_to(self.graph, at)[firsts].astype(np.int64) + tails
        best = int(ids[int(np.argmin(cost))])
        del self.pool[best]
        return best

    def _tail_cost(self, tid: int, t: tuple) -> int:
        key = tid % len(self.tasks)
        if key not in self._tail:
            self._tail[key] = sum(int(self.dist_to(b)[a]) for a, b in zip(t[:-1], t[1:]))
        return self._tail[key]

    def _front(self, k: int):
        if self.p.assignment == "nearest":
            return self.current[k]
        return self.held[k][0] if self.held[k] else None

    def goals(self, positions: np.ndarray) -> np.ndarray:
        out = positions.astype(np.int32).copy()
        for k in range(self.n):
            f = self._front(k)
            if f is not None:
                out[k] = self._task(f[0])[f[1]]
        return out

    def busy(self) -> np.ndarray:
        return np.array([self._front(k) is not None for k in range(self.n)], dtype=bool)

    def arrive(self, positions: np.ndarray) -> tuple[int, int]:
        """Finish the errands whose node a robot stands on; returns (errands, tasks) finished."""
        errands = tasks = 0
        for k in range(self.n):
            f = self._front(k)
            if f is None:
                continue
            t = self._task(f[0])
            if int(positions[k]) == t[f[1]]:
                errands += 1
                f[1] += 1
                if f[1] == len(t):
                    tasks += 1
                    self.tasks_by_robot[k] += 1
                    if self.p.assignment == "nearest":
                        self.current[k] = None
                    else:
                        self.held[k].popleft()
        return errands, tasks

    def exhausted(self) -> bool:
        """Greedy only: the queue is empty and no robot holds a task (the League stops there)."""
        return self.p.assignment == "greedy" and self.queue_next >= len(self.tasks) and not self.busy().any()


def _state_key(pos: np.ndarray, head) -> int:
    return hash(pos.tobytes() + (b"" if head is None else head.tobytes()))


def run_lifelong(problem: Problem, planner, robots: int | None = None, steps: int = DEFAULT_STEPS, seed: int = 0,
                 time_limit_s: float = DEFAULT_TIME_LIMIT_S, action_model: str | None = None,
                 bound: bool = True, clock=time.perf_counter, record: bool = False, lifts=None) -> LifelongResult:
    """One lifelong run of ``planner`` (the MAPF helpers' convention: ``reset``, ``step``, ``name``).

    Args:
        problem: the problem; ``robots`` of its starts (default its team size) drive.
        planner: a lifelong planner object.
        steps: T, the steps simulated (the League: 5,000).
        seed: passed to ``planner.reset``; the simulator itself draws nothing.
        time_limit_s: the planner's limit per step.
        action_model: "grid4" or "rotation" (default the problem's).
        bound: compute the upper bound (`qlmujoco.warehouse.bound`).
        clock: the time source of the limit (seconds).
        record: also keep the trajectory: ``positions`` int32 (steps_run + 1, n) (each robot's node
            at each time, the start first), ``headings`` int8 of the same shape (rotation model;
            None for grid4) and ``tasks_done`` int64 (steps_run + 1, n) (tasks each robot has
            finished by each time), ``goals`` int32 (steps_run, n) (each robot's goal in each step);
            without it they are None. The record is the same either way.
        lifts: None (a channel ride is one move) or a `qlmujoco.fleet.lifts.LiftTimes`: the
            library's channels as lift cars (`qlmujoco.warehouse.lifts`; grid4 only; robots in a
            car stand on its seat nodes, numbered from the problem's node count).
    """
    n = problem.team_size if robots is None else robots
    model = action_model or problem.action_model
    base = problem.graph()
    pos = problem.robots(n).astype(np.int32)
    tasks = TaskState(problem, base, n)
    bank = _lift_bank(problem, lifts, n, model, base, tasks.dist_to)
    graph = base if bank is None else bank.graph
    head = np.zeros(n, dtype=np.int8) if model == "rotation" else None
    planner.reset(graph, model, n, seed)
    parked_option = bank is not None and getattr(planner, "takes_parked", False)
    plan_ms, violations, finished_at = [], (), []
    visits = np.zeros(base.n_nodes, dtype=np.int64)
    timeouts = waits = livelocks = errands = done = 0
    seen = {_state_key(pos, head)}
    trace = ([pos.copy()], [None if head is None else head.copy()], [tasks.tasks_by_robot.copy()], []) if record else None
    valid, in_livelock, steps_run, ended_early = True, False, 0, False
    for t in range(steps):
        seen_pos = pos if bank is None else bank.task_positions(pos)
        tasks.refill(seen_pos)
        if tasks.exhausted():
            ended_early = True
            break
        goals = tasks.goals(seen_pos)
        if bank is not None:
            bank.call(pos, goals, t)
        asked = goals if bank is None else bank.planner_goals(pos, goals)
        extra = {"parked": bank.parked()} if parked_option else {}
        start = clock()
        try:
            nxt, nhead = planner.step(pos.copy(), None if head is None else head.copy(), asked, time_limit_s, **extra)
            late = clock() - start > time_limit_s
        except PlanningTimeout:
            late = True
        plan_ms.append(1e3 * (clock() - start))
        if late:
            timeouts += 1
            nxt, nhead = pos.copy(), None if head is None else head.copy()
        nxt = np.asarray(nxt, dtype=np.int32)
        nhead = None if head is None else np.asarray(nhead, dtype=np.int8)
        found = check_transition(graph, model, pos, head, nxt, nhead, step=t, follow=problem.follow)
        if bank is not None and not found:
            nxt = bank.execute(pos, nxt, t)
            found = check_transition(graph, model, pos, head, nxt, nhead, step=t, follow=problem.follow)
        if found:
            valid, violations = False, tuple(found[:MAX_VIOLATIONS_KEPT])
            break
        busy = tasks.busy() if bank is None else tasks.busy() & ~bank.parked()  # queued (callers too) or riding
        still = (nxt == pos) if head is None else (nxt == pos) & (nhead == head)
        waits += int((still & busy).sum())
        pos, head = nxt, nhead
        if bank is not None:
            bank.events(pos, t)
        np.add.at(visits, pos[pos < base.n_nodes], 1)
        e, k = tasks.arrive(pos)
        errands += e
        done += k
        finished_at += [t] * k
        steps_run = t + 1
        if trace:
            for kept, now in zip(trace, (pos, head, tasks.tasks_by_robot, goals)):
                kept.append(None if now is None else now.copy())
        if e:  # an errand changes a goal: the joint state then is a new one
            seen.clear()
            in_livelock = False
        key = _state_key(pos, head) if bank is None else hash((_state_key(pos, head), bank.state(t)))
        if key in seen and not late:  # a timed-out step repeats the state by the rule, not by the planner
            if not in_livelock:
                livelocks += 1
                in_livelock = True
        else:
            seen.add(key)
    ub, rule = upper_bound(problem, base if bank is None else bank.bound_graph(), problem.robots(n), steps, model) \
        if bound else (-1, "not computed")
    if bank is not None and bound:
        rule += "; each ride at its least time (qlmujoco.warehouse.lifts.bound_graph)"
    return LifelongResult(problem=problem.name, action_model=model, method=getattr(planner, "name", "?"), robots=n,
                          seed=seed, steps=steps, steps_run=steps_run, tasks_finished=done, errands_finished=errands,
                          upper_bound=ub, bound_rule=rule, plan_ms=np.array(plan_ms), timeouts=timeouts, waits=waits,
                          livelocks=livelocks, valid=valid, violations=violations, visits=visits,
                          ended_early=ended_early, finished_at=np.array(finished_at, dtype=np.int32),
                          lifts=_lift_fields(problem, bank), **(_trace_fields(trace) if trace else {}))


def _lift_bank(problem: Problem, lifts, n: int, model: str, base, distances):
    """The run's `qlmujoco.warehouse.lifts.LiftBank` (on the problem's graph ``base``, with the
    task stream's cached ``distances``), None without ``lifts``."""
    if lifts is None:
        return None
    from .lifts import LiftBank

    if model != "grid4":
        raise ValueError(f"lifts: the lift cars need the grid4 model, not {model!r}")
    return LiftBank(problem, lifts, n, base=base, distances=distances)


def _lift_fields(problem: Problem, bank) -> dict | None:
    """The record's lift fields: the bank's, ``lifts`` "teleport" on a problem with lifts run
    without them, None (no field) on one without lifts."""
    if bank is not None:
        return bank.record()
    return {"lifts": "teleport"} if problem.extra.get("channels") else None


def _trace_fields(trace) -> dict:
    """`run_lifelong`'s ``record`` fields from the kept (positions, headings, tasks, goals)."""
    positions, headings, tasks, goals = trace
    return dict(positions=np.array(positions, dtype=np.int32),
                headings=None if headings[0] is None else np.array(headings, dtype=np.int8),
                tasks_done=np.array(tasks, dtype=np.int64),
                goals=np.array(goals, dtype=np.int32).reshape(len(goals), len(positions[0])))
