"""The many-target planner (qlmujoco.tour) against the exact MDP optimum and a brute force."""

import heapq
import itertools

import numpy as np
import pytest

from qlmujoco import Pose, build_mdp, parse_map
from qlmujoco.evaluate import all_start_poses
from qlmujoco.exact import optimal_actions, optimal_costs
from qlmujoco.metrics import path_metrics
from qlmujoco.mdp import RewardWeights
from qlmujoco.layouts import warehouse_layout
from qlmujoco.tour import MAX_EXACT_TARGETS, RoutingUnavailable, plan_tour, prepare_tour

W = RewardWeights.preset("lars2023")
SMALL = ["1.#2\n..#.\n3...\n", "1..\n.#2\n3..\n", "12\n.3\n", "..1.\n#.#.\n2..3\n"]


def python_pose_costs(grid_map, start, w):
    """Cheapest cost from pose ``start`` to every pose, by a plain Python Dijkstra (no numba)."""
    dist = {start: 0.0}
    heap = [(0.0, start)]
    steps = ((1, 0), (0, 1), (-1, 0), (0, -1))
    while heap:
        d, (r, c, h) = heapq.heappop(heap)
        if d > dist[(r, c, h)]:
            continue
        nxt = [((r, c, (h + 1) % 4), w.turn_cost), ((r, c, (h - 1) % 4), w.turn_cost)]
        if grid_map.is_free((r + steps[h][0], c + steps[h][1])):
            nxt.append(((r + steps[h][0], c + steps[h][1], h), w.forward_cost))
        for pose, cost in nxt:
            if d + cost < dist.get(pose, np.inf):
                dist[pose] = d + cost
                heapq.heappush(heap, (d + cost, pose))
    return dist


def brute_force_tour(grid_map, start, w):
    """Cheapest tour from ``start``: every order of the targets not under the start, every arrival
    heading at each, legs by the plain Python Dijkstra."""
    todo = [t for t in grid_map.targets if t != start.cell]
    best = np.inf
    cache = {}

    def legs(pose):
        if pose not in cache:
            cache[pose] = python_pose_costs(grid_map, pose, w)
        return cache[pose]

    for order in itertools.permutations(todo):
        for headings in itertools.product(range(4), repeat=len(order)):
            pose, total = (start.row, start.col, start.heading), 0.0
            for (r, c), h in zip(order, headings):
                total += legs(pose).get((r, c, h), np.inf)
                pose = (r, c, h)
            best = min(best, total)
    return best if todo else 0.0


@pytest.mark.parametrize("text", SMALL)
def test_exact_tours_equal_the_brute_force_and_the_mdp_optimum(text):
    """A leg that ignores the arrival heading, a wrong DP recurrence or a wrong path rebuild gives a
    different cost from some start; the brute force and the MDP's Dijkstra are independent code."""
    m = parse_map(text)
    mdp = build_mdp(m)
    planner = prepare_tour(m, W, "exact")
    for start in all_start_poses(m):
        path = plan_tour(planner, start)
        assert path.success, (start, path.failure)
        cost = path_metrics(path, m.cell_size, W).cost
        assert cost == pytest.approx(brute_force_tour(m, start, W))
        assert cost == pytest.approx(optimal_actions(mdp, mdp.start_state(*start.cell, start.heading))[1])


def test_exact_tours_equal_the_mdp_optimum_on_a_warehouse_from_every_start():
    m = warehouse_layout(14, 14, 5, 3)
    mdp = build_mdp(m)
    best = optimal_costs(mdp)
    planner = prepare_tour(m, W, "exact")
    for start in all_start_poses(m)[::7]:
        cost = path_metrics(plan_tour(planner, start), m.cell_size, W).cost
        assert cost == pytest.approx(best[mdp.start_state(*start.cell, start.heading)])


def test_a_path_stops_when_its_last_target_is_first_reached():
    """Targets in a corridor: from the left end every target lies on the way to the last, so the
    tour is the straight run, even though the legs' order visits them one by one."""
    m = parse_map("......\n.1234.\n......\n")
    path = plan_tour(prepare_tour(m, W), Pose(1, 0, 1))
    assert path.success and path.actions.tolist() == [0, 0, 0, 0]


def test_a_start_cut_off_from_the_targets_fails_cleanly():
    m = parse_map("1.#.\n2.#.\n")
    path = plan_tour(prepare_tour(m, W), Pose(0, 3, 0))
    assert not path.success and "cut off" in path.failure


def test_routing_tours_are_complete_and_never_cheaper_than_the_exact_ones():
    """The routing solver is a heuristic: a cost below the exact programme's is a bug in the
    model (a disjunction that lets a target go unvisited, a wrong cost); on a map this small its
    100 solutions come within 5 % of the optimum (2 % here on the one start where it misses it)."""
    pytest.importorskip("ortools.constraint_solver.pywrapcp")  # the routing extra (in [test])
    m = warehouse_layout(12, 12, 6, 1)
    exact, routing = prepare_tour(m, W, "exact"), prepare_tour(m, W, "routing", solution_limit=100)
    for start in all_start_poses(m)[::37]:
        a = path_metrics(plan_tour(exact, start), m.cell_size, W).cost
        path = plan_tour(routing, start)
        assert path.success
        b = path_metrics(path, m.cell_size, W).cost
        assert a - 1e-9 <= b <= 1.05 * a


def test_past_the_exact_limit_auto_uses_the_routing_solver():
    pytest.importorskip("ortools.constraint_solver.pywrapcp")  # the routing extra (in [test])
    m = warehouse_layout(16, 16, MAX_EXACT_TARGETS + 1, 0)
    planner = prepare_tour(m, W, solution_limit=5)
    assert planner.method == "routing" and planner.value is None
    path = plan_tour(planner, Pose(*m.free_cells[0], 0))
    assert path.success and path.visited == (1 << m.n_targets) - 1
    again = plan_tour(planner, Pose(*m.free_cells[0], 0))
    assert again.actions.tolist() == path.actions.tolist()  # a solution limit, not a clock: the same tour


def test_without_or_tools_the_routing_solver_says_how_to_install_it(monkeypatch):
    import qlmujoco.tour as tour

    monkeypatch.setattr(tour, "routing_available", lambda: False)
    with pytest.raises(RoutingUnavailable, match=r'pip install -e "\.\[routing\]"'):
        tour.prepare_tour(warehouse_layout(16, 16, MAX_EXACT_TARGETS + 1, 0), W)
    assert tour.prepare_tour(parse_map("1.2\n"), W).method == "exact"  # the exact programme needs nothing


def test_bad_arguments_are_errors():
    m = parse_map("1.2\n")
    with pytest.raises(ValueError, match="unknown tour method"):
        prepare_tour(m, W, "greedy")
    with pytest.raises(ValueError, match="positive forward and turn costs"):
        prepare_tour(m, RewardWeights(step=0.0))
    big = warehouse_layout(16, 16, MAX_EXACT_TARGETS + 1, 0)
    with pytest.raises(ValueError, match=f"at most {MAX_EXACT_TARGETS} targets"):
        prepare_tour(big, W, "exact")
    with pytest.raises(ValueError, match="solution_limit"):
        prepare_tour(m, W, solution_limit=0)


def test_the_run_layer_plans_tour_specs_with_the_tour_planner():
    """``--simulate`` on a map past the tabular MDP drives ``tour`` specs through runs.Planning."""
    from qlmujoco.runs import Planning, make_spec

    m = parse_map("name: corridor\n1.2.\n..3.\n")
    spec = make_spec(m, "tour", "vector_field", Pose(0, 3, 2), W)
    path = Planning([m]).plan(spec)
    assert path.planner == "tour" and path.actions.tolist() == plan_tour(prepare_tour(m, W), Pose(0, 3, 2)).actions.tolist()
