"""qlmujoco.mapf.graph: the grid's numbering and move slots, BFS distances against hand counts,
rotation-model distances by hand, unreachable cells, the distance cache's LRU bound."""

import numpy as np
import pytest

from qlmujoco.mapf.graph import (UNREACHABLE, DistanceCache, Graph, PlanningTimeout, distances_to,
                                 graph_from_adjacency, grid_graph, rotation_distances_to)

U = UNREACHABLE


def _free(text: str) -> np.ndarray:
    return np.array([[ch == "." for ch in line.split()] for line in text.strip().splitlines()])


# goal (3, 2) sits in a pocket; the right-hand column is reached only over the top row, so
# (3, 4) is 12 moves away although its Manhattan distance is 2
WALLED = _free("""
. . . . .
. # # # .
. . . # .
# # . # .
""")
WALLED_TO_3_2 = np.array([
    [5, 6, 7, 8, 9],
    [4, U, U, U, 10],
    [3, 2, 1, U, 11],
    [U, U, 0, U, 12],
])


def test_grid_numbering_and_direction_slots_follow_the_league():
    g = grid_graph(WALLED)
    assert (g.height, g.width, g.n_nodes) == (4, 5, 20)
    assert g.node(2, 1) == 11 and g.cell(11) == (2, 1)
    # (2, 1): east (2, 2) = 12, south (3, 1) is a wall, west (2, 0) = 10, north (1, 1) is a wall
    assert g.neighbors[11].tolist() == [12, -1, 10, -1]
    # (0, 4): the east and north moves leave the grid
    assert g.neighbors[4].tolist() == [-1, 9, 3, -1]
    assert g.neighbors[6].tolist() == [-1, -1, -1, -1]  # a blocked cell has no moves
    assert g.free.tolist() == WALLED.ravel().tolist()


def test_bfs_distances_match_a_hand_count_with_walls():
    d = distances_to(grid_graph(WALLED), 3 * 5 + 2)
    assert d.dtype == np.int32
    assert d.reshape(4, 5).tolist() == WALLED_TO_3_2.tolist()


def test_cells_cut_off_from_the_goal_are_unreachable():
    free = _free("""
    . . # . .
    . . # . .
    """)
    d = distances_to(grid_graph(free), 0).reshape(2, 5)
    assert d.tolist() == [[0, 1, U, U, U], [1, 2, U, U, U]]
    assert 2 * UNREACHABLE < np.iinfo(np.int32).max  # two of them still add without overflow


def test_rotation_distances_by_hand():
    g = grid_graph(_free(". . ."))  # a 1 x 3 corridor, goal at its west end (0, 0)
    r = rotation_distances_to(g, 0)
    # at (0, 2): facing west 2 forwards; south or north: one turn then 2; east: two turns then 2
    assert r[2].tolist() == [4, 3, 2, 3]
    assert r[1].tolist() == [3, 2, 1, 2]
    assert r[0].tolist() == [0, 0, 0, 0]  # on the goal, facing any way
    # on the walled map, (3, 4) facing north: 3 forwards, turn, 4 forwards, turn, 2 forwards,
    # turn, 2 forwards, turn, 1 forward = 12 moves and 4 turns
    r = rotation_distances_to(grid_graph(WALLED), 17)
    assert r[19].tolist()[3] == 12 + 4
    assert r[19].tolist()[1] == 12 + 4 + 2  # facing south it turns round first
    assert (r[6] == U).all() and (r[15] == U).all()


def test_rotation_distances_never_beat_moves_alone():
    g = grid_graph(WALLED)
    d, r = distances_to(g, 0), rotation_distances_to(g, 0)
    reach = d < U
    assert (r.min(axis=1)[reach] >= d[reach]).all() and (r.min(axis=1)[~reach] == U).all()
    assert (r.max(axis=1)[reach] <= 3 * d[reach]).all()  # at most two turns before each move


def test_adjacency_graph_matches_the_library_bfs_and_refuses_rotation():
    from qlmujoco.fleet import load_library
    lib = load_library("library_2floor")
    g = graph_from_adjacency(lib.next_node[:, :4])
    assert (g.height, g.width) == (0, 0)
    for goal in (0, lib.n_nodes // 2, lib.n_nodes - 1):
        assert distances_to(g, goal).tolist() == lib.dist[:, goal].tolist()
    with pytest.raises(ValueError, match="grid"):
        rotation_distances_to(g, 0)
    with pytest.raises(ValueError, match="grid"):
        DistanceCache(g, "rotation")


def test_bad_graphs_and_goals_are_refused():
    with pytest.raises(ValueError, match="way back"):
        graph_from_adjacency([[1], []])
    with pytest.raises(ValueError, match="at most 4"):
        graph_from_adjacency([[1, 2, 3, 4, 5], [0], [0], [0], [0], [0]])
    g = grid_graph(WALLED)
    with pytest.raises(ValueError, match="grid_graph"):
        Graph(np.roll(g.neighbors, 1, axis=1), g.free, 4, 5)  # slots out of direction order
    with pytest.raises(ValueError, match="not a free node"):
        distances_to(g, 6)
    with pytest.raises(ValueError, match="not a free node"):
        distances_to(g, 20)
    assert issubclass(PlanningTimeout, RuntimeError)


def test_distance_cache_holds_the_tables_and_drops_the_least_recent():
    g = grid_graph(WALLED)
    cache = DistanceCache(g, max_bytes=3 * 4 * g.n_nodes)  # three tables
    assert cache.capacity == 3
    s = cache.slots([0, 17, 0])
    assert s[0] == s[2] != s[1]
    assert cache.table[s[1]].tolist() == distances_to(g, 17).tolist()
    cache.slots([4])
    cache.slots([0])          # 0 is now more recent than 17
    cache.slots([19])         # full: 17, the least recently used, goes
    assert 17 not in cache and 0 in cache and 4 in cache and 19 in cache and len(cache) == 3
    assert (cache.misses, cache.hits) == (4, 1)  # counted once per distinct goal of a call
    for goal in (0, 4, 19):
        assert cache.get(goal).tolist() == distances_to(g, goal).tolist()
    s = cache.slots([2, 3, 5, 9])  # one request wider than the bound is held whole
    for goal, row in zip((2, 3, 5, 9), s):
        assert cache.table[row].tolist() == distances_to(g, goal).tolist()
    with pytest.raises(ValueError, match="not a free node"):
        cache.slots([0, 6])


def test_rotation_cache_rows_are_rotation_tables():
    g = grid_graph(WALLED)
    cache = DistanceCache(g, "rotation")
    s = cache.slots([17, 0])
    assert cache.table.shape[1:] == (20, 4)
    assert cache.table[s[0]].tolist() == rotation_distances_to(g, 17).tolist()
    assert cache.table[s[1]].tolist() == rotation_distances_to(g, 0).tolist()
