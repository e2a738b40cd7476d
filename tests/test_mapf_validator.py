"""The plan validator: hand-made conflicts of every kind, and random valid plans with conflicts injected."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qlmujoco.mapf.graph import graph_from_adjacency, grid_graph
from qlmujoco.mapf.validator import check_plan, check_transition, kinds_found

# 0 1 2 3
# 4 5 # 7      (# = node 6 blocked)
# 8 9 10 11
FREE = np.ones((3, 4), dtype=bool)
FREE[1, 2] = False
G = grid_graph(FREE)


def kinds(pos, nxt, head=None, nhead=None, follow="any", model=None):
    model = model or ("grid4" if head is None else "rotation")
    return kinds_found(check_transition(G, model, pos, head, nxt, nhead, follow=follow))


def test_legal_steps_pass():
    assert kinds([0, 2], [1, 3]) == set()            # two moves
    assert kinds([0, 1], [0, 1]) == set()            # waits
    assert kinds([0, 1], [1, 2]) == set()            # 0 follows 1 ("any")
    assert kinds([0, 1], [1, 2], follow="lower") == {"follow"}  # 0 follows a higher index
    assert kinds([1, 0], [2, 1], follow="lower") == set()       # 1 follows 0, the lower index
    assert kinds([1, 0], [2, 1], follow="none") == {"follow"}


def test_each_kind_by_hand():
    assert kinds([0, 2], [1, 1]) == {"vertex"}
    assert kinds([0, 1], [1, 0]) == {"swap"}
    assert kinds([0], [2]) == {"illegal_move"}        # a jump of two cells
    assert kinds([3], [4]) == {"illegal_move"}        # node + 1 across the row end (row 0 col 3 -> row 1 col 0)
    assert kinds([5], [6]) == {"blocked"}
    assert kinds([0], [-1]) == {"off_map"}
    assert kinds([11], [12]) == {"off_map"}
    assert kinds([0, 1], [0, 1, 2]) == {"size"}
    # rotation: forward along the heading, turns of 90 degrees, waits are legal
    assert kinds([0], [1], [0], [0]) == set()          # east
    assert kinds([0], [4], [1], [1]) == set()          # south
    assert kinds([0], [0], [0], [1]) == set()
    assert kinds([0], [0], [0], [3]) == set()
    assert kinds([0], [0], [0], [2]) == {"illegal_rotation"}
    assert kinds([0], [1], [1], [1]) == {"illegal_move"}   # moving east while facing south
    assert kinds([0], [1], [0], [1]) == {"illegal_move"}   # moving and turning at once
    assert kinds([0], [0], [0], [4]) == {"off_map"}         # no heading 4
    # a rotating cycle of four on the 2 x 2 block 0 1 / 4 5: allowed when following is
    cyc_pos, cyc_next = [0, 1, 5, 4], [1, 5, 4, 0]
    assert kinds(cyc_pos, cyc_next) == set()
    assert kinds(cyc_pos, cyc_next, follow="none") == {"cycle"}
    assert kinds(cyc_pos, cyc_next, follow="lower") == {"cycle"}


def test_every_violation_is_returned_with_its_step_and_robots():
    plan = np.array([[0, 2, 8], [1, 1, 10], [1, 1, 10]])  # step 0: vertex of 0 and 1, robot 2 jumps 8 -> 10
    found = check_plan(G, "grid4", plan)
    assert {(v.kind, v.step, v.robots) for v in found} == {("vertex", 0, (0, 1)), ("illegal_move", 0, (2,)),
                                                           ("vertex", 1, (0, 1))}
    start_bad = check_plan(G, "grid4", np.array([[6, 6]]))
    assert {(v.kind, v.step) for v in start_bad} == {("blocked", -1), ("vertex", -1)}


def test_adjacency_graph_and_rotation_refused_there():
    g = graph_from_adjacency([[1], [0, 2], [1]])  # a path 0 - 1 - 2
    assert kinds_found(check_transition(g, "grid4", [0], None, [1], None)) == set()
    assert kinds_found(check_transition(g, "grid4", [0], None, [2], None)) == {"illegal_move"}
    with pytest.raises(ValueError):
        check_transition(g, "rotation", [0], [0], [1], [0])


# ----------------------------------------------------------------------------------------------
# Random valid plans (random walks that never share, swap or follow), with conflicts injected


def random_plan(rng, free, n, steps, rotation):
    graph = grid_graph(free)
    cells = np.flatnonzero(free.ravel())
    pos = rng.choice(cells, n, replace=False)
    head = rng.integers(0, 4, n)
    plan, heads = [pos.copy()], [head.copy()]
    for _ in range(steps):
        occupied, taken = set(pos.tolist()), set()
        nxt, nh = pos.copy(), head.copy()
        for i in rng.permutation(n):
            options = [(pos[i], head[i])]
            if rotation:
                options += [(pos[i], (head[i] + 1) % 4), (pos[i], (head[i] + 3) % 4)]
                u = graph.neighbors[pos[i], head[i]]
                if u >= 0:
                    options.append((u, head[i]))
            else:
                options += [(u, head[i]) for u in graph.neighbors[pos[i]] if u >= 0]
            options = [(c, h) for c, h in options if c == pos[i] or (c not in occupied and c not in taken)]
            c, h = options[rng.integers(len(options))]
            nxt[i], nh[i] = c, h
            taken.add(int(c))
        pos, head = nxt, nh
        plan.append(pos.copy())
        heads.append(head.copy())
    return graph, np.array(plan), np.array(heads)


maps = st.integers(0, 2**31 - 1).map(lambda s: np.random.default_rng(s))


@settings(max_examples=40, deadline=None)
@given(rng=maps, rotation=st.booleans(), follow=st.sampled_from(["any", "none", "lower"]))
def test_random_valid_plans_pass(rng, rotation, follow):
    free = rng.random((6, 7)) > 0.2
    free[0, :] = True
    n = int(rng.integers(1, min(8, free.sum())))
    graph, plan, heads = random_plan(rng, free, n, 12, rotation)
    model = "rotation" if rotation else "grid4"
    assert check_plan(graph, model, plan, heads if rotation else None, follow=follow) == []


@settings(max_examples=60, deadline=None)
@given(rng=maps, kind=st.sampled_from(["vertex", "swap", "illegal_move", "off_map", "blocked", "follow",
                                        "illegal_rotation", "cycle"]))
def test_injected_conflicts_are_found(rng, kind):
    """A valid plan of waiting robots, its last step replaced by a conflict of ``kind``
    built on a free 2 x 2 block (and a blocked cell beside it for ``blocked``): the validator finds
    that kind at that step, naming the robots involved."""
    h, w = 6, 8
    free = np.ones((h, w), dtype=bool)
    r, c = int(rng.integers(0, h - 1)), int(rng.integers(0, w - 2))
    block = [r * w + c, r * w + c + 1, (r + 1) * w + c + 1, (r + 1) * w + c]  # a cycle around the block
    free[r, c + 2] = False
    wall = r * w + c + 2
    graph = grid_graph(free)
    others = [v for v in np.flatnonzero(free.ravel()) if v not in block]
    parked = list(rng.choice(others, int(rng.integers(0, 5)), replace=False))
    a, b, d, e = block
    t = int(rng.integers(0, 5))
    rot = kind == "illegal_rotation"
    starts = {"vertex": [a, d], "swap": [a, b], "illegal_move": [a], "off_map": [a], "blocked": [b],
              "follow": [a, b], "illegal_rotation": [a], "cycle": [a, b, d, e]}[kind]
    ends = {"vertex": [b, b], "swap": [b, a], "illegal_move": [d], "off_map": [graph.n_nodes + 3],
            "blocked": [wall], "follow": [b, d], "illegal_rotation": [a], "cycle": [b, d, e, a]}[kind]
    # robots in a random order, the conflict's robots among the parked ones
    order = list(rng.permutation(len(starts) + len(parked)))
    pos0 = np.empty(len(order), dtype=np.int64)
    pos1 = np.empty(len(order), dtype=np.int64)
    for slot, k in enumerate(order):
        pos0[k], pos1[k] = (starts[slot], ends[slot]) if slot < len(starts) else (parked[slot - len(starts)],) * 2
    plan = np.array([pos0] * (t + 1) + [pos1])  # valid waits, then the conflict as the last step
    heads = np.zeros_like(plan)
    if rot:
        heads[t + 1:, order[0]] = 2
    follow = "lower" if kind == "follow" and order[0] < order[1] else "none" if kind in ("follow", "cycle") else "any"
    found = check_plan(graph, "rotation" if rot else "grid4", plan, heads if rot else None, follow=follow)
    involved = tuple(sorted(order[:len(starts)]))
    hits = [v for v in found if v.kind == kind and v.step == t]
    assert hits, (kind, found)
    if kind in ("vertex", "swap", "cycle", "follow"):
        assert any(set(v.robots) <= set(involved) and len(v.robots) >= 2 for v in hits)
    else:
        assert all(v.robots == involved for v in hits)
    assert all(v.step == t for v in found)  # nothing reported at the steps left valid
