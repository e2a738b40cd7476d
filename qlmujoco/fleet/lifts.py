"""Lifts as resources in the two-floor library (dissertation section 4.3; issue 25 item 2).

Table 8's library joins its floors by access channels whose ride is one move (`--lifts teleport`,
`kernels.policy_episode`). Section 4.3 names this "teleportation" the most obvious
simplification: "the elevator would be an agent or a resource to be managed", with "the
potential loss of wireless communication inside the elevator car (a Faraday cage)". Here each
channel is a lift (`--lifts resource`, `run_policy_lifts`), with the rules of `LIFT_RULES`:

1. One car per channel, of ``capacity`` robots (default 1), starting idle at floor 0 with its
   doors closed. Its landing on floor f is the channel cell of floor f.
2. A robot on a landing whose greedy action is the ride (the channel move) *calls* the lift: it
   joins that landing's FIFO queue (calls in one step in index order, the decision order) and
   from then on waits on the landing cell, visible to its neighbours, taking no action, until it
   boards. The car serves the oldest call first.
3. Times (seconds; `LiftTimes`): the doors open ``call_s`` after the car is dispatched to a
   landing (plus ``travel_s`` when it is at the other floor); a queued robot boards at its first
   turn at or after that; the doors close ``door_s`` after they opened (or at the boarding, if
   later) and the car leaves; it arrives ``travel_s`` later and a rider leaves ``door_s`` after
   that, at its first turn then, onto the landing if the landing is free. Robots act at grid
   steps of ``step_s`` seconds (step t at t * step_s): every lift event happens at the first
   robot turn at or after its time (a ride from an idle car at the landing, called at step t,
   ends at step t + ceil((call_s + door_s + travel_s + door_s) / step_s) when the door time
   covers the wait for the boarding turn). With every time 0 a ride is the compiled executor's
   one move (the test).
4. The blackout: a robot in the car is off both floors, receives no command and is no one's
   neighbour; on leaving the car it acts on what it observes then (its state, eq. 3.1).
5. The fleet's rule while a robot is out of contact: its exit landing is *held* for it from its
   boarding until it has left the car: other robots observe the held cell as occupied (a
   neighbour bit) and a move onto it is a collision, as onto a robot; a robot already on it when
   the hold starts is not moved. A robot queued on the exit landing for the same car swaps with
   the rider (boards as the rider leaves), so two robots calling from opposite landings never
   block each other. A rider waits in the car while its landing is taken by anyone else.
6. A robot on a landing observes, in the ride's direction, whether the other landing is
   occupied or held (the lift panel's busy light), as it observes the other floor's channel cell
   under teleportation; a call itself never collides.

Every active robot's step counts (waiting, queued or riding). A run fails on a collision or at the
step cap (`rules.MAX_FLEET_STEPS`), as `executor.run_policy`'s. The livelock detector is the
compiled one's on the joint state that includes the cars (their floors, riders, queues and the
seconds to their next event); the escape rule is not built for lifts.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import checks, kernels
from ..control import SPEED
from .codes import CARRY, DONE, N_BITS, TO_BAY, WAIT
from .executor import FleetRun, _arrays
from .layout import Library
from .rules import MAX_FLEET_STEPS
from .tasks import Task

LIFT_MODES = ("teleport", "resource")
LIFT_RULES = __doc__[__doc__.index("1. One car") : __doc__.index("Every active robot")]
CELL_SIZE_M = 0.6
"""The MuJoCo fleet's default cell edge, m (`sim.DEFAULT_CELL_SIZE`; not imported, so that this
module does not need MuJoCo)."""
STEP_S = CELL_SIZE_M / SPEED
"""Seconds per grid step: one cell at the Pioneer's reference speed (`control.SPEED`, 0.12 m/s):
0.6 / 0.12 = 5.0 s, turns not counted (the MuJoCo fleet's runs take about 6.3 s per step with
them, docs/library_fleet.md, which would make every ride shorter in steps)."""


@dataclass(frozen=True)
class LiftTimes:
    """A lift's times (s) and capacity (robots). Defaults are assumptions with the sources in
    docs/open_questions.md: ``call_s`` 3 s from dispatch to doors open (the scale of the ADA's 3 s
    minimum door-open time), ``door_s`` 4 s for a robot to enter or leave (a passenger enters in
    about 4 s, leaves in 2 to 3 s), ``travel_s`` 8 s for one storey (a hydraulic lift at 0.5 m/s
    over an assumed 4 m storey); ``step_s`` the grid step (`STEP_S`)."""

    call_s: float = 3.0
    door_s: float = 4.0
    travel_s: float = 8.0
    capacity: int = 1
    step_s: float = STEP_S

    def __post_init__(self) -> None:
        for name in ("call_s", "door_s", "travel_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"lift {name} must be a finite number >= 0 seconds, got {v!r}")
        if isinstance(self.capacity, bool) or not isinstance(self.capacity, (int, np.integer)) or self.capacity < 1:
            raise ValueError(f"lift capacity must be an integer >= 1 robots, got {self.capacity!r}")
        if not (isinstance(self.step_s, (int, float)) and math.isfinite(self.step_s) and self.step_s > 0):
            raise ValueError(f"lift step_s must be a finite number > 0 seconds, got {self.step_s!r}")

    def ride_s(self) -> float:
        """Seconds from a call to the rider leaving, the car waiting at the landing."""
        return self.call_s + 2 * self.door_s + self.travel_s

    def to_dict(self) -> dict:
        return asdict(self)


ZERO_TIMES = LiftTimes(0.0, 0.0, 0.0, 1)


class Car:
    """One lift's car (mutable state of a run; rules 1 to 3 and 5 of `LIFT_RULES`).

    Attributes (times in seconds): ``floor`` the floor it is at or bound for; ``dispatched``
    whether it is at work (else idle, doors closed, at ``floor``); ``open_at`` when its doors open
    at ``floor``; ``riders`` the robots inside in boarding order and ``dest`` each one's exit
    floor; ``queues`` the robots that called at each landing, FIFO; ``free_at`` when it last became
    idle; ``last_event`` the last boarding or leaving."""

    def __init__(self, landings: tuple[int, int], times: LiftTimes):
        self.landings, self.times = landings, times
        self.floor, self.dispatched, self.open_at, self.free_at, self.last_event = 0, False, 0.0, 0.0, 0.0
        self.riders: list[int] = []
        self.dest: dict[int, int] = {}
        self.queues: tuple[list[int], list[int]] = ([], [])
        self.call_time: dict[int, tuple[float, int]] = {}  # robot -> (time, order of the call)
        self.calls = 0

    def call(self, robot: int, floor: int, now: float) -> None:
        self.queues[floor].append(robot)
        self.calls += 1
        self.call_time[robot] = (now, self.calls)

    def held(self) -> set:
        """The landing nodes held for the riders (rule 5)."""
        return {self.landings[self.dest[r]] for r in self.riders}

    def _full(self) -> bool:
        return len(self.riders) >= self.times.capacity

    def advance(self, now: float) -> None:
        """A loaded car leaves once its doors have closed (and no one queued at its floor can still
        board); an empty car with no one to load goes idle; an idle car goes to the oldest call."""
        t = self.times
        aboard_for_here = any(self.dest[r] == self.floor for r in self.riders)
        if (self.riders and not aboard_for_here and now >= self.open_at + t.door_s
                and (self._full() or not self.queues[self.floor])):
            depart = max(self.open_at + t.door_s, self.last_event)
            self.floor, self.open_at = 1 - self.floor, depart + t.travel_s
        if self.dispatched and not self.riders and now >= self.open_at and not self.queues[self.floor]:
            self.dispatched, self.free_at = False, max(self.open_at, self.last_event)
        if not self.dispatched and (self.queues[0] or self.queues[1]):
            f = min((self.call_time[q[0]], k) for k, q in enumerate(self.queues) if q)[1]  # the oldest call
            start = max(self.free_at, self.call_time[self.queues[f][0]][0])
            self.open_at = start + t.call_s + (t.travel_s if f != self.floor else 0.0)
            self.floor, self.dispatched = f, True

    def can_board(self, robot: int, floor: int, now: float) -> bool:
        """Whether ``robot``, first in ``floor``'s queue, may board now: the car there, doors open, room."""
        return (self.dispatched and self.floor == floor and now >= self.open_at and not self._full()
                and self.queues[floor][:1] == [robot])

    def board(self, robot: int, floor: int, now: float) -> None:
        self.queues[floor].remove(robot)
        self.riders.append(robot)
        self.dest[robot] = 1 - floor
        self.last_event = now

    def can_leave(self, robot: int, now: float) -> bool:
        """Whether rider ``robot`` may leave now: the car at its exit floor, its doors open for
        ``door_s``, and no one who boarded before it still waiting to leave there."""
        first = next((r for r in self.riders if self.dest[r] == self.floor), None)
        return first == robot and now >= self.open_at + self.times.door_s

    def leave(self, robot: int, now: float) -> None:
        self.riders.remove(robot)
        del self.dest[robot]
        self.last_event = now

    def state(self, now: float) -> tuple:
        """The car's part of the joint state (livelock detector) after `advance` at ``now``: its
        riders with their exit floors, its queues, and its times relative to ``now``, those past
        as 0 (after `advance` nothing that is due waits on a time in the past but the robots' turns)."""
        if not self.dispatched:  # idle: its old times no longer matter
            return (self.floor, False, tuple(self.queues[0]), tuple(self.queues[1]))
        return (self.floor, True, tuple((r, self.dest[r]) for r in self.riders), tuple(self.queues[0]), tuple(self.queues[1]),
                round(max(0.0, self.open_at - now), 9), round(max(0.0, self.open_at + self.times.door_s - now), 9))

    def seconds_left(self, now: float) -> float:
        """Seconds until the next rider may leave (0 when it may now, or the car is empty)."""
        if not self.riders:
            return 0.0
        if any(self.dest[r] == self.floor for r in self.riders):
            return max(0.0, self.open_at + self.times.door_s - now)
        depart = max(self.open_at + self.times.door_s, self.last_event)  # its doors close (if no one else boards)
        return max(0.0, depart + self.times.travel_s + self.times.door_s - now)


def lift_turn(car: Car, robot: int, where: tuple, now: float, holder_of, where_of) -> tuple[str, int, int | None]:
    """One turn of ``robot``, queued for or riding in ``car`` (``where``: ("queue", lift, floor) or
    ("car", lift)), at ``now`` (s), by rules 2, 3 and 5 of `LIFT_RULES`: board when the car allows,
    leave when the car allows and the exit landing is free, or swap with the first robot queued on
    that landing for the same car. ``holder_of(node)`` is the robot on a node (None if none),
    ``where_of`` each robot's ``where``. Updates the car only. Returns (action, exit landing, the
    robot that boards in a swap), action one of "wait", "board", "leave", "swap"."""
    car.advance(now)
    if where[0] == "queue":
        if not car.can_board(robot, where[2], now):
            return "wait", -1, None
        car.board(robot, where[2], now)
        return "board", -1, None
    if not car.can_leave(robot, now):
        return "wait", -1, None
    exit_node = car.landings[car.floor]
    j = holder_of(exit_node)
    if j is not None and where_of[j] == ("queue", where[1], car.floor) and car.queues[car.floor][:1] == [j]:
        car.leave(robot, now)
        car.board(j, car.floor, now)
        return "swap", exit_node, j
    if j is not None:
        return "wait", exit_node, None
    car.leave(robot, now)
    return "leave", exit_node, None


@dataclass(frozen=True, eq=False)
class LiftRun:
    """A run with lifts: ``run`` (`executor.FleetRun`; a robot in a car has node -1 in
    ``run.positions``), ``in_car`` bool (T + 1, n), ``lift_log`` per time a tuple per lift of
    (riders, queued robots, seconds until the first rider may leave), and ``times``."""

    run: FleetRun
    in_car: np.ndarray
    lift_log: tuple
    times: LiftTimes


def lift_caption(entry: tuple) -> str:
    """The fleet video's lift line for one time of `LiftRun.lift_log`: per lift (A, B, ...) its
    riders and the seconds until the next may leave, or who waits for it, or "free"."""
    parts = []
    for k, (riders, queued, left) in enumerate(entry):
        name = f"lift {chr(ord('A') + k)}"
        if riders:
            who = ("robot " if len(riders) == 1 else "robots ") + ", ".join(str(r) for r in riders)
            parts.append(f"{name}: {who}, {left:.0f} s left")
        elif queued:
            parts.append(f"{name}: empty, " + ", ".join(f"robot {r}" for r in queued) + " waiting")
        else:
            parts.append(f"{name}: free")
    return "   ".join(parts)


def _crossing(library: Library) -> dict[int, tuple[int, int, int]]:
    """Landing node -> (lift index, floor, the ride's action)."""
    out = {}
    for k, pair in enumerate(library.channel_nodes):
        for f in (0, 1):
            node, other = int(pair[f]), int(pair[1 - f])
            a = int(np.flatnonzero(library.next_node[node, :4] == other)[0])
            out[node] = (k, f, a)
    return out


def run_policy_lifts(library: Library, q: np.ndarray, task: Task, times: LiftTimes = LiftTimes(), *,
                     max_steps: int = MAX_FLEET_STEPS, handover: str = "ours") -> LiftRun:
    """Execute ``task`` with the greedy policy of the shared table ``q`` (as `executor.run_policy`:
    index-order decisions, a robot following only a lower index, ties of the greedy choice as
    `kernels.greedy_actions`), each channel a lift of `LIFT_RULES`."""
    checks.library(library)
    q = checks.q_table(q, library)
    checks.task(task, library)
    max_steps = checks.max_steps(max_steps)
    if not isinstance(times, LiftTimes):
        raise ValueError(f"times must be a LiftTimes, got {type(times).__name__}")
    next_node, _, bay_nodes, dp_nodes, kind = _arrays(library, handover)
    greedy = kernels.greedy_actions(q, next_node, len(library.bays), len(library.delivery))
    n = task.n_robots
    pos = task.starts.astype(np.int64).copy()
    p, d, stage, active, qptr = kernels.queue_state(n)
    bb, bd = task.books.bay.astype(np.int64).copy(), task.books.delivery.astype(np.int64).copy()
    kernels.start_robots(pos, p, d, stage, active, qptr, bb, bd, bay_nodes, dp_nodes, kind)
    sim = _Fleet(library, next_node, greedy, times, pos, (p, d, stage, active, qptr, bb, bd, bay_nodes, dp_nodes, kind))
    return sim.run(max_steps)


class _Fleet:
    """The state of one run of `run_policy_lifts` and its step loop."""

    def __init__(self, library, next_node, greedy, times, pos, queue_args):
        self.library, self.nn, self.greedy, self.times = library, next_node.tolist(), greedy, times
        self.pos, self.qa = pos, queue_args
        self.p, self.d, self.stage, self.active = queue_args[0], queue_args[1], queue_args[2], queue_args[3]
        self.n_bays, self.n_dp = len(library.bays), len(library.delivery)
        self.cross = _crossing(library)
        self.cars = [Car((int(a), int(b)), times) for a, b in library.channel_nodes]
        self.n = pos.shape[0]
        self.where = [None] * self.n  # None on the floor, ("queue", k, f) or ("car", k)
        self.delivered = 0

    def _held(self) -> set:
        return set().union(*(c.held() for c in self.cars))

    def _bits(self, node, me, occ, held):
        bits = 0
        for a in range(4):
            m = self.nn[node][a]
            if m >= 0 and ((occ[m] >= 0 and occ[m] != me) or m in held):
                bits |= 1 << a
        return bits

    def _event(self, i):
        e = kernels.apply_event(i, self.pos, self.stage, self.p, self.d, self.active, *self.qa[4:])
        if e == kernels.DELIVERY:
            self.delivered += 1
        if e == kernels.FINISH:
            self.active[i] = False
        return e != kernels.NO_EVENT

    def _lift_turn(self, i, now, occ) -> bool:
        """Robot ``i``'s turn while queued or riding: board, swap or leave when the car allows.
        Returns whether an event (a task event after leaving the car) happened."""
        for _ in range(3):  # with zero times a call, the boarding and the leaving fall in one turn
            w = self.where[i]
            if w is None:
                return False
            car = self.cars[w[1]]
            action, exit_node, j = lift_turn(car, i, w, now, lambda v: occ[v] if occ[v] >= 0 else None, self.where)
            if action == "wait":
                return False
            if action == "board":
                occ[self.pos[i]] = -1
                self.where[i] = ("car", w[1])
                continue
            if action == "swap":  # rule 5: j boards as i leaves
                self.where[j] = ("car", w[1])
                occ[exit_node] = -1
            occ[exit_node] = i
            self.pos[i] = exit_node
            self.where[i] = None
            car.advance(now)
            return self._event(i)
        return False

    def _row(self):
        return tuple(-1 if self.where[i] is not None and self.where[i][0] == "car" else int(self.pos[i])
                     for i in range(self.n))

    def run(self, max_steps):
        n, st = self.n, self.times.step_s
        rows, in_car, log, stages, goals = [self._row()], [], [], [], []
        steps = np.zeros(n, dtype=np.int64)
        self._record(0.0, in_car, log, stages, goals)
        seen, detections, first, failure, t = {(rows[0], tuple(c.state(0.0) for c in self.cars)): 0}, 0, -1, "", 0
        while t < max_steps and self.active.any():
            now = t * st
            occ = [-1] * len(self.nn)
            for i in range(n):
                if self.active[i] and not (self.where[i] and self.where[i][0] == "car"):
                    occ[self.pos[i]] = i
            had_event, culprit = False, -1
            for i in range(n):
                if not self.active[i]:
                    continue
                steps[i] += 1
                for car in self.cars:
                    car.advance(now)
                if self.where[i] is not None:
                    had_event |= self._lift_turn(i, now, occ)
                    continue
                node = int(self.pos[i])
                held = self._held()
                s = ((((node * self.n_bays + int(self.p[i])) * self.n_dp + int(self.d[i])) * 3 + int(self.stage[i]))
                     * N_BITS + self._bits(node, i, occ, held))
                a = int(self.greedy[s])
                if node in self.cross and a == self.cross[node][2]:
                    k, f, _ = self.cross[node]
                    self.cars[k].call(i, f, now)
                    self.where[i] = ("queue", k, f)
                    had_event |= self._lift_turn(i, now, occ)
                    continue
                target = self.nn[node][a]
                if a != WAIT and ((occ[target] >= 0 and occ[target] != i) or target in held):
                    culprit = i
                    break
                occ[node], occ[target] = -1, i
                self.pos[i] = target
                had_event |= self._event(i)
            t += 1
            for car in self.cars:  # what falls due at the next step's time, before anyone's turn, as in it
                car.advance(t * st)
            rows.append(self._row())
            self._record(t * st, in_car, log, stages, goals)
            if culprit >= 0:
                failure = f"collision: robot {culprit} tried to move onto another robot at step {t}"
                break
            key = (rows[-1], tuple(c.state(t * st) for c in self.cars))
            if had_event:
                seen = {key: t}
            elif key in seen:
                detections += 1
                first = t if first < 0 else first
                seen = {key: t}
            else:
                seen[key] = t
        return self._result(rows, in_car, log, stages, goals, steps, failure, max_steps, detections, first)

    def _record(self, now, in_car, log, stages, goals):
        in_car.append([w is not None and w[0] == "car" for w in self.where])
        log.append(tuple((tuple(c.riders), tuple(c.queues[0] + c.queues[1]), float(c.seconds_left(now)))
                         for c in self.cars))
        stages.append(self.stage.copy())
        g = np.full(self.n, -1, dtype=np.int64)
        bays, dps = self.qa[7], self.qa[8]
        for i in range(self.n):
            if self.stage[i] == TO_BAY:
                g[i] = bays[self.p[i]]
            elif self.stage[i] == CARRY:
                g[i] = dps[self.d[i]]
        goals.append(g)

    def _result(self, rows, in_car, log, stages, goals, steps, failure, max_steps, detections, first):
        stages = np.array(stages, dtype=np.int64)
        done = bool((stages[-1] == DONE).all())
        if not failure and not done:
            failure = f"step cap: not finished within {max_steps} steps"
        run = FleetRun(success=not failure and done, failure=failure, steps_per_robot=steps,
                       total_steps=int(steps.sum()), positions=np.array(rows, dtype=np.int64),
                       books_delivered=self.delivered, stages=stages, goals=np.array(goals, dtype=np.int64),
                       livelocks=detections, first_livelock=first)
        return LiftRun(run=run, in_car=np.array(in_car, dtype=bool), lift_log=tuple(log), times=self.times)

