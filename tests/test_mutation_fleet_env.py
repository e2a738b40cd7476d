"""`LibraryFleetEnv` against the fleet executor with two and three robots, one of them leaving
early (issue 26, the mutation run): the environment, given the moves the executor made, is at the
same nodes and stages at every step, terminates each robot in the step it is back, and observes
each robot in the state written out here from the positions (eq. 3.1: node, book, stage, the
neighbour bits of the robots still on the floor)."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import train
from qlmujoco.fleet.env import LibraryFleetEnv
from qlmujoco.fleet.executor import run_policy
from qlmujoco.fleet.layout import N_ACTIONS, WAIT, parse_library
from qlmujoco.fleet.rules import n_states
from qlmujoco.fleet.tasks import CARRY, DONE, RETURN, TO_BAY, Books, Task

TWO_BAYS = (Path(__file__).parent / "data" / "fleet_two_bays.txt").read_text(encoding="utf-8")
N_BITS = 16


@pytest.fixture(scope="module")
def lib():
    return parse_library(TWO_BAYS)


def state(lib, node, p, d, stage, bits):
    nb, nd = len(lib.bays), len(lib.delivery)
    return (((node * nb + p) * nd + d) * 3 + stage) * N_BITS + bits


def shortest_path_table(lib):
    """Q = -(1 + distance after the move) - [wait] with nobody around, then T8 (-100 onto robots)."""
    nb, nd = len(lib.bays), len(lib.delivery)
    q = np.full((n_states(lib), N_ACTIONS), -1e3)
    for node in range(lib.n_nodes):
        for p in range(nb):
            for d in range(nd):
                goals = {TO_BAY: [lib.bay_nodes[p]], CARRY: [lib.delivery_nodes[d]], RETURN: list(lib.bay_nodes)}
                for stage, g in goals.items():
                    for a in range(N_ACTIONS):
                        m = lib.next_node[node, a]
                        if m >= 0:
                            q[state(lib, node, p, d, stage, 0), a] = -1 - lib.dist[m, g].min() - (a == WAIT)
    train.transfer_to_neighbours(q)
    return q


def books_held(stages, n_books, books):
    """(p, d) of each robot at each time by the queue rule: robot i < B takes book i at time 0;
    a robot that enters TO_BAY later takes the next book, robots in index order."""
    t_end, n = stages.shape
    pd = np.zeros((t_end, n, 2), dtype=int)
    nxt = min(n, n_books)
    for i in range(nxt):
        pd[0, i] = books[i]
    for t in range(1, t_end):
        pd[t] = pd[t - 1]
        for i in range(n):
            if stages[t, i] == TO_BAY and stages[t - 1, i] != TO_BAY:
                pd[t, i] = books[nxt]
                nxt += 1
    assert nxt == n_books  # every book was handed out
    return pd


def expected_observation(lib, pos, active, p, d, stage, i):
    bits = 0
    if active[i]:
        for a in range(4):
            m = lib.next_node[pos[i], a]
            if m >= 0 and any(active[j] and pos[j] == m for j in range(len(pos)) if j != i):
                bits |= 1 << a
    return state(lib, pos[i], p, d, min(stage, RETURN), bits)


def move_of(lib, a, b):
    return WAIT if a == b else int(np.flatnonzero(lib.next_node[a, :4] == b)[0])


@pytest.mark.parametrize("starts, books", [
    ([22, 8, 3], [(1, 1), (0, 0)]),    # robot 2 starts on bay 1 with no book: leaves at time 0
    ([7, 16, 10], [(0, 1), (1, 0)]),   # robot 2 has no book, returns from 10 to a bay and leaves
    ([11, 19], [(1, 1), (0, 0), (1, 0)]),  # two robots, three books: robot 1 takes the third
])
def test_the_environment_follows_the_executor_step_by_step(lib, starts, books):
    q = shortest_path_table(lib)
    task = Task(Books(bay=[b for b, _ in books], delivery=[d for _, d in books]), starts)
    run = run_policy(lib, q, task, max_steps=80)
    assert run.success, run.failure
    n = len(starts)
    pd = books_held(run.stages, len(books), books)
    env = LibraryFleetEnv(lib, n_robots=n, n_books=len(books), max_steps=80)
    obs, infos = env.reset(options={"task": task})
    names = [f"robot_{i}" for i in range(n)]
    left_at = {}
    for t in range(run.positions.shape[0]):
        pos, stage = run.positions[t], run.stages[t]
        active = stage != DONE
        if t == 0:
            assert env.agents == [a for a, on in zip(names, active) if on]
            for i in np.flatnonzero(~active):
                left_at[i] = 0
        for i, a in enumerate(names):
            if a not in obs:
                continue
            assert infos[a]["node"] == pos[i] and infos[a]["stage"] == stage[i], (t, a)
            assert obs[a] == expected_observation(lib, pos, active, pd[t, i, 0], pd[t, i, 1], stage[i], i), (t, a)
        if t + 1 == run.positions.shape[0]:
            break
        live = list(env.agents)
        actions = {a: move_of(lib, pos[names.index(a)], run.positions[t + 1, names.index(a)]) for a in live}
        # robot 0 decides first in the executor: on the environment's observation
        if "robot_0" in live:
            s = obs["robot_0"]
            avail = [b for b in range(N_ACTIONS) if lib.next_node[pos[0], b] >= 0]
            best = WAIT
            for b in avail:
                if q[s, b] > q[s, best]:
                    best = b
            assert actions["robot_0"] == best
        obs, rew, term, trunc, infos = env.step(actions)
        assert set(obs) == set(term) == set(rew) == set(live)
        for a in live:
            i = names.index(a)
            assert term[a] == (run.stages[t + 1, i] == DONE) and not trunc[a]
            if term[a]:
                left_at[i] = t + 1
        assert env.agents == [a for a in live if not term[a]]
    assert env.agents == []
    assert len(left_at) == n
    # the robots leave at different times: one of them leaves while the others are still on the floor
    assert len(set(left_at.values())) > 1


def test_a_robot_that_finishes_beside_another_observes_no_neighbour(lib):
    """Robot 1 has no book and steps from node 1 onto bay 0 (node 0), finishing; robot 0 waits on
    node 4, right below the bay. Robot 1's last observation is (node 0, book 0, 0, returning) with
    no neighbour bits, and robot 0, beside the bay, no longer sees robot 1 there."""
    env = LibraryFleetEnv(lib, n_robots=2, n_books=1, max_steps=10)
    env.reset(options={"task": Task(Books(bay=[1], delivery=[0]), [4, 1])})
    obs, _, term, _, infos = env.step({"robot_0": WAIT, "robot_1": 2})  # 2 = left: 1 -> 0
    assert term == {"robot_0": False, "robot_1": True} and infos["robot_1"]["node"] == 0
    assert obs["robot_1"] == state(lib, 0, 0, 0, RETURN, 0)
    assert obs["robot_0"] == state(lib, 4, 1, 0, TO_BAY, 0)
