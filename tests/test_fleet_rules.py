"""State encoding, eq. 3.5's reward terms on hand-worked steps, the decision order, the queue rule."""

import numpy as np
import pytest

from qlmujoco.fleet import kernels, rules, tasks
from qlmujoco.fleet.executor import _arrays, run_from_positions
from qlmujoco.fleet.layout import DOWN, LEFT, RIGHT, UP, WAIT, load_library
from qlmujoco.fleet.tasks import CARRY, DONE, RETURN, TO_BAY, Books

W = rules.Rewards()


@pytest.fixture(scope="module")
def lib():
    return load_library("library_2floor")


def test_state_count_matches_table_7(lib):
    assert rules.single_stage_states(lib) == 7_950  # 106 cells x 5 bays x 15 delivery points
    assert rules.n_states(lib) == 381_600  # x 3 stages x 16 neighbour patterns
    # Bits towards a shelf or the border never occur: fewer states are reachable.
    moves = [sum(lib.available[k, :4]) for k in range(lib.n_nodes)]
    assert rules.reachable_state_count(lib) == sum(2**m for m in moves) * 5 * 15 * 3 < 381_600


def test_encode_decode(lib):
    rng = np.random.default_rng(1)
    for _ in range(200):
        comp = (int(rng.integers(106)), int(rng.integers(5)), int(rng.integers(15)), int(rng.integers(3)), int(rng.integers(16)))
        s = rules.encode(lib, *comp)
        assert rules.decode(lib, s) == comp
        assert s == kernels.encode(*comp, 5, 15)
    with pytest.raises(ValueError):
        rules.encode(lib, 106, 0, 0, 0)


def step(lib, cells, actions, p, d, stage, books=((), ()), handover="ours"):
    """One fleet step from hand-placed robots; returns (rewards, events, collided, new cells, stage, p, d)."""
    n = len(cells)
    pos = np.array([lib.node(c) for c in cells], dtype=np.int64)
    p, d, stage = (np.array(x, dtype=np.int64) for x in (p, d, stage))
    active = np.ones(n, dtype=np.bool_)
    rewards, events = np.zeros(n), np.zeros(n, dtype=np.int64)
    bb, bd = (np.array(x, dtype=np.int64) for x in books)
    collided = kernels.fleet_step(*_arrays(lib, handover), W.as_array(), pos, p, d, stage, active,
                                  np.array(actions, dtype=np.int64), np.zeros(1, dtype=np.int64), bb, bd,
                                  rewards, events)
    return rewards, events, collided, [lib.cell(k) for k in pos], stage, p, d


CENTRAL, D_CELL = 2, 3  # bay (0,0,4); delivery point 'd' at (0,3,3)


def test_reward_terms_hand_worked(lib):
    k = 2 * W.n_cells  # eq. 3.4's 2 N_cells
    # Pick-up: (0,1,4) up onto the central bay: -1, D_M 0, +50.
    r, e, *_ = step(lib, [(0, 1, 4)], [UP], [CENTRAL], [D_CELL], [TO_BAY])
    assert r[0] == pytest.approx(-1 + 50) and e[0] == kernels.PICKUP
    # Carrying to (0,3,3): left from the bay to (0,0,3) leaves D_M = 3.
    r, *_ = step(lib, [(0, 0, 4)], [LEFT], [CENTRAL], [D_CELL], [CARRY])
    assert r[0] == pytest.approx(-1 - 3 / k)
    # Waiting there: -1 - 3/k - 6.
    r, e, c, cells, *_ = step(lib, [(0, 0, 3)], [WAIT], [CENTRAL], [D_CELL], [CARRY])
    assert r[0] == pytest.approx(-7 - 3 / k) and cells == [(0, 0, 3)] and e[0] == kernels.NO_EVENT
    # Delivery: (0,2,3) down onto 'd': -1 + 100; the next book of the queue is taken at once.
    r, e, _, _, stage, p, d = step(lib, [(0, 2, 3)], [DOWN], [CENTRAL], [D_CELL], [CARRY], books=([4], [14]))
    assert r[0] == pytest.approx(99) and e[0] == kernels.DELIVERY
    assert (stage[0], p[0], d[0]) == (TO_BAY, 4, 14)
    # ... and with the queue empty the robot returns.
    _, _, _, _, stage, *_ = step(lib, [(0, 2, 3)], [DOWN], [CENTRAL], [D_CELL], [CARRY])
    assert stage[0] == RETURN
    # Return: D_M to the nearest bay; reaching any bay gives +150.
    r, *_ = step(lib, [(0, 1, 0)], [RIGHT], [0], [0], [RETURN])
    assert r[0] == pytest.approx(-1 - 2 / k)  # (0,1,1) -> bay (0,0,2): 1 + 1
    r, e, *_ = step(lib, [(0, 1, 6)], [UP], [0], [0], [RETURN])
    assert r[0] == pytest.approx(149) and e[0] == kernels.FINISH
    # Across floors through the nearest channel: carrying to 'o' (1,1,1) and stepping onto (0,8,2):
    # 0 to the channel, 1 ride, 7 + 1 on floor 1.
    r, *_ = step(lib, [(0, 8, 3)], [LEFT], [CENTRAL], [14], [CARRY])
    assert r[0] == pytest.approx(-1 - 9 / k)
    # Collision: moving onto a robot: stays, -150 on top.
    r, _, c, cells, *_ = step(lib, [(0, 0, 3), (0, 1, 3)], [DOWN, WAIT], [CENTRAL] * 2, [D_CELL] * 2, [CARRY] * 2)
    assert c.tolist() == [True, False] and cells[0] == (0, 0, 3)
    assert r[0] == pytest.approx(-1 - 3 / k - 150)


def test_lower_index_decides_first(lib):
    # Both want (0,1,4): robot 0 takes it; robot 1, deciding after, would collide.
    _, _, c, cells, *_ = step(lib, [(0, 1, 3), (0, 1, 5)], [RIGHT, LEFT], [0, 0], [0, 0], [TO_BAY] * 2)
    assert cells == [(0, 1, 4), (0, 1, 5)] and c.tolist() == [False, True]
    # Face to face: neither can move through the other (no swap).
    _, _, c, cells, *_ = step(lib, [(0, 1, 3), (0, 1, 4)], [RIGHT, LEFT], [0, 0], [0, 0], [TO_BAY] * 2)
    assert cells == [(0, 1, 3), (0, 1, 4)] and c.tolist() == [True, True]
    # Following: robot 0 leaves (0,1,4), robot 1 moves into it in the same step.
    _, _, c, cells, *_ = step(lib, [(0, 1, 4), (0, 1, 3)], [RIGHT, RIGHT], [0, 0], [0, 0], [TO_BAY] * 2)
    assert cells == [(0, 1, 5), (0, 1, 4)] and not c.any()
    # The other order: robot 0 is behind and bumps into robot 1 that has not moved yet.
    _, _, c, cells, *_ = step(lib, [(0, 1, 3), (0, 1, 4)], [RIGHT, RIGHT], [0, 0], [0, 0], [TO_BAY] * 2)
    assert cells == [(0, 1, 3), (0, 1, 5)] and c.tolist() == [True, False]


def test_neighbour_bits_through_a_channel(lib):
    a, b, c = lib.node((0, 8, 2)), lib.node((1, 8, 2)), lib.node((0, 7, 2))
    occ = np.full(lib.n_nodes, -1)
    occ[[a, b, c]] = [0, 1, 2]
    assert kernels.neighbour_bits(lib.next_node, occ, a, 0) == (1 << DOWN) | (1 << UP)
    assert kernels.neighbour_bits(lib.next_node, occ, b, 1) == 1 << DOWN


def test_queue_rule_on_a_hand_made_trajectory(lib):
    n = lib.node
    # Robot 0 starts on its book's bay (picks up at time 0), carries to 'd', returns.
    # Robot 1 gets book 1 at (0,0,6) -> 'b' (0,2,7). Robot 2 gets no book: starts returning.
    books = Books(bay=[2, 4], delivery=[3, 1])
    r0 = [(0, 0, 4), (0, 0, 3), (0, 1, 3), (0, 2, 3), (0, 3, 3), (0, 2, 3), (0, 1, 3), (0, 0, 3), (0, 0, 3)]
    r1 = [(0, 1, 6), (0, 0, 6), (0, 1, 6), (0, 1, 7), (0, 2, 7), (0, 1, 7), (0, 0, 7), (0, 0, 6), (0, 0, 6)]
    r2 = [(0, 1, 2), (0, 0, 2)] + [(0, 0, 2)] * 7
    positions = np.array([[n(a), n(b), n(c)] for a, b, c in zip(r0, r1, r2)])
    run = run_from_positions(lib, books, positions)
    assert run.success, run.failure
    assert run.books_delivered == 2
    assert run.steps_per_robot.tolist() == [7, 7, 1]  # done at t = 7, 7 and 1
    assert run.total_steps == 15 and run.makespan == 8
    assert run.stages[0].tolist() == [CARRY, TO_BAY, RETURN]
    assert run.stages[4, 0] == RETURN and run.stages[7].tolist() == [DONE, DONE, DONE]
    assert run.goals[0].tolist() == [n((0, 3, 3)), n((0, 0, 6)), -1]


@pytest.mark.parametrize(
    "walker, returner_at_3, problem",
    [
        ([(0, 1, 5), (0, 1, 7), (0, 1, 7), (0, 1, 7)], (0, 0, 2), "jumped"),  # (0,1,5) -> (0,1,7)
        ([(0, 0, 3), (0, 0, 2), (0, 0, 2), (0, 0, 2)], (0, 0, 2), "two robots on one node"),  # both on the bay at t=1
        ([(0, 0, 2), (0, 1, 2), (0, 1, 2), (0, 1, 2)], (0, 0, 2), "swapped"),  # returner up, walker down
        ([(0, 1, 5), (0, 1, 6), (0, 1, 6), (0, 1, 6)], (0, 0, 3), "after it was done"),  # the returner moves at t=3
    ],
)
def test_replay_rejects_invalid_motion(lib, walker, returner_at_3, problem):
    n = lib.node
    # Robot 0 (the walker) takes the only book; robot 1 has none: it returns to bay (0,0,2) at t=1.
    returner = [(0, 1, 2), (0, 0, 2), (0, 0, 2), returner_at_3]
    positions = np.array([[n(a), n(b)] for a, b in zip(walker, returner)])
    run = run_from_positions(lib, Books(bay=[4], delivery=[0]), positions)
    assert not run.success and problem in run.failure, run.failure


def test_replay_holds_the_executors_decision_order(lib):
    # Robot 1 leaves (0,1,4) to the right and robot 0 moves in behind it in the same step: robot 0
    # decided first and saw the node taken, so the executor can never do this; robot 1 following
    # robot 0 is fine. Both robots have no book and return to bays (0,0,5) and (0,0,4).
    n = lib.node
    ahead_is_higher = np.array([[n((0, 1, 3)), n((0, 1, 4))], [n((0, 1, 4)), n((0, 1, 5))],
                                [n((0, 0, 4)), n((0, 0, 5))]])
    run = run_from_positions(lib, Books(bay=[], delivery=[]), ahead_is_higher)
    assert not run.success and "higher-indexed robot left" in run.failure
    assert run_from_positions(lib, Books(bay=[], delivery=[]), ahead_is_higher, follow="any").success
    ahead_is_lower = ahead_is_higher[:, ::-1]
    assert run_from_positions(lib, Books(bay=[], delivery=[]), ahead_is_lower).success


def floor1_stream(lib):
    """One robot, two books: bay 0 -> 'i' (floor 1), then bay 4 -> 'a' (floor 0); its shortest
    path, start on bay 0: the whole stream's nodes, and the time it is back on floor 0."""
    i, a = next(k for k, c in enumerate(lib.delivery) if c == (1, 5, 2)), 0
    books = Books(bay=[0, 4], delivery=[i, a])
    legs = [(lib.bay_nodes[0], lib.delivery_nodes[i]), (lib.delivery_nodes[i], lib.bay_nodes[4]),
            (lib.bay_nodes[4], lib.delivery_nodes[a])]
    path = [int(lib.bay_nodes[0])]
    for u, v in legs:
        while path[-1] != v:  # one step down the BFS distance
            path.append(next(m for m in lib.neighbours(path[-1]) if lib.dist[m, v] == lib.dist[path[-1], v] - 1))
    ret = lib.bay_nodes[np.argmin(lib.dist[lib.delivery_nodes[a], lib.bay_nodes])]
    while path[-1] != ret:
        path.append(next(m for m in lib.neighbours(path[-1]) if lib.dist[m, ret] == lib.dist[path[-1], ret] - 1))
    delivered = path.index(int(lib.delivery_nodes[i]))
    back = next(t for t in range(delivered, len(path)) if lib.cell(path[t])[0] == 0)
    return books, np.array(path)[:, None], delivered, back


def test_handover_after_a_floor_1_delivery(lib):
    books, positions, delivered, back = floor1_stream(lib)
    ours = run_from_positions(lib, books, positions)
    authors = run_from_positions(lib, books, positions, handover="authors")
    assert ours.success and authors.success and ours.total_steps == authors.total_steps == len(positions) - 1
    # Ours: the next book at the delivery point. The authors': returning until the first floor-0 cell.
    assert ours.stages[delivered, 0] == TO_BAY and ours.goals[delivered, 0] == lib.bay_nodes[4]
    assert (authors.stages[delivered:back, 0] == RETURN).all() and authors.goals[delivered, 0] == -1
    assert authors.stages[back, 0] == TO_BAY and authors.goals[back, 0] == lib.bay_nodes[4]
    assert back - delivered == lib.dist[lib.delivery_nodes[books.delivery[0]], lib.channel_nodes[:, 0]].min()
    np.testing.assert_array_equal(ours.stages[:delivered], authors.stages[:delivered])
    np.testing.assert_array_equal(ours.stages[back:], authors.stages[back:])  # the same from floor 0 on
    # On floor 0 the two rules agree: delivering 'a' (0,2,0) with a book left hands it out at once.
    for rule in ("ours", "authors"):
        _, e, _, _, stage, p, _ = step(lib, [(0, 1, 0)], [DOWN], [CENTRAL], [0], [CARRY], books=([3], [5]),
                                       handover=rule)
        assert e[0] == kernels.DELIVERY and (stage[0], p[0]) == (TO_BAY, 3)


def test_a_returning_robot_takes_a_book_before_it_can_finish(lib):
    kind = tasks.node_kinds(lib, "authors")
    pos = np.array([lib.bay_nodes[2]])
    p, d, stage, active, qptr = kernels.queue_state(1)
    stage[0] = RETURN
    event = kernels.apply_event(0, pos, stage, p, d, active, qptr, np.array([4]), np.array([7]), lib.bay_nodes,
                                lib.delivery_nodes, kind)
    assert event == kernels.HANDOVER and (stage[0], p[0], d[0]) == (TO_BAY, 4, 7) and active[0]
    event = kernels.apply_event(0, pos, stage, p, d, active, qptr, np.array([4]), np.array([7]), lib.bay_nodes,
                                lib.delivery_nodes, kind)
    assert event == kernels.NO_EVENT  # on bay 2 with a book for bay 4
    assert (tasks.node_kinds(lib, "ours") & tasks.HANDOVER_NODE).all()
    on_floor_0 = (tasks.node_kinds(lib, "authors") & tasks.HANDOVER_NODE) > 0
    np.testing.assert_array_equal(on_floor_0, lib.cells[:, 0] == 0)


def test_stacked_manhattan_is_the_authors_grid(lib):
    # The authors' grid: floor 0 rows 0-8, floor 1 below it upside down (their 83 and 87 are
    # floor 1's channels at row 9): D_M = |dx| + |dy| on it, no detour to the channel.
    stacked = rules.stacked_manhattan(lib)
    a, b = lib.node((0, 0, 4)), lib.node((1, 1, 1))  # the central bay and 'o'
    assert stacked[a, b] == abs(0 - (17 - 1)) + abs(4 - 1) == 19
    assert lib.manhattan[a, b] == (8 + 2) + 1 + (7 + 1)  # ours: to channel (8,2), ride, on to (1,1)
    same = lib.cells[:, 0][:, None] == lib.cells[:, 0][None, :]
    np.testing.assert_array_equal(stacked[same], lib.manhattan[same])  # one floor: the same
    assert (stacked <= lib.manhattan + 1e-12).all()
