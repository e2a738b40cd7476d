"""The fleet's convergence certificate on a library with two bays (nearest bay != own bay), a
hand-counted encounter where a robot enters the node the other has just left, and what the
certificate's repairs may and may not write (issue 26, "Tests the mutation run asks for").

Every expected value comes from plain Python written here: a breadth-first search over
``next_node`` for distances, a rollout and a two-robot simulation that follow the rules of
`qlmujoco.fleet.rules` step by step, and hand counts on the drawn layout.
"""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import certificate, kernels, train
from qlmujoco.fleet.layout import N_ACTIONS, WAIT, parse_library
from qlmujoco.fleet.rules import MAX_FLEET_STEPS, n_states
from qlmujoco.fleet.tasks import CARRY, RETURN, TO_BAY
from fleet_helpers import goal_nodes, greedy, python_rollout

TWO_BAYS = (Path(__file__).parent / "data" / "fleet_two_bays.txt").read_text(encoding="utf-8")
"""Floor 0 (nodes 0-11, row-major)::

    S . . S      0  1  2  3      bays 0 (node 0) and 1 (node 3)
    a . . .      4  5  6  7      delivery point a = node 4
    . E . .      8  9 10 11      channel 9 <-> 20

floor 1 (nodes 12-22, the shelf has no node): ``b . . . / . # . . / . E . .``, b = node 12."""
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


@pytest.fixture(scope="module")
def lib():
    return parse_library(TWO_BAYS)


def test_the_two_bay_library_is_the_one_drawn(lib):
    assert lib.n_nodes == 23 and lib.bay_nodes.tolist() == [0, 3] and lib.delivery_nodes.tolist() == [4, 12]
    assert lib.next_node[9, DOWN] == 20 and lib.next_node[20, DOWN] == 9  # the channel


def bfs(lib, goals) -> np.ndarray:
    """Moves from every node to the nearest of ``goals``, by breadth-first search over the four moves."""
    dist = np.full(lib.n_nodes, 10**6)
    frontier = list(goals)
    dist[frontier] = 0
    while frontier:
        nxt = []
        for m in range(lib.n_nodes):
            if dist[m] < 10**6:
                continue
            if any(lib.next_node[m, a] in frontier for a in range(4)):
                dist[m] = dist[frontier[0]] + 1
                nxt.append(m)
        frontier = nxt
    return dist


def table_towards(lib, target) -> np.ndarray:
    """Q(s, a) = -(1 + BFS moves from the node after a to ``target(p, d, stage)``) - [a is wait]
    for the states with no robot around, -1000 elsewhere; then stage 4's transfer (T8: 80 %, -100
    onto a robot) fills the neighbour states."""
    nb, nd = len(lib.bays), len(lib.delivery)
    q = np.full((n_states(lib), N_ACTIONS), -1e3)
    for p in range(nb):
        for d in range(nd):
            for stage in (TO_BAY, CARRY, RETURN):
                dist = bfs(lib, target(p, d, stage))
                for node in range(lib.n_nodes):
                    s = kernels.encode(node, p, d, stage, 0, nb, nd)
                    for a in range(N_ACTIONS):
                        m = lib.next_node[node, a]
                        if m >= 0:
                            q[s, a] = -1 - dist[m] - (a == WAIT)
    train.transfer_to_neighbours(q)
    return q


def python_encounter(lib, q, row):
    """(steps until both robots left, -1 on a collision or a repeated pair of positions; the
    positions at each time). Robots decide in index order on what they see then; one that reaches
    its leg's goal holds its node to the end of the step and then leaves."""
    nb, nd = len(lib.bays), len(lib.delivery)
    pos = [int(row[0]), int(row[4])]
    task = [tuple(int(x) for x in row[1:4]), tuple(int(x) for x in row[5:8])]
    active = [True, True]
    trace, seen = [tuple(pos)], set()
    t = 0
    while any(active):
        key = tuple(pos[i] if active[i] else None for i in (0, 1))
        if key in seen:
            return -1, trace
        seen.add(key)
        t += 1
        arrived = []
        for i in (0, 1):
            if not active[i]:
                continue
            other = pos[1 - i] if active[1 - i] else -1
            bits = sum(1 << a for a in range(4) if other >= 0 and lib.next_node[pos[i], a] == other)
            p, d, st = task[i]
            a = greedy(lib, q, kernels.encode(pos[i], p, d, st, bits, nb, nd), pos[i])
            target = int(lib.next_node[pos[i], a])
            if a != WAIT and target == other:
                return -1, trace
            pos[i] = target
            if target in goal_nodes(lib, p, d, st):
                arrived.append(i)
        for i in arrived:
            active[i] = False
        trace.append(tuple(pos))
    return t, trace


def nearest_goal(lib, p, d, stage):
    return goal_nodes(lib, p, d, stage)


def own_bay(lib):
    """TO_BAY and CARRY as they should be, RETURN to the robot's own bay p (not the nearest)."""
    return lambda p, d, st: [int(lib.bay_nodes[p])] if st == RETURN else goal_nodes(lib, p, d, st)


# ----------------------------------------------------------------------------------------------
# The single-robot check with two bays


def test_single_robot_rows_leave_out_every_bay_when_returning(lib):
    rows = certificate.single_robot_rows(lib)
    expected = {(n, p, d, st) for st in (TO_BAY, CARRY, RETURN) for n in range(lib.n_nodes) for p in range(2)
                for d in range(2) if n not in goal_nodes(lib, p, d, st)}
    assert {tuple(r) for r in rows.tolist()} == expected and len(rows) == len(expected)
    # hand count: 23 nodes x 2 bays x 2 delivery points per stage, less the goals: 4 x 22 each for
    # to-bay and carry, 4 x 21 returning (both bays are a returning robot's goal)
    assert len(rows) == 88 + 88 + 84


def test_a_shortest_path_table_arrives_in_the_bfs_distance_to_the_nearest_bay(lib):
    check = certificate.single_robot_check(lib, table_towards(lib, lambda p, d, st: nearest_goal(lib, p, d, st)))
    expected = np.array([bfs(lib, goal_nodes(lib, p, d, st))[n] for n, p, d, st in check.rows])
    np.testing.assert_array_equal(check.steps, expected)
    np.testing.assert_array_equal(certificate.goal_distance_moves(lib, check.rows), expected)
    assert (check.excess == 0).all() and check.not_arriving()["total"] == 0
    # the case one bay hides: returning from node 2 with book bay 0, the nearest bay is bay 1 (1 move)
    k = [tuple(r) for r in check.rows.tolist()].index((2, 0, 0, RETURN))
    assert check.steps[k] == 1


def test_returning_to_its_own_bay_counts_moves_beyond_the_nearest(lib):
    """A table that returns to bay p (its book's) rather than the nearest bay arrives, at a bay,
    with excess moves; hand count from node 2 with p = 0: 2 -> 1 -> 0, two moves, one more than
    the nearest bay (node 3)."""
    q = table_towards(lib, own_bay(lib))
    check = certificate.single_robot_check(lib, q)
    brute = np.array([python_rollout(lib, q, *r) for r in check.rows])
    np.testing.assert_array_equal(check.steps, brute)
    assert check.not_arriving()["total"] == 0
    nearest = np.array([bfs(lib, goal_nodes(lib, p, d, st))[n] for n, p, d, st in check.rows])
    np.testing.assert_array_equal(check.excess, check.steps - nearest)
    rows = [tuple(r) for r in check.rows.tolist()]
    assert check.steps[rows.index((2, 0, 0, RETURN))] == 2 and check.excess[rows.index((2, 0, 0, RETURN))] == 1
    assert check.excess[check.rows[:, 3] == RETURN].sum() > 0 and check.excess[check.rows[:, 3] != RETURN].sum() == 0
    assert check.summary()["optimal_share"] < 1.0


def test_heading_for_the_other_bay_never_arrives_unless_it_passes_its_own(lib):
    """To-bay robots steered to the other bay (1 - p) wait there for ever (never arrive), except
    where their path passes their own bay first (from node 4 to bay 1 the first move is up, onto
    bay 0): the check must stop on the robot's own bay, not on any bay."""
    target = lambda p, d, st: [int(lib.bay_nodes[1 - p])] if st == TO_BAY else goal_nodes(lib, p, d, st)
    q = table_towards(lib, target)
    check = certificate.single_robot_check(lib, q)
    brute = np.array([python_rollout(lib, q, *r) for r in check.rows])
    np.testing.assert_array_equal(check.steps, brute)
    rows = [tuple(r) for r in check.rows.tolist()]
    assert check.steps[rows.index((4, 0, 0, TO_BAY))] == 1  # 4 -> 0, its own bay, on the way to bay 1
    assert check.steps[rows.index((2, 0, 0, TO_BAY))] == -1  # 2 -> 3, the other bay, and waits there
    n_fail = int((brute < 0).sum())
    assert 0 < n_fail == check.not_arriving()["to_bay"] == check.not_arriving()["total"]
    assert len(check.failing) == n_fail


# ----------------------------------------------------------------------------------------------
# Encounters with two bays


def brute_force_encounters(lib) -> set[tuple]:
    states = [(p, d, st) for p in range(2) for d in range(2) for st in (TO_BAY, CARRY, RETURN)]

    dist = {k: bfs(lib, goal_nodes(lib, *k)) for k in states}

    def nearer(a, b, p, d, st):
        return dist[p, d, st][a] < dist[p, d, st][b]

    out = set()
    for u in range(lib.n_nodes):
        for v in range(lib.n_nodes):
            if v == u or v not in lib.next_node[u, :4]:
                continue
            for pa, da, sa in states:
                for pb, db, sb in states:
                    if nearer(v, u, pa, da, sa) and nearer(u, v, pb, db, sb):
                        out.add((u, pa, da, sa, v, pb, db, sb))
    return out


def test_encounters_with_two_bays_are_every_head_on_meeting(lib):
    got = [tuple(r) for r in certificate.encounters(lib).astype(int).tolist()]
    assert len(got) == len(set(got)) and set(got) == brute_force_encounters(lib)
    # a robot on 2 returning with book bay 0 heads for the nearest bay, node 3 (bay 1), where a
    # robot bound for bay 0 comes the other way; two returning robots never meet head-on (both
    # head down the same distance field)
    assert (2, 0, 0, RETURN, 3, 0, 0, TO_BAY) in got and (3, 0, 1, TO_BAY, 2, 0, 0, RETURN) in got
    assert (1, 0, 0, RETURN, 2, 0, 0, TO_BAY) not in got  # from 1 the nearest bay is bay 0, away from 2
    assert not any(r[3] == RETURN and r[7] == RETURN for r in got)


@pytest.fixture(scope="module")
def noisy_table(lib):
    """A shortest-path table with seeded noise on the neighbour states: some encounters pass, some
    collide or deadlock."""
    q = table_towards(lib, lambda p, d, st: nearest_goal(lib, p, d, st))
    rng = np.random.default_rng(7)
    bits = np.arange(q.shape[0]) % kernels.N_BITS
    q[bits > 0] += rng.normal(0, 1.5, size=q[bits > 0].shape)
    return q


def test_encounter_check_with_two_bays_agrees_with_a_plain_simulation(lib, noisy_table):
    rows = certificate.encounters(lib)
    check = certificate.encounter_check(lib, noisy_table, rows)
    brute = np.array([python_encounter(lib, noisy_table, r)[0] for r in rows])
    np.testing.assert_array_equal(check.steps, brute)
    assert 0 < check.not_arriving() < len(rows)


def test_a_robot_enters_the_node_the_other_has_just_left(lib):
    """Hand count. Robot 0 on node 1 heads for bay 1 (node 3), robot 1 on node 2 carries a book
    to a (node 4): head-on on edge {1, 2}. Robot 0's table says: with a robot to the right, step
    down; robot 1's, alone on 2, breaks its tie (down to 6 or left to 1, both two moves from a)
    to the left. Step 1: robot 0 1 -> 5, robot 1 (deciding after it) sees 1 free and enters it, 2 -> 1.
    Step 2: robot 0 5 -> 6 (up is robot 1), robot 1 1 -> 5, the node robot 0 has just left.
    Step 3: robot 0 6 -> 2, robot 1 5 -> 4, its goal (it leaves). Step 4: robot 0 2 -> 3, its goal."""
    q = table_towards(lib, lambda p, d, st: nearest_goal(lib, p, d, st))
    nb, nd = len(lib.bays), len(lib.delivery)
    q[kernels.encode(1, 1, 0, TO_BAY, 1 << RIGHT, nb, nd), DOWN] = 0.0
    q[kernels.encode(2, 0, 0, CARRY, 0, nb, nd), LEFT] = 0.0
    row = np.array([[1, 1, 0, TO_BAY, 2, 0, 0, CARRY]], dtype=np.int16)
    steps, trace = python_encounter(lib, q, row[0])
    assert trace == [(1, 2), (5, 1), (6, 5), (2, 4), (3, 4)] and steps == 4
    assert certificate.encounter_check(lib, q, row).steps.tolist() == [4]
    # The same meeting with the indices swapped: robot 0 (carrying, on 2) decides first and steps
    # down to 6; robot 1 on 1 then sees no robot to its right and enters 2 at once.
    swapped = np.concatenate([row[:, 4:], row[:, :4]], axis=1)
    steps, trace = python_encounter(lib, q, swapped[0])
    assert trace[1] == (6, 2) and steps > 0
    assert certificate.encounter_check(lib, q, swapped).steps.tolist() == [steps]


def test_a_robot_at_its_goal_holds_its_node_to_the_end_of_the_step(lib):
    """With the clean shortest-path table (T8 onto robots) the kernel and the plain simulation,
    where a robot that arrives holds its node until the step ends, agree on every encounter, and
    the set holds encounters in which one robot arrives in the first step while the other goes on."""
    q = table_towards(lib, lambda p, d, st: nearest_goal(lib, p, d, st))
    rows = certificate.encounters(lib)
    brute = [python_encounter(lib, q, r) for r in rows]
    assert certificate.encounter_check(lib, q, rows).steps.tolist() == [b[0] for b in brute]
    early = [r for r, (steps, trace) in zip(rows, brute)
             if steps > 1 and (trace[1][0] in goal_nodes(lib, *(int(x) for x in r[1:4]))
                               or trace[1][1] in goal_nodes(lib, *(int(x) for x in r[5:8])))]
    assert early


# ----------------------------------------------------------------------------------------------
# What the repairs write


def bits_of(q):
    return np.arange(q.shape[0]) % kernels.N_BITS


def test_encounter_repair_leaves_the_no_robot_rows_unchanged(lib, noisy_table):
    tr = train._Trainer(lib, train.TrainConfig(), seed=0)
    tr.q = noisy_table.copy()
    failing = certificate.encounter_check(lib, tr.q).failing
    assert len(failing)
    tr.repair_encounters(failing, 1)
    alone = bits_of(tr.q) == 0
    np.testing.assert_array_equal(tr.q[alone], noisy_table[alone])
    assert not np.array_equal(tr.q[~alone], noisy_table[~alone])
    assert tr.repairs[-1].episodes == max(train.MIN_REPAIR_EPISODES, train.ENCOUNTER_EPISODES_PER_STATE * len(failing))


def test_stage_4_keeps_its_learned_rows_and_the_others_copy_the_repaired_values(lib, monkeypatch):
    """After stage 4's single-robot repair, T8 copies the repaired no-robot rows (80 %, -100 onto
    robots) into the neighbour rows stage 4 never visited, and leaves the ones it visited alone.
    The encounter repair (which trains neighbour rows itself) is left out here."""
    tr = train._Trainer(lib, train.TrainConfig(), seed=0)
    tr.q = table_towards(lib, lambda p, d, st: nearest_goal(lib, p, d, st))
    tr.run(4, "fleet", 1, "2 robots", 60, None, 0.2, 0.2, kernels.FINISH, 2, 3, MAX_FLEET_STEPS)
    nb, nd = len(lib.bays), len(lib.delivery)
    # break a carrying state so that the single-robot repair has something to do: 5 <-> 6 cycle
    for node, towards in ((5, 6), (6, 5)):
        q_row = kernels.encode(node, 0, 0, CARRY, 0, nb, nd)
        tr.q[q_row, int(np.flatnonzero(lib.next_node[node] == towards)[0])] = 1e3
    before = tr.q.copy()
    learned = tr.fleet_visited & (bits_of(tr.q) > 0)
    assert learned.any() and (~tr.fleet_visited & (bits_of(tr.q) > 0)).any()
    monkeypatch.setattr(tr, "repair_pairs", lambda: 0)
    tr.certify(4)
    alone = bits_of(tr.q) == 0
    assert not np.array_equal(tr.q[alone], before[alone])  # the single-robot repair changed them
    np.testing.assert_array_equal(tr.q[learned], before[learned])
    q3 = tr.q.reshape(-1, kernels.N_BITS, N_ACTIONS)
    kept = tr.fleet_visited.reshape(-1, kernels.N_BITS)
    for bits in range(1, kernels.N_BITS):
        expected = 0.8 * q3[:, 0, :]
        for a in range(4):
            if bits >> a & 1:
                expected[:, a] = -100.0
        fresh = ~kept[:, bits]
        np.testing.assert_allclose(q3[fresh, bits, :], expected[fresh], rtol=0, atol=0)
