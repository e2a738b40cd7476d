"""The livelock detector (a joint state repeated with no event in between) and the escape rule."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import executor, kernels, tasks
from qlmujoco.fleet.codes import DOWN, LEFT, N_ACTIONS, RIGHT, UP, WAIT
from qlmujoco.fleet.layout import parse_library
from qlmujoco.fleet.rules import Rewards, n_states
from qlmujoco.fleet.tasks import Books, Task

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def small():
    return parse_library(SMALL)


def node(lib, floor, row, col) -> int:
    return int(np.flatnonzero((lib.cells == (floor, row, col)).all(axis=1))[0])


def oscillating_table(lib, moves: dict[int, int]) -> np.ndarray:
    """Q whose greedy action depends on the node only: ``moves[node]``, waiting elsewhere."""
    per_node = len(lib.bays) * len(lib.delivery) * 3 * kernels.N_BITS
    q = np.zeros((n_states(lib), N_ACTIONS))
    q[:, WAIT] = 1.0
    for u, a in moves.items():
        q[u * per_node:(u + 1) * per_node, a] = 2.0
    return q


def three_robot_oscillation(lib):
    """Three robots, each swinging between two cells that are no bay and no delivery point: on
    floor 1 between (0, 1) and (0, 2) and between (1, 0) and (2, 0), on floor 0 between (1, 1)
    and (1, 2). By hand: the joint state of time 0 comes back at time 2, and every 2 steps after."""
    a0, a1 = node(lib, 1, 0, 1), node(lib, 1, 0, 2)
    b0, b1 = node(lib, 1, 1, 0), node(lib, 1, 2, 0)
    c0, c1 = node(lib, 0, 1, 1), node(lib, 0, 1, 2)
    moves = {a0: RIGHT, a1: LEFT, b0: DOWN, b1: UP, c0: RIGHT, c1: LEFT}
    goals = set(lib.bay_nodes.tolist()) | set(lib.delivery_nodes.tolist())
    assert not goals & set(moves)
    task = Task(Books([0, 0, 0], [0, 1, 0]), np.array([a0, b0, c0]))
    return oscillating_table(lib, moves), task


def test_the_python_detector_on_hand_made_trajectories():
    pos = np.array([[0, 5, 9], [1, 5, 8], [0, 5, 9], [1, 5, 8]])
    stages = np.zeros_like(pos)
    assert executor.find_livelock(pos, stages) == (0, 2)
    changed = stages.copy()
    changed[1, 2] = 1  # an event (a pick-up) at time 1: the state of time 0 is gone
    changed[2:, 2] = 1
    assert executor.find_livelock(pos, changed) == (1, 3)  # the cycle counted from the event on
    assert executor.find_livelock(pos[:2], stages[:2]) is None
    still = np.array([[3, 4], [3, 4]])  # everyone waits: a one-step cycle
    assert executor.find_livelock(still, np.zeros_like(still)) == (0, 1)


def test_the_fleet_detects_a_hand_made_three_robot_oscillation(small):
    q, task = three_robot_oscillation(small)
    run = executor.run_policy(small, q, task, max_steps=50)
    assert not run.success and run.failure.startswith("step cap")
    assert run.first_livelock == 2
    assert executor.find_livelock(run.positions, run.stages) == (0, 2)
    # the detector's memory starts afresh after each detection: period 2, found again every 2 steps
    assert run.livelocks == (50 - 2) // 2 + 1
    assert run.escapes == 0


def test_the_escape_rule_acts_only_after_a_detection_and_is_seeded(small):
    q, task = three_robot_oscillation(small)
    plain = executor.run_policy(small, q, task, max_steps=50)
    esc = executor.run_policy(small, q, task, max_steps=50, escape=1.0, escape_seed=3)
    np.testing.assert_array_equal(esc.positions[:3], plain.positions[:3])  # greedy up to the first detection
    assert not np.array_equal(esc.positions[3], plain.positions[3])  # the escape step left the cycle
    assert esc.escapes == esc.livelocks >= 1
    again = executor.run_policy(small, q, task, max_steps=50, escape=1.0, escape_seed=3)
    np.testing.assert_array_equal(esc.positions, again.positions)
    other = [executor.run_policy(small, q, task, max_steps=50, escape=1.0, escape_seed=s).positions for s in range(4, 9)]
    assert any(not np.array_equal(o, esc.positions) for o in other)
    assert not esc.failure.startswith("invalid")  # every escape move is a legal move (replayed and checked)
    with pytest.raises(ValueError, match="escape"):
        executor.run_policy(small, q, task, escape=1.5)


def _fleet_episode_trace(lib, q, task, max_steps=500):
    """The greedy run through `kernels.fleet_episode`, the executor's kernel before the detector."""
    nn, man, bn, dn, kind = executor._arrays(lib)
    n = task.n_robots
    pos = task.starts.copy()
    p, d, stage, active, qptr = kernels.queue_state(n)
    bb, bd = task.books.bay.copy(), task.books.delivery.copy()
    kernels.start_robots(pos, p, d, stage, active, qptr, bb, bd, bn, dn, kind)
    trace = np.zeros((max_steps + 1, n), dtype=np.int64)
    t, _, _ = kernels.fleet_episode(q, nn, man, bn, dn, kind, Rewards().as_array(), pos, p, d, stage, active, qptr,
                                    bb, bd, kernels.FINISH, max_steps, 0.0, 0.0, 0.0, kernels.LEARN_NONE, True,
                                    np.zeros(1, dtype=np.uint64), np.zeros(q.shape[0], bool), trace,
                                    np.zeros(n, dtype=np.int64), np.zeros(n))
    return trace[:t + 1]


def test_without_the_rule_the_executor_is_the_greedy_fleet_bit_for_bit_and_both_detectors_agree(small):
    lib = small
    rng = np.random.default_rng(11)
    found = 0
    for n in (2, 3, 4):
        # random tables with a wait bias: they oscillate or block often, and finish sometimes
        q = rng.normal(size=(n_states(lib), N_ACTIONS))
        q[:, WAIT] += 0.3
        for task in tasks.evaluation_tasks(lib, n, n_runs=20, seed=2):
            run = executor.run_policy(lib, q, task, max_steps=120)
            np.testing.assert_array_equal(run.positions, _fleet_episode_trace(lib, q, task, 120))
            end = -1 if run.failure.startswith("collision") else None  # the kernel stops at a collision unchecked
            ref = executor.find_livelock(run.positions[:end], run.stages[:end])
            assert (ref is None) == (run.livelocks == 0)
            if ref is not None:
                assert run.first_livelock == ref[1]
                found += 1
    assert found >= 3  # the comparison saw livelocks, not only runs without one
