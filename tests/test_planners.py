"""Planners against independent computations: brute force over target orders, BFS distances,
hand counts of turns, and a property test over random small maps."""

import heapq
from collections import deque
from itertools import permutations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from qlmujoco.exact import optimal_actions
from qlmujoco.grid import MapError, load_map, parse_map
from qlmujoco.mdp import FORWARD, LEFT, RIGHT, build_mdp
from qlmujoco.metrics import count_turns, heading_change, path_metrics
from qlmujoco.path import Path, Pose, path_from_actions
from qlmujoco.planners import plan_greedy, plan_ql, plan_optimal, planners_for
from qlmujoco.qlearning import QLearningConfig, train

DR, DC = (1, 0, -1, 0), (0, 1, 0, -1)


def bfs_distances(grid_map, source):
    dist = {source: 0}
    queue = deque([source])
    while queue:
        r, c = queue.popleft()
        for dr, dc in zip(DR, DC):
            n = (r + dr, c + dc)
            if grid_map.is_free(n) and n not in dist:
                dist[n] = dist[(r, c)] + 1
                queue.append(n)
    return dist


def pose_dijkstra(grid_map, sources, fc, tc):
    """Cheapest cost to every (row, col, heading) from a dict of source poses -> cost."""
    dist = dict(sources)
    heap = [(d, p) for p, d in sources.items()]
    heapq.heapify(heap)
    while heap:
        d, (r, c, h) = heapq.heappop(heap)
        if d > dist[(r, c, h)]:
            continue
        succ = [((r, c, (h + 1) % 4), tc), ((r, c, (h - 1) % 4), tc)]
        n = (r + DR[h], c + DC[h])
        if grid_map.is_free(n):
            succ.append(((n[0], n[1], h), fc))
        for p, w in succ:
            if d + w < dist.get(p, np.inf):
                dist[p] = d + w
                heapq.heappush(heap, (d + w, p))
    return dist


def brute_force_optimum(grid_map, start, fc, tc):
    """Minimum over every visiting order of the chained cheapest legs (cell, heading) -> target."""
    todo = [t for t in grid_map.targets if t != start.cell]
    best = np.inf
    for order in permutations(todo):
        frontier = {(start.row, start.col, start.heading): 0.0}
        for t in order:
            dist = pose_dijkstra(grid_map, frontier, fc, tc)
            frontier = {(t[0], t[1], h): dist[(t[0], t[1], h)] for h in range(4) if (t[0], t[1], h) in dist}
        best = min(best, min(frontier.values()))
    return best


def replay_is_consistent(grid_map, path: Path) -> bool:
    """The poses follow from the actions on the map, and a forward move never enters an obstacle."""
    poses = path_from_actions(grid_map, path.start, path.actions).poses
    return np.array_equal(poses, path.poses) and all(grid_map.is_free((r, c)) for r, c, _ in path.poses)


SMALL_MAPS = [
    "1...\n.##.\n...2\n",
    ".1..#\n.#.3.\n..#..\n2....\n",
    "1.#..\n..#.2\n.....\n3#...\n",
]


@pytest.mark.parametrize("text", SMALL_MAPS)
@pytest.mark.parametrize("weights", ["lars2023", "cba2022"])
def test_optimal_matches_brute_force_over_orders(text, weights):
    grid_map = parse_map(text)
    mdp = build_mdp(grid_map, weights)
    w = mdp.weights
    for r, c in grid_map.free_cells:
        for h in range(4):
            start = Pose(r, c, h)
            path = plan_optimal(mdp, start)
            assert path.success
            m = path_metrics(path, grid_map.cell_size, w)
            expected = brute_force_optimum(grid_map, start, w.forward_cost, w.turn_cost)
            assert m.cost == pytest.approx(expected)
            assert replay_is_consistent(grid_map, path)


def test_optimal_cost_equals_undiscounted_return():
    grid_map = parse_map(SMALL_MAPS[1])
    mdp = build_mdp(grid_map)
    s0 = mdp.start_state(0, 0, 0)
    actions, cost = optimal_actions(mdp, s0)
    s, total = s0, 0.0
    for a in actions:
        total += mdp.reward[s, a]
        s = mdp.next_state[s, a]
    assert mdp.terminal[s]
    assert total == pytest.approx(grid_map.n_targets * mdp.weights.target - cost)


@pytest.mark.parametrize("name", ["lars_map1", "lars_map2", "cba_library"])
def test_greedy_baselines_are_chains_of_shortest_paths(name):
    """Each leg is a shortest path, so the moves equal the BFS distances summed along the order in
    which the path first reaches the targets (a target crossed on a shortest leg splits it into
    two shortest pieces)."""
    grid_map = load_map(name)
    dist_from = {cell: bfs_distances(grid_map, cell) for cell in grid_map.targets}
    for r, c in grid_map.free_cells[::3]:
        start = Pose(r, c, (r + c) % 4)
        lengths = []
        for search in ("dijkstra", "astar", "bfs"):
            path = plan_greedy(grid_map, start, search)
            assert path.success and path.collisions == 0
            assert replay_is_consistent(grid_map, path)
            order = []
            for cell in path.cells():
                if cell in grid_map.targets and cell not in order:
                    order.append(cell)
            assert sorted(order) == sorted(grid_map.targets)
            chain = [start.cell] + [t for t in order if t != start.cell]
            expected = sum(
                dist_from[b][a] if a not in dist_from else dist_from[a][b] for a, b in zip(chain, chain[1:])
            )
            assert path.forward_moves == expected
            lengths.append(path.forward_moves)
        assert len(set(lengths)) == 1


def test_greedy_goes_to_the_nearest_target_first():
    # From (0, 0) target 2 at (0, 2) is nearer in straight line than target 1 at (3, 0).
    grid_map = parse_map("..2\n...\n...\n1..\n")
    path = plan_greedy(grid_map, Pose(0, 0, 1), "bfs")
    assert path.cells()[:3] == [(0, 0), (0, 1), (0, 2)]


def test_greedy_breaks_straight_line_ties_towards_the_larger_row_then_column():
    # From (2, 2) the targets at (0, 0) and (4, 4) are equally near; (4, 4) goes first whatever its number.
    for text in ("1....\n.....\n.....\n.....\n....2\n", "2....\n.....\n.....\n.....\n....1\n"):
        cells = plan_greedy(parse_map(text), Pose(2, 2, 0), "bfs").cells()
        assert cells.index((4, 4)) < cells.index((0, 0))
    path = plan_greedy(parse_map("1...2\n"), Pose(0, 2, 1), "bfs")  # same row: the larger column
    assert path.cells()[:3] == [(0, 2), (0, 3), (0, 4)]


@pytest.mark.parametrize(
    "map_name, length_cells, turns, bfs_turns",
    [("lars_map1", (14.19, 1.15), (9.65, 1.89), (9.28, 1.58)), ("lars_map2", (15.44, 1.35), (9.19, 1.58), (8.80, 1.85))],
)
def test_greedy_baselines_reproduce_the_published_tables(map_name, length_cells, turns, bfs_turns):
    # Tables 2 and 3 of the dissertation: Dijkstra length counted in cells including the start
    # (models/maps/README.md), turns ignoring the start heading, averaged over the free start cells.
    grid_map = load_map(map_name)
    weights = build_mdp(grid_map).weights
    rows = {search: [] for search in ("dijkstra", "bfs")}
    for cell in grid_map.free_cells:
        for search in rows:
            m = path_metrics(plan_greedy(grid_map, Pose(int(cell[0]), int(cell[1]), 0), search), 0.5, weights)
            rows[search].append((m.length_m + 0.5, m.turns_after_first_move))
    dijkstra, bfs = np.array(rows["dijkstra"]), np.array(rows["bfs"])
    assert dijkstra[:, 0].mean() == pytest.approx(length_cells[0], abs=0.006)
    assert dijkstra[:, 0].std(ddof=1) == pytest.approx(length_cells[1], abs=0.006)
    assert dijkstra[:, 1].mean() == pytest.approx(turns[0], abs=0.006)
    assert dijkstra[:, 1].std(ddof=1) == pytest.approx(turns[1], abs=0.006)
    assert bfs[:, 1].mean() == pytest.approx(bfs_turns[0], abs=0.006)
    assert bfs[:, 1].std(ddof=1) == pytest.approx(bfs_turns[1], abs=0.006)


def test_greedy_executes_the_initial_rotation():
    grid_map = parse_map("...\n..1\n")
    path = plan_greedy(grid_map, Pose(0, 1, 3), "dijkstra")  # facing -y, the target is at +x/+y
    m = path_metrics(path, 0.5, build_mdp(grid_map).weights)
    assert path.actions[0] in (LEFT, RIGHT)
    assert m.forward_moves == 2
    # Facing exactly away from the first move: a reversal, two turns.
    reverse = plan_greedy(parse_map("1..\n"), Pose(0, 2, 1), "bfs")
    assert list(reverse.actions) == [LEFT, LEFT, FORWARD, FORWARD]
    assert count_turns(1, reverse.move_headings()) == (2, 0)


def test_turn_counting_by_hand():
    assert [heading_change(0, h) for h in range(4)] == [0, 1, 2, 1]
    assert count_turns(0, [0, 0, 2, 2]) == (2, 2)  # one reversal after moving: 2
    assert count_turns(0, [1]) == (1, 0)  # the initial rotation only
    assert count_turns(0, [3, 0, 1, 1]) == (3, 2)
    assert count_turns(2, []) == (0, 0)
    grid_map = parse_map("....\n...1\n")
    path = path_from_actions(grid_map, Pose(0, 0, 1), [FORWARD, LEFT, LEFT, FORWARD, RIGHT, RIGHT, FORWARD])
    m = path_metrics(path, 0.5, build_mdp(grid_map).weights)
    assert (m.forward_moves, m.turns, m.turns_after_first_move, m.turn_actions) == (3, 4, 4, 4)
    assert m.length_m == 1.5
    assert m.cost == pytest.approx(3 * 1 + 4 * 5.55)


def test_path_waypoints_keep_reversals():
    grid_map = parse_map("..1\n")
    path = path_from_actions(grid_map, Pose(0, 0, 1), [FORWARD, LEFT, LEFT, FORWARD, LEFT, LEFT, FORWARD, FORWARD])
    assert path.cells() == [(0, 0), (0, 1), (0, 0), (0, 1), (0, 2)]
    np.testing.assert_allclose(path.waypoints(grid_map)[:3], [[0.25, 0.25], [0.25, 0.75], [0.25, 0.25]])
    assert path.success


def test_a_cut_off_start_fails_cleanly_in_every_planner():
    grid_map = parse_map("1.#.\n2.#.\n")
    mdp = build_mdp(grid_map)
    q = np.zeros((mdp.n_states, 3))
    for name, plan in planners_for(mdp, q).items():
        path = plan(Pose(0, 3, 0))
        assert not path.success and "cut off" in path.failure, name
        assert len(path.actions) == 0


def test_ql_rollout_fails_cleanly_on_cycles_and_collisions():
    grid_map = parse_map("...\n..1\n")
    mdp = build_mdp(grid_map)
    spin = np.zeros((mdp.n_states, 3))
    spin[:, LEFT] = 1.0
    path = plan_ql(mdp, spin, Pose(0, 0, 0))
    assert not path.success and "cycles" in path.failure and len(path.actions) == 4
    bump = np.zeros((mdp.n_states, 3))  # ties go to forward: into the wall at -x
    path = plan_ql(mdp, bump, Pose(0, 0, 2))
    assert not path.success and "collides" in path.failure and path.collisions == 1


def test_unknown_search_is_an_error():
    with pytest.raises(ValueError, match="unknown search 'dfs'"):
        plan_greedy(parse_map(".1\n"), Pose(0, 0, 0), "dfs")


@st.composite
def small_maps(draw):
    rows = draw(st.integers(2, 6))
    cols = draw(st.integers(2, 6))
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    obstacles = draw(st.sets(st.sampled_from(cells), max_size=len(cells) // 3))
    free = [c for c in cells if c not in obstacles]
    assume(len(free) >= 2)
    k = draw(st.integers(1, min(3, len(free) - 1)))
    targets = draw(st.permutations(free))[:k]
    grid = [["#" if (r, c) in obstacles else "." for c in range(cols)] for r in range(rows)]
    for i, (r, c) in enumerate(targets):
        grid[r][c] = str(i + 1)
    text = "\n".join("".join(row) for row in grid)
    try:
        grid_map = parse_map(text)
    except MapError:
        assume(False)
    start_cell = draw(st.sampled_from(free))
    return grid_map, Pose(start_cell[0], start_cell[1], draw(st.integers(0, 3)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_maps(), st.integers(0, 2**16))
def test_every_planner_is_collision_free_and_complete_or_fails_cleanly(case, seed):
    grid_map, start = case
    mdp = build_mdp(grid_map)
    result = train(mdp, QLearningConfig.preset("lars2023", episodes=400, check_every=100, max_steps=60), seed=seed)
    reachable = start.cell in grid_map.target_region
    for name, plan in planners_for(mdp, result.q, max_steps=60).items():
        path = plan(start)
        assert replay_is_consistent(grid_map, path), name
        if path.success:
            assert path.collisions == 0
            assert path.visited == (1 << grid_map.n_targets) - 1
            visited = {cell for cell in path.cells()}
            assert set(grid_map.targets) <= visited
        else:
            assert path.failure
            if name != "ql":
                assert not reachable, (name, path.failure)
    if not reachable:
        assert all(not plan(start).success for plan in planners_for(mdp, result.q).values())


@pytest.mark.parametrize("search", ["dijkstra", "astar", "bfs"])
def test_a_target_crossed_on_a_greedy_leg_counts_as_visited(search):
    """`1#.` / `.#.` / `2..` from (0, 2): target 1 is nearer in straight line (2 cells against
    2.8), and its only shortest path (6 moves) runs through target 2 at (2, 0). Counting the
    crossing, the tour ends at target 1 after 6 moves; ignoring it would add 2 more back to (2, 0)."""
    grid_map = parse_map("1#.\n.#.\n2..\n")
    path = plan_greedy(grid_map, Pose(0, 2, 0), search)
    assert path.success and path.forward_moves == 6
    assert path.cells() == [(0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (1, 0), (0, 0)]
    assert path.visited == 0b11


def test_path_from_actions_into_an_obstacle_or_the_border_stays_put_and_fails():
    grid_map = parse_map(".#1\n...\n")
    path = path_from_actions(grid_map, Pose(0, 0, 1), [FORWARD])  # (0, 1) is a shelf
    assert path.poses.tolist() == [[0, 0, 1], [0, 0, 1]]
    assert path.collisions == 1 and not path.success and "collision" in path.failure
    assert path.forward_moves == 0 and path.cells() == [(0, 0)]
    # Into the border, then a valid tour: the collision still fails it.
    path = path_from_actions(grid_map, Pose(0, 0, 2), [FORWARD, RIGHT, RIGHT, FORWARD, LEFT, FORWARD, FORWARD, LEFT, FORWARD])
    assert path.collisions == 1 and not path.success
    assert path.cells() == [(0, 0), (1, 0), (1, 1), (1, 2), (0, 2)]
    assert path.visited == 0b1
    assert all(grid_map.is_free((r, c)) for r, c, _ in path.poses)


def test_path_from_actions_from_a_start_on_a_target():
    grid_map = parse_map("1.2\n")
    assert path_from_actions(grid_map, Pose(0, 0, 1), [FORWARD, FORWARD]).success  # 1 at the start, then 2
    from_two = path_from_actions(grid_map, Pose(0, 2, 1), [LEFT, LEFT, FORWARD, FORWARD])
    assert from_two.success and from_two.visited == 0b11
    short = path_from_actions(grid_map, Pose(0, 2, 3), [FORWARD])
    assert not short.success and short.visited == 0b10 and "targets [1] not visited" in short.failure
    assert path_from_actions(parse_map("1"), Pose(0, 0, 0), []).success  # nothing left to visit


def test_path_from_actions_rejects_a_bad_start_heading_or_action():
    grid_map = parse_map("..1\n")
    for heading in (-1, 4):
        with pytest.raises(ValueError, match="start heading must be 0..3"):
            path_from_actions(grid_map, Pose(0, 0, heading), [FORWARD])
    with pytest.raises(ValueError, match="unknown action 3"):
        path_from_actions(grid_map, Pose(0, 0, 1), [FORWARD, 3])
