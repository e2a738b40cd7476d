"""The lifelong simulator and the throughput upper bound, against hand counts."""

import numpy as np
import pytest
from warehouse_helpers import AlonePlanner

from qlmujoco.mapf.graph import PlanningTimeout
from qlmujoco.warehouse.bound import task_costs, work_bound
from qlmujoco.warehouse.lifelong import run_lifelong
from qlmujoco.warehouse.problem import Problem
from qlmujoco.warehouse.problems import load_problem


def corridor(length, tasks, assignment="roundrobin", starts=(0,), reveal=1.0, model="grid4", rows=1):
    free = np.ones(rows * length, dtype=bool)
    return Problem(name="corridor", source="test", format="ours", height=rows, width=length, free=free,
                   letters=(), starts=np.array(starts, dtype=np.int32), team_size=len(starts),
                   tasks=tuple(tuple(t) if isinstance(t, tuple) else (t,) for t in tasks), reveal=reveal,
                   assignment=assignment, action_model=model)


@pytest.mark.parametrize("model, steps, expected", [
    ("grid4", 7, 1), ("grid4", 8, 2), ("grid4", 12, 3),        # legs of 4 moves: done at 4, 8, 12
    ("rotation", 9, 1), ("rotation", 10, 2), ("rotation", 16, 3),  # east 4; turn twice + 4 back; again
])
def test_bound_and_simulator_by_hand_on_a_corridor(model, steps, expected):
    p = corridor(5, [4, 0], model=model)
    r = run_lifelong(p, AlonePlanner(), steps=steps)
    assert r.upper_bound == r.tasks_finished == expected


def test_a_task_on_the_robots_own_cell_takes_one_step():
    r = run_lifelong(corridor(3, [0]), AlonePlanner(), steps=5)
    assert r.upper_bound == r.tasks_finished == 5  # arrival is checked after each step's move


@pytest.mark.parametrize("model", ["grid4", "rotation"])
def test_bound_is_exact_for_one_robot_on_warehouse_small(model):
    p = load_problem("warehouse_small")
    r = run_lifelong(p, AlonePlanner(), robots=1, steps=120, action_model=model, time_limit_s=60)
    assert r.valid and r.tasks_finished == r.upper_bound >= 2


def test_roundrobin_gives_robot_k_every_nth_task():
    # robot 0 gets tasks 0, 2, 4 (cells 4, 4, ...), robot 1 tasks 1, 3 (cells 0 ...) on two rows
    p = corridor(5, [4, 5, 4, 5], starts=(0, 9), rows=2)
    r = run_lifelong(p, AlonePlanner(), steps=4)
    # robot 0: 0 -> 4 in 4 moves; robot 1: 9 -> 5 in 4 moves
    assert r.tasks_finished == 2 == r.upper_bound


def test_greedy_queue_runs_out_and_the_run_ends():
    p = corridor(4, [3, 0, 3], assignment="greedy")
    r = run_lifelong(p, AlonePlanner(), steps=100)
    assert r.tasks_finished == 3 and r.ended_early and r.steps_run == 9


def test_nearest_takes_the_cheapest_task_through_its_errands():
    # pool of 2 (reveal 2): task 0 = (4, 0) costs 4 + 4, task 1 = (2,) costs 2: task 1 first, then task 0
    p = corridor(5, [(4, 0), (2,)], assignment="nearest", reveal=2.0)
    r = run_lifelong(p, AlonePlanner(), steps=2)
    assert r.tasks_finished == 1 and r.errands_finished == 1
    r = run_lifelong(p, AlonePlanner(), steps=2 + 2 + 4)  # then to 4 (2 moves) and back to 0 (4 moves)
    assert r.tasks_finished == 2 and r.errands_finished == 3


def test_work_bound_by_hand():
    # costs 3, 1, 2 (cyclic), one robot, 3 steps: nothing held, m = 2 must take both of {3, 1} (4 > 3)
    assert work_bound(np.array([3, 1, 2]), 1, 3, 0, cyclic=True) == 1
    # one held: m = 2 may pick the two cheapest of the first 3, 1 + 2 = 3
    assert work_bound(np.array([3, 1, 2]), 1, 3, 1, cyclic=True) == 2
    assert work_bound(np.array([3, 1, 2]), 2, 4, 0, cyclic=False) == 3  # capped by the queue's 3 tasks
    p = corridor(5, [(4, 0), (2,)], assignment="nearest")
    # robots come from the start 0 or a last errand (0 or 2): task 0 reaches 4 from 2 (2) then 4 back
    # to 0; task 1's cell 2 may be where its robot already is (a last errand): 1 step
    assert task_costs(p.graph(), p.starts, p.tasks).tolist() == [2 + 4, 1]


class Oscillate:
    name = "oscillate"

    def reset(self, graph, model, n, seed):
        self.t = 0

    def step(self, pos, head, goals, limit):
        self.t += 1
        return pos + (1 if self.t % 2 else -1), head


def test_oscillation_is_one_livelock():
    r = run_lifelong(corridor(6, [5]), Oscillate(), steps=20)
    assert r.tasks_finished == 0 and r.livelocks == 1 and r.valid


def test_oscillation_broken_by_finishes_is_no_livelock():
    r = run_lifelong(corridor(2, [1, 0]), Oscillate(), steps=20)  # every step finishes a task
    assert r.tasks_finished == 20 and r.livelocks == 0


def test_going_back_the_way_it_came_after_an_errand_is_no_livelock():
    # one robot fetches at 4 and delivers at 0: on the way back it stands on 3, 2, 1 again, but
    # with another goal; no joint state repeats between two errands
    r = run_lifelong(corridor(5, [(4, 0)], assignment="nearest"), AlonePlanner(), steps=24)
    assert r.tasks_finished == 3 and r.errands_finished == 6 and r.livelocks == 0


class Slow(AlonePlanner):
    name = "slow"

    def step(self, pos, head, goals, limit):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == 2:
            raise PlanningTimeout("no plan")
        return super().step(pos, head, goals, limit)


def test_timeouts_make_every_robot_wait_and_are_counted():
    clock = iter(np.arange(0.0, 1000.0, 0.5))  # each reading 0.5 s later: step 3's answer is late at limit 0.4
    r = run_lifelong(corridor(5, [4, 0]), Slow(), steps=8, time_limit_s=1.2, clock=lambda: next(clock))
    assert r.timeouts == 1 and r.tasks_finished == 1  # one step lost: the second task is not done at 8
    r = run_lifelong(corridor(5, [4, 0]), AlonePlanner(), steps=8, time_limit_s=0.2, clock=lambda: next(clock))
    assert r.timeouts == 8 and r.tasks_finished == 0 and r.livelocks == 0


class Teleport(AlonePlanner):
    name = "teleport"

    def step(self, pos, head, goals, limit):
        return goals.copy(), head


def test_an_invalid_step_fails_the_run_and_is_not_repaired():
    r = run_lifelong(corridor(5, [4, 0]), Teleport(), steps=10)
    assert not r.valid and r.steps_run == 0 and r.tasks_finished == 0
    assert r.violations[0].kind == "illegal_move" and r.record()["valid"] is False


class RandomWalk:
    """Random non-conflicting moves (no following), drawn from the seed: for determinism."""

    name = "random"

    def reset(self, graph, model, n, seed):
        self.graph, self.rng = graph, np.random.default_rng(seed)

    def step(self, pos, head, goals, limit):
        nxt, taken = pos.copy(), set(pos.tolist())
        for i in self.rng.permutation(pos.shape[0]):
            options = [int(u) for u in self.graph.neighbors[pos[i]] if u >= 0 and int(u) not in taken]
            if options and self.rng.random() < 0.8:
                nxt[i] = options[self.rng.integers(len(options))]
                taken.add(int(nxt[i]))
        return nxt, head


def test_seeded_runs_repeat_exactly():
    p = load_problem("wh_14x16_s2", robots=6)
    a, b, c = (run_lifelong(p, RandomWalk(), steps=150, seed=s, action_model="grid4") for s in (5, 5, 6))
    ra, rb, rc = ({k: v for k, v in r.record().items() if not k.startswith("plan_ms")} for r in (a, b, c))
    assert ra == rb and np.array_equal(a.visits, b.visits) and np.array_equal(a.finished_at, b.finished_at)
    assert not np.array_equal(a.visits, c.visits)
