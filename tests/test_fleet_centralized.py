"""Centralized planners (`qlmujoco.mapf`): space-time A*, prioritized planning, CBS against a brute-force
optimum; the library's lower bound and the centralized fleet loop (`qlmujoco.fleet`)."""

from __future__ import annotations

import heapq
import itertools

import numpy as np
import pytest

from qlmujoco.mapf.adjacency import check_adjacency, distances_to
from qlmujoco.mapf.cbs import cbs
from qlmujoco.mapf.conflicts import first_conflict, sum_of_costs
from qlmujoco.mapf.prioritized import prioritized_plan
from qlmujoco.mapf.reservation import ReservationTable
from qlmujoco.mapf.space_time_astar import space_time_astar


def grid_graph(rows: int, cols: int, blocked=()) -> tuple[tuple[tuple[int, ...], ...], dict]:
    """4-connected grid without ``blocked`` cells: (adjacency, {(r, c): node id})."""
    cells = [(r, c) for r in range(rows) for c in range(cols) if (r, c) not in set(blocked)]
    ids = {cell: i for i, cell in enumerate(cells)}
    adj = []
    for r, c in cells:
        adj.append(tuple(ids[(r + dr, c + dc)] for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                         if (r + dr, c + dc) in ids))
    return check_adjacency(adj), ids


def assert_valid(neighbors, starts, goals, paths, vanish=None, follow="index"):
    """Each path starts at its start, ends at its goal, moves along edges or waits, and no two
    robots share a node at a time or swap along an edge, nor (``follow="index"``) does a robot
    enter a node that a higher-indexed robot left in the same step (checked here directly, not
    through `first_conflict`). A robot rests at its last node for ever, unless it vanishes there."""
    vanish = vanish or [False] * len(paths)
    length = max(len(p) for p in paths)
    padded = [list(p) + [-1 if gone else p[-1]] * (length - len(p)) for p, gone in zip(paths, vanish)]
    for p, s, g in zip(paths, starts, goals):
        assert p[0] == s
        assert p[-1] in (g if isinstance(g, (set, frozenset)) else {g})
        for u, v in zip(p[:-1], p[1:]):
            assert u == v or v in neighbors[u]
    for t in range(length):
        nodes = [p[t] for p in padded if p[t] >= 0]
        assert len(set(nodes)) == len(nodes), f"vertex conflict at t={t}: {nodes}"
        if t + 1 < length:
            for i, j in itertools.combinations(range(len(paths)), 2):
                a0, a1, b0, b1 = padded[i][t], padded[i][t + 1], padded[j][t], padded[j][t + 1]
                assert not (a0 == b1 and b0 == a1 and a0 != a1 and a1 >= 0 and b1 >= 0), f"swap {i},{j} at t={t}"
                if follow == "index":  # i < j: i may not enter at t + 1 the node j held at t (j still there)
                    assert not (a1 == b0 and a0 != a1 and b1 >= 0 and b1 != b0), f"{i} follows {j} at t={t}"


def brute_force_sum_of_costs(neighbors, starts, goals, vanish=None, follow="index") -> int | None:
    """Optimal sum of costs by Dijkstra over the joint state (positions, finished robots).

    Each step every robot waits or moves; each step costs the number of robots not yet finished.
    A robot at its goal may be declared finished (free of charge); from then on it stays there
    for ever, or, if it vanishes, leaves the graph. So a robot's cost is the time from which it
    rests at its goal (or leaves), as in MAPF's sum of costs. Vertex and swap conflicts, and with
    ``follow="index"`` a robot entering the node a higher-indexed robot leaves in the same step,
    are excluded by enumeration."""
    n = len(starts)
    vanish = vanish or [False] * n
    start = (tuple(starts), frozenset())
    best = {start: 0}
    heap = [(0, 0, start)]
    tie = itertools.count()
    while heap:
        cost, _, state = heapq.heappop(heap)
        if cost > best[state]:
            continue
        pos, done = state
        if len(done) == n:
            return cost
        # Declaring a robot at its goal finished costs nothing.
        for i in range(n):
            if i not in done and pos[i] == goals[i]:
                new = tuple(-1 - k if (k == i and vanish[i]) else p for k, p in enumerate(pos))
                nxt = (new, done | {i})
                if cost < best.get(nxt, 1 << 60):
                    best[nxt] = cost
                    heapq.heappush(heap, (cost, next(tie), nxt))
        options = [(pos[i],) if i in done else (pos[i],) + neighbors[pos[i]] for i in range(n)]
        step_cost = n - len(done)
        for new in itertools.product(*options):
            if len(set(new)) < n:  # vanished robots hold distinct negative placeholders
                continue
            if any(new[i] == pos[j] and new[j] == pos[i] and pos[i] != new[i]
                   for i in range(n) for j in range(i + 1, n)):
                continue
            if follow == "index" and any(new[i] == pos[j] and pos[i] != new[i] and pos[j] >= 0
                                         for i in range(n) for j in range(i + 1, n)):
                continue
            nxt = (new, done)
            c = cost + step_cost
            if c < best.get(nxt, 1 << 60):
                best[nxt] = c
                heapq.heappush(heap, (c, next(tie), nxt))
    return None


def random_graph(rng, rows, cols, n_blocked):
    """A connected random grid graph: rows x cols cells less ``n_blocked`` random ones."""
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    while True:
        blocked = {cells[i] for i in rng.choice(len(cells), n_blocked, replace=False)}
        adj, _ = grid_graph(rows, cols, blocked)
        if (distances_to(adj, 0) < len(adj)).all():
            return adj


def tiny_instance(seed):
    """2 or 3 robots on a graph of 5 to 12 nodes; half the time the robots cyclically trade
    places (goal of robot i = start of robot i - 1), which forces them to interact."""
    rng = np.random.default_rng(seed)
    rows, cols = [(2, 3), (2, 4), (3, 3), (3, 4)][rng.integers(4)]
    adj = random_graph(rng, rows, cols, int(rng.integers(0, 2)))
    n = int(rng.integers(2, 4))
    nodes = [int(x) for x in rng.choice(len(adj), 2 * n, replace=False)] if 2 * n <= len(adj) else None
    if nodes is None or rng.random() < 0.5:
        starts = [int(x) for x in rng.choice(len(adj), n, replace=False)]
        goals = starts[-1:] + starts[:-1]
    else:
        starts, goals = nodes[:n], nodes[n:]
    return adj, starts, goals


TINY_SEEDS = range(20)


# --- space-time A* -----------------------------------------------------------------------------


def test_astar_alone_is_shortest_path():
    adj, ids = grid_graph(4, 5, blocked={(1, 1), (2, 1), (1, 3), (2, 3)})
    dist = distances_to(adj, ids[(3, 4)])
    for s in range(len(adj)):
        path = space_time_astar(adj, s, ids[(3, 4)])
        assert len(path) - 1 == dist[s]


def test_astar_waits_for_a_crossing_robot_and_respects_swaps():
    # A corridor 0-1-2-3-4; another robot goes 4 -> 0 over t = 0..4 and rests at 0.
    adj = check_adjacency([(1,), (0, 2), (1, 3), (2, 4), (3,)])
    res = ReservationTable()
    res.add_path([4, 3, 2, 1, 0], 0)
    # Our robot starts at 0 (but the other rests there from t = 4: it must leave) ... it cannot
    # pass in a corridor: no path.
    assert space_time_astar(adj, 0, 4, res) is None
    # With a side pocket at node 1 (node 5) it can dodge.
    adj = check_adjacency([(1,), (0, 2, 5), (1, 3), (2, 4), (3,), (1,)])
    path = space_time_astar(adj, 0, 4, res)
    assert_valid(adj, [4, 0], [0, 4], [[4, 3, 2, 1, 0], path], follow="any")  # no index rule in this table
    assert path[-1] == 4


def test_astar_goal_reservation_later_robot_passing_goal():
    # Corridor 0-1-2-3-4 with a pocket 5 off node 2. Another robot drives 0 -> 4, crossing node 2
    # at t = 2. Our robot, in the pocket, wants to rest at 2: it may arrive only after t = 2.
    adj = check_adjacency([(1,), (0, 2), (1, 3, 5), (2, 4), (3,), (2,)])
    res = ReservationTable()
    res.add_path([0, 1, 2, 3, 4], 0)
    path = space_time_astar(adj, 5, 2, res)
    assert len(path) - 1 == 3 and path[-1] == 2  # e.g. wait, wait, enter at t = 3
    assert_valid(adj, [0, 5], [4, 2], [[0, 1, 2, 3, 4], path], follow="any")
    # A robot resting on the goal makes it unreachable (found without a search in time).
    res.add_path([4, 2], 10)
    assert space_time_astar(adj, 5, 2, res) is None


def test_follow_reservations_hold_the_index_rule():
    # Corridor 0-1-2-3. The other robot drives 1 -> 2 -> 3 over t = 0..2 and rests at 3; ours
    # starts at 0 and wants 2. Free following: right behind it, 0-1-2 at t = 1, 2.
    adj = check_adjacency([(1,), (0, 2), (1, 3), (2,)])
    free, trail, lead = ReservationTable(), ReservationTable(), ReservationTable()
    free.add_path([1, 2, 3], 0)
    trail.add_path([1, 2, 3], 0, follow=+1)  # the other has the higher index: ours may not follow it
    lead.add_path([1, 2, 3], 0, follow=-1)  # the other has the lower index: following it is allowed
    assert space_time_astar(adj, 0, 2, free) == [0, 1, 2]
    assert space_time_astar(adj, 0, 2, lead) == [0, 1, 2]
    assert space_time_astar(adj, 0, 2, trail) == [0, 0, 1, 2]  # one step behind
    # Lead: a lower-indexed robot may not follow ours, so ours may not hold at t a node the other
    # enters at t + 1. With a pocket 4 off node 1: the other enters 1 from 0 at t = 1 while ours,
    # on 1 at t = 0, would duck into the pocket: allowed only when following is free.
    adj = check_adjacency([(1,), (0, 2, 4), (1, 3), (2,), (1,)])
    free, lead = ReservationTable(), ReservationTable()
    free.add_path([0, 1], 0)
    lead.add_path([0, 1], 0, follow=-1)
    assert space_time_astar(adj, 1, 4, free) == [1, 4]
    assert space_time_astar(adj, 1, 4, lead) is None


def test_astar_blocked_by_a_resting_robot_in_a_corridor():
    adj = check_adjacency([(1,), (0, 2), (1, 3), (2,)])
    res = ReservationTable()
    res.add_path([2], 0)  # rests at 2 for ever
    assert space_time_astar(adj, 0, 3, res) is None
    assert space_time_astar(adj, 0, 1, res) == [0, 1]


def test_astar_respects_max_time():
    adj = check_adjacency([(1,), (0, 2), (1, 3), (2,)])
    assert space_time_astar(adj, 0, 3, max_time=2) is None
    assert space_time_astar(adj, 0, 3, max_time=3) == [0, 1, 2, 3]


# --- prioritized planning and CBS ---------------------------------------------------------------


@pytest.mark.parametrize("follow, cost", [("any", 8), ("index", 9)])
def test_cbs_solves_the_swap_in_a_corridor_with_one_pocket(follow, cost):
    # 0-1-2-3, pocket 4 off node 1. Robots swap ends: one of them must duck into the pocket. By
    # hand: robot 1 ducks (3-2-1-4, waits, then 1-0: 5 steps... ) or robot 0 does; the cheapest,
    # 8 steps, has robot 0 follow robot 1 out of node 1 the step robot 1 leaves it. Under the
    # index rule robot 0 may follow only a lower index: it waits one step more, 9.
    adj = check_adjacency([(1,), (0, 2, 4), (1, 3), (2,), (1,)])
    result = cbs(adj, [0, 3], [3, 0], budget_s=None, follow=follow)
    assert result.status == "solved"
    assert_valid(adj, [0, 3], [3, 0], result.paths, follow=follow)
    assert result.cost == brute_force_sum_of_costs(adj, [0, 3], [3, 0], follow=follow) == cost


@pytest.mark.parametrize("seed", TINY_SEEDS)
@pytest.mark.parametrize("vanishing", [False, True])
@pytest.mark.parametrize("follow", ["index", "any"])
def test_cbs_optimal_and_no_worse_than_prioritized(seed, vanishing, follow):
    """``vanishing``: the first robot leaves the graph at its goal (a finished robot)."""
    adj, starts, goals = tiny_instance(seed)
    vanish = [vanishing] + [False] * (len(starts) - 1)
    optimum = brute_force_sum_of_costs(adj, starts, goals, vanish, follow)
    result = cbs(adj, starts, goals, budget_s=None, max_nodes=20_000, vanish=vanish, follow=follow)
    if optimum is None:
        assert result.status != "solved"
        return
    assert result.status == "solved"
    assert_valid(adj, starts, goals, result.paths, vanish, follow)
    assert result.cost == optimum
    pp = prioritized_plan(adj, starts, goals, vanish=vanish, follow=follow)
    if pp is not None:
        assert_valid(adj, starts, goals, pp, vanish, follow)
        assert sum_of_costs(pp) >= result.cost


def test_tiny_instances_make_robots_interact():
    """The instances above would not catch a planner that ignores the other robots unless some
    optima exceed the sum of the robots' independent shortest paths; and prioritized planning
    must lose (cost or failure) on some, or "CBS no worse" says nothing."""
    harder, pp_worse = 0, 0
    for seed in TINY_SEEDS:
        adj, starts, goals = tiny_instance(seed)
        independent = sum(int(distances_to(adj, g)[s]) for s, g in zip(starts, goals))
        optimum = brute_force_sum_of_costs(adj, starts, goals)
        harder += optimum is not None and optimum > independent
        pp = prioritized_plan(adj, starts, goals)
        pp_worse += optimum is not None and (pp is None or sum_of_costs(pp) > optimum)
    assert harder >= 4 and pp_worse >= 2


@pytest.mark.parametrize("seed", range(6))
def test_prioritized_collision_free_on_larger_random_cases(seed):
    rng = np.random.default_rng(100 + seed)
    adj = random_graph(rng, 6, 7, 8)
    nodes = [int(x) for x in rng.choice(len(adj), 10, replace=False)]
    starts, goals = nodes[:5], nodes[5:]
    pp = prioritized_plan(adj, starts, goals)
    if pp is not None:
        assert_valid(adj, starts, goals, pp)
    result = cbs(adj, starts, goals, budget_s=None, max_nodes=2_000)
    if result.status == "solved":
        assert_valid(adj, starts, goals, result.paths)
        if pp is not None:
            assert result.cost <= sum_of_costs(pp)


def test_first_conflict_finds_vertex_and_swap():
    assert first_conflict([[0, 1, 2], [2, 1, 0]])[:2] == ("vertex", 0)
    assert first_conflict([[0, 1], [1, 0]]) == ("swap", 0, 1, 0, 1, 0)
    # Following a lower index is no conflict, following a higher one is (the executor's decision
    # order), unless following is free; a robot resting at its goal conflicts with a later visitor.
    assert first_conflict([[1, 2, 3], [0, 1, 2]]) is None
    assert first_conflict([[0, 1, 2], [1, 2, 3]]) == ("follow", 0, 1, 1, 0)
    assert first_conflict([[0, 1, 2], [1, 2, 3]], follow="any") is None
    assert first_conflict([[0, 1], [1]], vanish=[False, True]) is None  # robot 1 left the floor at t = 0
    assert first_conflict([[2], [0, 1, 2]]) == ("vertex", 0, 1, 2, 2)
    assert first_conflict([[2], [0, 1, 2]], vanish=[True, False]) is None


def test_a_vanishing_robot_frees_its_goal():
    # Corridor 0-1-2: robot A goes 1 -> 2 and leaves; robot B goes 0 -> 2 behind it.
    adj = check_adjacency([(1,), (0, 2), (1,)])
    assert cbs(adj, [1, 0], [2, 2], budget_s=None).status == "infeasible"  # both cannot rest at 2
    result = cbs(adj, [1, 0], [2, 2], budget_s=None, vanish=[True, False])
    assert result.paths == [[1, 2], [0, 1, 2]]
    res = ReservationTable()
    res.add_path([1, 2], 0, vanish=True)
    assert space_time_astar(adj, 0, 2, res) == [0, 1, 2]


# --- whole task streams in the library ----------------------------------------------------------

from qlmujoco.fleet import load_library  # noqa: E402
from qlmujoco.fleet.bound import lower_bound, min_cost_assignment  # noqa: E402
from qlmujoco.fleet.centralized import run_centralized, run_centralized_detailed  # noqa: E402
from qlmujoco.fleet.tasks import DONE, Books, Task, evaluation_tasks  # noqa: E402


@pytest.fixture(scope="module")
def library():
    return load_library()


def assert_fleet_motion_valid(library, run):
    """Independently of `run_from_positions`: moves along the library's edges, and no two robots
    still on the floor on one node or swapping."""
    pos, stages = run.positions, run.stages
    for t in range(1, pos.shape[0]):
        on_floor = stages[t - 1] != DONE
        for i in np.flatnonzero(on_floor):
            assert pos[t, i] == pos[t - 1, i] or pos[t, i] in library.neighbours(int(pos[t - 1, i]))
        present = pos[t][on_floor]  # a robot that finishes at t still stands on its bay at t
        assert len(set(present.tolist())) == len(present), f"two robots on one node at t={t}"
        for i, j in itertools.combinations(np.flatnonzero(on_floor), 2):
            assert not (pos[t, i] == pos[t - 1, j] and pos[t, j] == pos[t - 1, i] and pos[t, i] != pos[t - 1, i])


@pytest.mark.parametrize("method", ["prioritized", "cbs"])
def test_one_robot_reaches_the_single_robot_optimum(library, method):
    """Alone, both planners drive shortest legs: the total equals the hand-summed chain of
    shortest legs start -> bay -> delivery -> ... -> nearest bay."""
    for task in evaluation_tasks(library, 1, n_runs=3, seed=7):
        run = run_centralized(library, task, 1, method, budget_s=None)
        assert run.success and run.books_delivered == len(task.books)
        d = library.dist
        bays, dps = task.books.bay_nodes(library), task.books.delivery_nodes(library)
        chain = d[task.starts[0], bays[0]] + d[dps[-1], library.bay_nodes].min()
        chain += sum(d[b, p] for b, p in zip(bays, dps)) + sum(d[p, b] for p, b in zip(dps[:-1], bays[1:]))
        assert run.total_steps == chain == lower_bound(library, task)


@pytest.mark.parametrize("n_robots", [3, 6])
def test_fleet_plans_are_collision_free_and_above_the_lower_bound(library, n_robots):
    for task in evaluation_tasks(library, n_robots, n_runs=3, seed=11):
        for method in ("prioritized", "cbs"):
            out = run_centralized_detailed(library, task, n_robots, method, budget_s=None, max_nodes=200)
            run = out.run
            assert run.success, run.failure
            assert run.books_delivered == 10
            assert_fleet_motion_valid(library, run)
            assert run.total_steps >= lower_bound(library, task)
            if method == "cbs":
                assert out.stats.cbs_calls == out.stats.events > 0
                assert 0 <= out.stats.cbs_fallbacks <= out.stats.cbs_calls


def test_lower_bound_by_hand_on_two_robots(library):
    """Two robots, three books: legs summed by hand from the distance table. Book 2 follows book
    0 or book 1 (whichever robot delivers first); the other one's robot returns from there."""
    d = library.dist
    bay, dp = library.bay_nodes, library.delivery_nodes
    books = Books(bay=[0, 4, 2], delivery=[3, 10, 7])
    starts = [int(library.node((0, 6, 4))), int(library.node((1, 1, 4)))]
    ret = d[:, bay].min(axis=1)
    fixed = (d[bay[0], dp[3]] + d[bay[4], dp[10]] + d[bay[2], dp[7]]  # delivery legs
             + d[starts[0], bay[0]] + d[starts[1], bay[4]] + ret[dp[7]])  # first pick-ups; book 2 is last
    after_0 = d[dp[3], bay[2]] + ret[dp[10]]
    after_1 = d[dp[10], bay[2]] + ret[dp[3]]
    assert lower_bound(library, Task(books, starts)) == fixed + min(after_0, after_1)


@pytest.mark.parametrize("seed", range(5))
def test_min_cost_assignment_against_all_permutations(seed):
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(1, 5)), 5
    cost = rng.integers(-5, 20, (rows, cols))
    best = min(sum(cost[r, c] for r, c in enumerate(p)) for p in itertools.permutations(range(cols), rows))
    cols_of = min_cost_assignment(cost)
    assert len(set(cols_of.tolist())) == rows
    assert cost[np.arange(rows), cols_of].sum() == best


def test_step_cap_fails_cleanly(library):
    task = evaluation_tasks(library, 4, n_runs=1, seed=3)[0]
    for method in ("prioritized", "cbs"):
        run = run_centralized(library, task, 4, method, budget_s=None, max_nodes=50, max_steps=15)
        assert not run.success and "step cap" in run.failure
        assert run.positions.shape == (16, 4)


def test_bad_arguments_are_named(library):
    task = evaluation_tasks(library, 2, n_runs=1)[0]
    with pytest.raises(ValueError, match="method"):
        run_centralized(library, task, 2, "astar", budget_s=1.0)
    with pytest.raises(ValueError, match="n_robots"):
        run_centralized(library, task, 3, "cbs", budget_s=1.0)
    with pytest.raises(ValueError, match="starts"):
        run_centralized(library, task.books, 2, "cbs", budget_s=1.0)
