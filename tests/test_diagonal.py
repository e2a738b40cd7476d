"""The 8-move action model (qlmujoco.diagonal): transitions by hand, the exact optimum against a
brute force written here, Q-learning against the optimum, the near-obstacle penalty, the
8-connected baselines and the option checks."""

import heapq
import math

import numpy as np
import pytest

from qlmujoco import Pose, build_mdp, parse_map
from qlmujoco.planners import drive_cells
from qlmujoco.exact import optimal_actions, optimal_costs
from qlmujoco.mdp import FORWARD, LEFT, RIGHT, RewardWeights
from qlmujoco.metrics import path_metrics
from qlmujoco.path import path_from_actions
from qlmujoco.planners import plan_greedy, plan_optimal
from qlmujoco.search import ASTAR8, BFS8, DIJKSTRA8, shortest_path8

W = RewardWeights.preset("lars2023")
R2 = math.sqrt(2.0)
# (drow, dcol) of the eight headings, written out here: 0 +row, then 45 degrees counter-clockwise.
STEP = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]

MAP3 = parse_map("..1\n...\n#..\n", name="three")
"""3 x 3: obstacle at (2, 0), target 1 at (0, 2)."""


def test_eight_move_transitions_on_a_3x3_map_by_hand():
    mdp = build_mdp(MAP3, W, moves=8)
    assert mdp.n_states == 3 * 3 * 8 * 2  # twice the orthogonal model's states
    assert build_mdp(MAP3, W).n_states == 3 * 3 * 4 * 2

    def fwd(r, c, h):
        s = mdp.encode(r, c, h, 0)
        return mdp.decode(mdp.next_state[s, FORWARD]), bool(mdp.collision[s, FORWARD]), mdp.reward[s, FORWARD]

    # Open diagonal (1,1) -> (2,2): cuts past (2,1) and (1,2), both free.
    assert fwd(1, 1, 1)[:2] == ((2, 2, 1, 0), False)
    # (1,0) -> (2,1) cuts past the obstacle (2,0): corner cutting, blocked; the robot stays.
    assert fwd(1, 0, 1)[:2] == ((1, 0, 1, 0), True)
    # (1,1) -> (2,0) enters the obstacle.
    assert fwd(1, 1, 7)[:2] == ((1, 1, 7, 0), True)
    # (2,1) -> (1,0): cuts past (1,1) and the obstacle (2,0): blocked.
    assert fwd(2, 1, 5)[:2] == ((2, 1, 5, 0), True)
    # (0,0) -> (-1,-1): off the grid.
    assert fwd(0, 0, 5)[:2] == ((0, 0, 5, 0), True)
    # (1,1) -> (0,2), the target: its bit is set; reward sqrt(2) * step + target.
    (r, c, h, v), hit, rew = fwd(1, 1, 3)
    assert (r, c, h, v, hit) == (0, 2, 3, 1, False) and rew == pytest.approx(R2 * W.step + W.target)
    # An orthogonal move pays the step, as in the 4-move model; a blocked one the collision too.
    assert fwd(1, 1, 2) == ((1, 2, 2, 0), False, W.step)
    assert fwd(0, 1, 4)[1:] == (True, W.step + W.collision)
    # Turns: 45 degrees, left +1 and right -1 (mod 8), half a 90-degree turn's reward each.
    s = mdp.encode(1, 1, 0, 0)
    assert mdp.decode(mdp.next_state[s, LEFT]) == (1, 1, 1, 0)
    assert mdp.decode(mdp.next_state[s, RIGHT]) == (1, 1, 7, 0)
    assert mdp.reward[s, LEFT] == mdp.reward[s, RIGHT] == pytest.approx((W.step + W.turn) / 2)
    # Every diagonal on a 3 x 3 map passes within a cell of the border, a wall: the penalty applies.
    pen = build_mdp(MAP3, RewardWeights(**(W.to_dict() | {"diagonal": -3.0})), moves=8)
    s = mdp.encode(1, 1, 1, 0)
    assert pen.reward[s, FORWARD] == pytest.approx(R2 * W.step - 3.0)
    assert pen.action_cost[s, FORWARD] == pytest.approx(-R2 * W.step + 3.0)


def _brute_force_costs(grid, weights, penalty):
    """Minimum cost of every (row, col, heading8, visited) to a full visited set, by Dijkstra over
    the reversed graph, with this test's own move rules."""
    rows, cols = grid.shape
    obst = grid.obstacles
    k = grid.n_targets
    full = (1 << k) - 1
    blocked = lambda r, c: not (0 <= r < rows and 0 <= c < cols) or obst[r, c]  # noqa: E731

    def near(r, c):
        return any(blocked(r + a, c + b) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b)

    def successors(r, c, h, v):
        turn = -(weights.step + weights.turn) / 2
        yield (r, c, (h + 1) % 8, v), turn
        yield (r, c, (h - 1) % 8, v), turn
        dr, dc = STEP[h]
        r2, c2 = r + dr, c + dc
        if blocked(r2, c2) or (dr and dc and (blocked(r + dr, c) or blocked(r, c + dc))):
            return
        cost = -weights.step * (R2 if dr and dc else 1.0)
        if dr and dc and (near(r, c) or near(r2, c2)):
            cost += penalty
        t = grid.target_index((r2, c2))
        yield (r2, c2, h, v | (0 if t is None else 1 << t)), cost

    preds = {}
    free = [(r, c) for r in range(rows) for c in range(cols) if not obst[r, c]]
    for r, c in free:
        for h in range(8):
            for v in range(full):
                for nxt, cost in successors(r, c, h, v):
                    preds.setdefault(nxt, []).append(((r, c, h, v), cost))
    dist = {(r, c, h, full): 0.0 for r, c in free for h in range(8)}
    heap = [(0.0, s) for s in dist]
    while heap:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        for p, cost in preds.get(s, []):
            if d + cost < dist.get(p, math.inf):
                dist[p] = d + cost
                heapq.heappush(heap, (d + cost, p))
    return dist


TINY = parse_map("1...\n.#..\n...#\n..2.\n", name="tiny")


@pytest.mark.parametrize("penalty", [0.0, 2.5])
def test_exact_optimum_with_diagonals_equals_a_brute_force(penalty):
    weights = RewardWeights(**(W.to_dict() | {"diagonal": -penalty}))
    mdp = build_mdp(TINY, weights, moves=8)
    brute = _brute_force_costs(TINY, weights, penalty)
    costs = optimal_costs(mdp)
    starts = mdp.evaluation_starts()
    assert len(starts) == len(TINY.free_cells) * 4
    assert {mdp.decode(s)[2] for s in starts} == {0, 2, 4, 6}  # the orthogonal model's poses
    for s0 in starts:
        r, c, h, v = mdp.decode(s0)
        assert costs[s0] == pytest.approx(brute[(r, c, h, v)]), (r, c, h, v)
    for s0 in starts[::5]:
        actions, cost = optimal_actions(mdp, int(s0))
        assert cost == pytest.approx(costs[s0])
        r, c, h, _ = mdp.decode(s0)
        path = path_from_actions(TINY, Pose(r, c, h, 8), actions, "optimal")
        assert path.success
        assert path_metrics(path, TINY.cell_size, weights, TINY.obstacles).cost == pytest.approx(cost)


def test_the_eight_move_optimum_is_never_dearer_than_the_orthogonal_one():
    """The 8-move model holds every orthogonal path at the same cost (a 90-degree turn is two
    45-degree turns at half the price each), so its optimum can only be cheaper, and is on a map
    where a diagonal saves length."""
    c4 = optimal_costs(build_mdp(TINY, W))
    mdp8 = build_mdp(TINY, W, moves=8)
    c8 = optimal_costs(mdp8)
    m4 = build_mdp(TINY, W)
    pairs = [(c4[m4.start_state(r, col, h)], c8[mdp8.start_state(r, col, 2 * h)])
             for r, col in TINY.free_cells for h in range(4)]
    assert all(b <= a + 1e-9 for a, b in pairs)
    assert sum(b < a - 1e-9 for a, b in pairs) > len(pairs) // 2


def test_q_learning_greedy_path_matches_the_exact_optimum_on_a_tiny_map():
    from qlmujoco.planners import plan_ql
    from qlmujoco.qlearning import QLearningConfig, train

    grid = parse_map("...\n.#.\n..1\n", name="q3")
    mdp = build_mdp(grid, W, moves=8)
    result = train(mdp, QLearningConfig(episodes=30_000, gamma=1.0, check_every=5_000), seed=3)
    costs = optimal_costs(mdp)
    for s0 in mdp.evaluation_starts():
        r, c, h, _ = mdp.decode(s0)
        path = plan_ql(mdp, result.q, Pose(r, c, h, 8))
        assert path.success, (r, c, h, path.failure)
        assert path_metrics(path, grid.cell_size, W).cost == pytest.approx(costs[s0]), (r, c, h)


def test_the_penalty_changes_the_reward_only_on_diagonals_next_to_an_obstacle():
    grid = parse_map("1.....\n......\n......\n......\n.....#\n......\n", name="open6")
    plain = build_mdp(grid, W, moves=8)
    pen = build_mdp(grid, RewardWeights(**(W.to_dict() | {"diagonal": -4.0})), moves=8)
    diff = pen.reward - plain.reward
    rows, cols = grid.shape
    blocked = lambda r, c: not (0 <= r < rows and 0 <= c < cols) or grid.obstacles[r, c]  # noqa: E731
    expected = np.zeros_like(diff)
    for r, c in grid.free_cells:
        for h in (1, 3, 5, 7):
            dr, dc = STEP[h]
            if blocked(r + dr, c + dc) or blocked(r + dr, c) or blocked(r, c + dc):
                continue
            ring = [(r + a, c + b) for a in (-1, 0, 1) for b in (-1, 0, 1)]
            ring += [(r + dr + a, c + dc + b) for a in (-1, 0, 1) for b in (-1, 0, 1)]
            if any(blocked(*x) for x in ring):
                for v in range(plain.full_mask):  # the terminal set loops at reward 0
                    expected[plain.encode(r, c, h, v), FORWARD] = -4.0
    free_rows = np.array([not grid.obstacles[plain.decode(s)[:2]] for s in range(plain.n_states)])
    assert np.array_equal(diff[free_rows], expected[free_rows])  # the robot is never on a shelf
    # Interior diagonals far from the obstacle and the border exist, and are not penalised.
    assert diff[plain.encode(1, 1, 1, 0), FORWARD] == 0.0
    assert diff[plain.encode(3, 3, 1, 0), FORWARD] == -4.0  # (4, 4) is next to the shelf (4, 5)


def test_eight_connected_searches_and_the_45_degree_driver():
    free = np.zeros((4, 4), dtype=bool)
    for method in (BFS8, DIJKSTRA8, ASTAR8):
        cells = shortest_path8(method, free, 0, 0, 3, 3)
        assert cells.tolist() == [[0, 0], [1, 1], [2, 2], [3, 3]]
    wall = free.copy()
    wall[1, 0] = True  # (0,0) -> (1,1) would cut past it
    wall[0, 1] = True
    assert shortest_path8(DIJKSTRA8, wall, 0, 0, 3, 3).shape == (0, 2)  # boxed in: no corner cutting
    # Dijkstra is shortest in length: 2 diagonals + 1 straight (2 sqrt 2 + 1) beats BFS's equal-move ties.
    cells = shortest_path8(DIJKSTRA8, free, 0, 0, 3, 2)
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    assert len(cells) == 4 and sorted(steps.tolist()) == [1, 2, 2]
    actions, poses = drive_cells(np.array([[1, 1], [2, 2], [2, 3], [1, 3]]), 0, 8)
    # heading 0 -> 1 (one left), forward; 1 -> 2 (left), forward; 2 -> 4 (two lefts), forward.
    assert actions.tolist() == [LEFT, FORWARD, LEFT, FORWARD, LEFT, LEFT, FORWARD]
    assert poses[-1].tolist() == [1, 3, 4]
    actions, _ = drive_cells(np.array([[1, 1], [1, 0]]), 1, 8)  # heading 1 -> 6: three rights
    assert actions.tolist() == [RIGHT, RIGHT, RIGHT, FORWARD]


def test_greedy_baselines_and_the_optimum_plan_on_the_same_action_set():
    mdp = build_mdp(TINY, W, moves=8)
    start = Pose(0, 3, 0, 8)
    for search in ("dijkstra", "astar", "bfs"):
        path = plan_greedy(TINY, start, search, moves=8)
        assert path.success
        # Every move is an 8-move action the MDP allows: the replayed path has no collision.
        again = path_from_actions(TINY, start, path.actions)
        assert again.success and np.array_equal(again.poses, path.poses)
        assert any(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 2 for a, b in zip(path.cells(), path.cells()[1:]))
    best = plan_optimal(mdp, start)
    assert path_metrics(best, TINY.cell_size, W).cost <= min(
        path_metrics(plan_greedy(TINY, start, s, moves=8), TINY.cell_size, W).cost for s in ("dijkstra", "bfs"))
    with pytest.raises(ValueError, match="8-move planner needs"):
        plan_optimal(mdp, Pose(0, 3, 0))
    with pytest.raises(ValueError, match="needs the 8-move model"):
        build_mdp(TINY, RewardWeights(**(W.to_dict() | {"diagonal": -1.0})))
    with pytest.raises(ValueError, match="moves must be 4"):
        build_mdp(TINY, W, moves=6)


def test_eight_move_metrics_length_and_turns():
    grid = parse_map(".....\n.....\n....1\n", name="m")
    # From (0,0) facing +row: left 45, two diagonals to (2,2), right 45, forward twice along +col... to (2,4).
    path = path_from_actions(grid, Pose(0, 0, 0, 8), [LEFT, FORWARD, FORWARD, LEFT, FORWARD, FORWARD])
    assert path.success
    m = path_metrics(path, 0.5, W, grid.obstacles)
    assert m.length_m == pytest.approx(0.5 * (2 * R2 + 2))
    assert m.turns == 1.0 and m.turns_after_first_move == 0.5  # 45 at the start, 45 at the corner
    assert m.turn_actions == 2
    near = 2  # (0,0) lies on the border, (2,2) on the last row: both diagonals are next to the wall
    assert m.cost == pytest.approx((2 * R2 + 2) * W.forward_cost + 2 * W.turn_cost / 2)
    pen = RewardWeights(**(W.to_dict() | {"diagonal": -1.5}))
    assert path_metrics(path, 0.5, pen, grid.obstacles).cost == pytest.approx(m.cost + near * 1.5)
    with pytest.raises(ValueError, match="needs the map's obstacles"):
        path_metrics(path, 0.5, pen)


BAD_OPTIONS = [
    ("grid_study", ["--map", "lars_map1", "--moves", "6"], "--moves must be 4 or 8, got 6"),
    ("grid_study", ["--map", "lars_map1", "--moves", "8", "--diagonal-penalty", "-1"],
     "--diagonal-penalty must be a finite number >= 0, got '-1'"),
    ("grid_study", ["--map", "lars_map1", "--moves", "8", "--diagonal-penalty", "nan"],
     "--diagonal-penalty must be a finite number >= 0, got 'nan'"),
    ("lars_map1", ["--moves", "8", "--diagonal-penalty", "inf"], "--diagonal-penalty must be a finite number >= 0"),
    ("grid_study", ["--map", "lars_map1", "--diagonal-penalty", "2"], "--diagonal-penalty 2 needs --moves 8"),
    ("render_video", ["--moves", "6"], "--moves must be 4 or 8, got 6"),
    ("library_multiagent", ["--moves", "8"], "--moves must be 4 (the two-floor library's fleet moves along 4-connected"),
    ("diagonal_study", ["--penalties", "0", "-2"], "--penalties must be a finite number >= 0, got '-2'"),
]


@pytest.mark.parametrize("command, argv, says", BAD_OPTIONS, ids=[f"{c} {' '.join(a)}" for c, a, _ in BAD_OPTIONS])
def test_bad_moves_options_are_one_line_and_exit_2_before_any_work(tmp_path, capsys, command, argv, says):
    from qlmujoco.studies import commands

    out = tmp_path / "out"
    out_arg = ["--out", str(out / "v.mp4") if command == "render_video" else str(out)]
    with pytest.raises(SystemExit) as exit_:
        commands.run(command, argv + out_arg)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error: " in err[0] and says in err[0], err
    assert not out.exists()


def test_the_diagonal_study_end_to_end_on_a_tiny_map(tmp_path):
    """Both models on one small map: twice the states, the 8-move optimum no dearer from any start,
    every row tagged with its model, and the MuJoCo run of each planner driven once per distinct path."""
    from qlmujoco.studies import diagonal_study

    m = tmp_path / "tiny4.txt"
    m.write_text("name: tiny4\n1...\n....\n.#..\n...2\n")
    summary = diagonal_study.main(["--maps", str(m), "--warehouses", "--penalties", "0", "50", "--seeds", "1",
                                   "--converge-cap", "20000", "--starts", "1", "--jobs", "1",
                                   "--out", str(tmp_path / "out")])
    train = {(r["moves"], r["penalty"]): r for r in summary["train"]}
    assert train[(8, 0.0)]["n_states"] == 2 * train[(4, 0.0)]["n_states"] == 2 * 4 * 4 * 4 * 4
    plan = {(r["moves"], r["penalty"], r["planner"]): r for r in summary["plan"]}
    assert plan[(8, 0.0, "optimal")]["cost"] < plan[(4, 0.0, "optimal")]["cost"]
    assert plan[(8, 0.0, "optimal")]["diagonals"] > 0
    # W = 50 prices every near-obstacle diagonal out: on a 4 x 4 map every diagonal is next to the wall.
    assert plan[(8, 50.0, "optimal")]["near_diagonals"] == 0
    assert plan[(8, 50.0, "optimal")]["cost"] == pytest.approx(plan[(4, 0.0, "optimal")]["cost"])
    sims = {(r["moves"], r["penalty"], r["planner"]): r for r in summary["sim"]}
    assert set(sims) == {(4, 0.0, p) for p in ("optimal", "ql", "dijkstra")} | {(8, 0.0, "dijkstra")} | {
        (8, w, p) for w in (0.0, 50.0) for p in ("optimal", "ql")}
    assert all(r["runs"] == 1 for r in sims.values())
    assert (tmp_path / "out" / "sim.csv").is_file() and (tmp_path / "out" / "summary.json").is_file()
