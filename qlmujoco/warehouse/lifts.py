"""Lifts as resources in the lifelong simulator's two-floor library (section 4.3; issue 25 item 2).

The warehouse study's ``library`` problem (`qlmujoco.warehouse.problems.library_problem`) joins its
floors by the access channels of chapter 3, whose ride is one move (``lifts`` None in
`qlmujoco.warehouse.lifelong.run_lifelong`, Table 8's "teleportation"). With a
`qlmujoco.fleet.lifts.LiftTimes` each channel becomes a lift car: the same `qlmujoco.fleet.lifts.Car`
(call, door and travel times, capacity, one FIFO queue per landing, the oldest call served first)
that ``library_multiagent --lifts resource`` drives, under the rules of `LIFT_RULES`:

1. Seats: the planners' graph (`LiftBank.graph`) is the problem's with ``capacity`` seat nodes per
   lift added, joined to nothing: a robot in a car stands on one of its lift's seats. The channel
   edge stays in the graph, so a planner's distances count a ride as one move, as under
   teleportation (the planners are not taught the lift's times).
2. Calls, before each step is planned: a robot standing on a landing whose goal lies beyond the
   ride (the ride is a first move of a shortest route, ``d(landing) == 1 + d(far landing)`` in the
   problem's distances to its goal) calls the lift; so does a robot whose planned move is the
   ride. The robot joins that landing's queue and stays on the landing, occupying it, until it
   boards. (Calls wait for no planner: a planner that holds queued robots in place would never
   plan a ride onto a far landing where a robot waits for the same car, and both would wait
   forever.)
3. Parking: queued robots and riders stay, whatever is planned for them. The planner is told: their
   goal this step is the node they stand on, and a planner whose ``takes_parked`` is true
   (`qlmujoco.mapf.pibt.PIBTPlanner`, `qlmujoco.mapf.lacam.LaCAMPlanner`) gets the mask and holds
   them in place itself. Then the simulator stops every planned move onto the node of a robot that
   stays, repeated until none is left (a robot that stays makes the robot behind it stay), so the
   step made is legal; the stopped robot-steps are counted (``lift_stops``: what planning without
   knowing the lift costs).
4. Events, after the step's moves, at the step's time ``t * step_s`` (s), robots in index order: a
   queued robot boards when `Car.can_board` allows (it moves from the landing to a free seat); a
   rider leaves when `Car.can_leave` allows and its exit landing is free (it moves onto the
   landing), or swaps with the first robot queued on that landing for the same car (which boards as
   it leaves). Otherwise the rider waits in the car. A robot that called at step t0 from an idle
   car at its floor stands on the far landing from time t0 + `ride_steps_from_idle` (t0 + 1 +
   ceil((call_s + 2 door_s + travel_s) / step_s) when the door time covers the wait for the
   boarding turn); with every time 0 a ride takes one step, as under teleportation.
5. Blackout: a rider receives no command (rule 3) and is no one's neighbour (a seat has no edges).
   The planner sees it again on its exit landing and plans it from what it observes then.
6. While a robot is out of contact the fleet plans around its seat. Its exit landing is not held:
   the planners' convention (positions, goals) has no way to block a node without a robot on it, so
   a rider whose landing is taken waits in the car (library_multiagent's rule 5 holds the landing
   instead; the records tell the two apart by their study).

Not covered: the learned methods (their tables are trained on the graph without seats; the learned
fleet with lifts is ``library_multiagent --lifts resource``) and the rotation model (the library is
not a grid).
"""

from __future__ import annotations

import math

import numpy as np

from ..fleet.lifts import Car, LiftTimes, lift_turn
from .problem import Problem, ProblemError

LIFT_RULES = __doc__[__doc__.index("1. Seats") : __doc__.index("Not covered")]


def channels_of(problem: Problem) -> list[tuple[int, int]]:
    """The (floor 0, floor 1) landing nodes of each lift of ``problem``; ProblemError without any."""
    pairs = problem.extra.get("channels") if problem.extra else None
    if not pairs:
        raise ProblemError(f"--lifts resource: {problem.name} has no lifts (only the two-floor library, "
                           f"--problem library, has access channels)")
    return [(int(a), int(b)) for a, b in pairs]


class LiftBank:
    """The lifts of one lifelong run (module docstring): cars, seats, queues and counts.

    Attributes:
        graph: the planners' graph (the problem's, ``base``, plus the seats, numbered from its
            node count).
        where: per robot None (on the floor), ("queue", lift, floor) or ("car", lift).
        rides: rides finished (robots that left a car); ride_steps: steps from each call to the
            leaving, summed over finished rides; queue_steps, car_steps: robot-steps spent queued
            and in a car; stops: robot-steps whose planned move rule 3 stopped (parked robots'
            own moves not counted).
    """

    def __init__(self, problem: Problem, times: LiftTimes, n_robots: int, base=None, distances=None):
        """``base``: the problem's graph (built when None); ``distances(goal)``: grid4 distances to
        ``goal`` on it (the run's cached ones, `lifelong.TaskState.dist_to`; computed when None)."""
        from qlmujoco.mapf.graph import distances_to, graph_from_adjacency

        if not isinstance(times, LiftTimes):
            raise ValueError(f"lifts must be a qlmujoco.fleet.lifts.LiftTimes, got {type(times).__name__}")
        self.times, self.problem = times, problem
        self.landings = channels_of(problem)
        cap = times.capacity
        rows = np.asarray(problem.adjacency, dtype=np.int32)
        seats = np.full((len(self.landings) * cap, rows.shape[1]), -1, dtype=np.int32)
        self.base = problem.graph() if base is None else base
        self.distances = distances or (lambda goal: distances_to(self.base, goal))
        self.graph = graph_from_adjacency(np.vstack([rows, seats]))
        n_base = self.base.n_nodes
        self.seats = [list(range(n_base + k * cap, n_base + (k + 1) * cap)) for k in range(len(self.landings))]
        self.cars = [Car(pair, times) for pair in self.landings]
        self.call_of = {}  # landing node -> (lift, floor)
        for k, (a, b) in enumerate(self.landings):
            self.call_of[a], self.call_of[b] = (k, 0), (k, 1)
        self.where: list = [None] * n_robots
        self.called_at = np.zeros(n_robots, dtype=np.int64)
        self.rides = self.ride_steps = self.queue_steps = self.car_steps = self.stops = 0

    # -- what the planner is told ---------------------------------------------------------------

    def parked(self) -> np.ndarray:
        """bool (n,): robots queued or in a car (rule 3)."""
        return np.array([w is not None for w in self.where], dtype=bool)

    def task_positions(self, pos: np.ndarray) -> np.ndarray:
        """``pos`` with each rider on its exit landing (where it will be; the task stream's
        distances are the problem's graph's, which has no seats)."""
        out = pos.copy()
        for i, w in enumerate(self.where):
            if w is not None and w[0] == "car":
                car = self.cars[w[1]]
                out[i] = car.landings[car.dest[i]]
        return out

    def planner_goals(self, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """``goals`` with each parked robot's set to the node it stands on (rule 3)."""
        out = goals.copy()
        parked = self.parked()
        out[parked] = pos[parked]
        return out

    # -- the step -------------------------------------------------------------------------------

    def call(self, pos: np.ndarray, goals: np.ndarray, t: int) -> None:
        """Rule 2's calls before planning: each robot on a landing whose goal lies beyond the ride."""
        for i in range(len(self.where)):
            v = int(pos[i])
            lift = self.call_of.get(v)
            if self.where[i] is not None or lift is None or int(goals[i]) == v:
                continue
            far = self.landings[lift[0]][1 - lift[1]]
            d = self.distances(int(goals[i]))
            if d[v] == 1 + d[far]:
                self._call(i, lift, t)

    def _call(self, i: int, lift: tuple[int, int], t: int) -> None:
        self.cars[lift[0]].call(int(i), lift[1], t * self.times.step_s)
        self.where[i] = ("queue", lift[0], lift[1])
        self.called_at[i] = t

    def execute(self, pos: np.ndarray, planned: np.ndarray, t: int) -> np.ndarray:
        """The step made of the planned one (rules 2 and 3): planned rides made calls, parked robots and
        callers kept in place, every move onto a staying robot's node stopped. Returns the next
        positions (int32 (n,))."""
        nxt = np.asarray(planned, dtype=np.int32).copy()
        stay = self.parked()
        for i in np.flatnonzero(~stay):
            v, u = int(pos[i]), int(nxt[i])
            lift = self.call_of.get(v)
            if lift is not None and u != v and self.call_of.get(u, (None,))[0] == lift[0]:
                self._call(int(i), lift, t)
                stay[i] = True
        moving = (nxt != pos) & ~stay
        nxt[stay] = pos[stay]
        entering = {int(nxt[j]): int(j) for j in np.flatnonzero(moving)}
        todo = [int(k) for k in np.flatnonzero(~moving)]
        while todo:  # whoever meant to enter the node of a robot that stays stays too
            j = entering.get(int(pos[todo.pop()]))
            if j is not None and moving[j]:
                moving[j] = False
                nxt[j] = pos[j]
                self.stops += 1
                todo.append(j)
        return nxt

    def events(self, pos: np.ndarray, t: int) -> None:
        """Boardings, leavings and swaps at the step's time (rule 4); moves ``pos`` in place."""
        now = t * self.times.step_s
        occupant = {int(v): i for i, v in enumerate(pos.tolist())}
        for i in range(len(self.where)):
            for _ in range(3):  # with zero times a call, the boarding and the leaving fall in one step
                if not self._event(i, now, pos, occupant, t):
                    break
        for car in self.cars:
            car.advance(now)
        self.queue_steps += sum(w is not None and w[0] == "queue" for w in self.where)
        self.car_steps += sum(w is not None and w[0] == "car" for w in self.where)

    def _event(self, i: int, now: float, pos: np.ndarray, occupant: dict, t: int) -> bool:
        w = self.where[i]
        if w is None:
            return False
        car = self.cars[w[1]]
        action, exit_node, j = lift_turn(car, i, w, now, occupant.get, self.where)
        if action == "wait":
            return False
        if action == "board":
            self._move(i, self._free_seat(w[1], pos), pos, occupant)
            self.where[i] = ("car", w[1])
            return True
        if action == "swap":  # j boards as i leaves
            seat = int(pos[i])
            del occupant[seat]
            pos[i], pos[j] = exit_node, seat
            occupant[exit_node], occupant[seat] = i, j
            self.where[j] = ("car", w[1])
        else:
            self._move(i, exit_node, pos, occupant)
        self.where[i] = None
        self.rides += 1
        self.ride_steps += t + 1 - int(self.called_at[i])
        car.advance(now)
        return False

    def _free_seat(self, lift: int, pos: np.ndarray) -> int:
        taken = set(pos.tolist())
        return next(s for s in self.seats[lift] if s not in taken)  # the car's capacity guarantees one

    @staticmethod
    def _move(i: int, node: int, pos: np.ndarray, occupant: dict) -> None:
        del occupant[int(pos[i])]
        pos[i] = node
        occupant[node] = i

    # -- what the run keeps ----------------------------------------------------------------------

    def state(self, t: int) -> tuple:
        """The cars' part of the joint state (the livelock detector), as `Car.state`."""
        now = t * self.times.step_s
        return tuple(c.state(now) for c in self.cars)

    def bound_graph(self):
        """`bound_graph` of this run's problem and times."""
        return bound_graph(self.problem, self.times)

    def record(self) -> dict:
        """The run record's lift fields."""
        return {"lifts": "resource", "lift_times": self.times.to_dict(), "lift_rides": self.rides,
                "lift_ride_steps_mean": self.ride_steps / self.rides if self.rides else None,
                "lift_queue_steps": self.queue_steps, "lift_car_steps": self.car_steps, "lift_stops": self.stops}


def bound_graph(problem: Problem, times: LiftTimes):
    """The graph of the upper bound with lifts (`qlmujoco.warehouse.bound`, each robot alone): the
    problem's with every channel edge replaced by a path of `ride_steps_from_idle` edges through
    new nodes (numbered from the problem's node count), so that a shortest route counts each ride
    at its least time. No ride is shorter (the car's times add up to at least ``call_s + 2 door_s
    + travel_s`` after the call, made on the step after the robot reached the landing), so the
    bound stays a bound; it is exact for a robot alone whenever the car waits on its floor."""
    from qlmujoco.mapf.graph import graph_from_adjacency

    rows = [[int(v) for v in r if v >= 0] for r in np.asarray(problem.adjacency)]
    k = ride_steps_from_idle(times)
    for a, b in channels_of(problem):
        chain = [a] + list(range(len(rows), len(rows) + k - 1)) + [b]
        rows += [[] for _ in range(k - 1)]
        rows[a][rows[a].index(b)] = chain[1]
        rows[b][rows[b].index(a)] = chain[-2]
        for j in range(1, k):
            rows[chain[j]] = [chain[j - 1], chain[j + 1]]
    return graph_from_adjacency(rows)


def ride_steps_from_idle(times: LiftTimes) -> int:
    """Steps from a call (made at step t0, time t0 * step_s) at an idle car on the caller's floor
    until the rider stands on the far landing, the least any ride takes (rule 4), in step units
    from the call: the robot boards at step b = ceil(call_s / step_s), when the doors have
    opened; the car leaves at max(call_s + door_s, b * step_s) s, arrives travel_s later, and the
    rider leaves at the first step at or after door_s more; it stands on the landing one step on."""
    st = times.step_s
    board = math.ceil(times.call_s / st - 1e-9)
    depart = max(times.call_s + times.door_s, board * st)
    return 1 + math.ceil((depart + times.travel_s + times.door_s) / st - 1e-9)
