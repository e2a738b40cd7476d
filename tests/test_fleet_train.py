"""Transfer (section 3.3.4.1), curriculum levels and budgets (Tables 4-6), learning on a small layout."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import kernels, train
from qlmujoco.fleet.executor import run_policy
from qlmujoco.fleet.layout import RIGHT, load_library, parse_library
from qlmujoco.fleet.tasks import Books, Task

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def lib():
    return load_library("library_2floor")


def test_transfer_worked_example():
    # Section 3.3.4.1: Q(s1, A) = [10, 15, 20, 35, -5]; s2 has a robot on the right (action 3):
    # Q(s2, A) = [8, 12, 16, -100, -4].
    q = np.zeros((kernels.N_BITS, 5))
    q[0] = [10, 15, 20, 35, -5]
    train.transfer_to_neighbours(q)
    np.testing.assert_allclose(q[1 << RIGHT], [8, 12, 16, -100, -4])
    np.testing.assert_allclose(q[0], [10, 15, 20, 35, -5])  # the source is kept
    np.testing.assert_allclose(q[15], [-100, -100, -100, -100, -4])  # robots all round: only waiting is left


def test_transfer_copies_eighty_percent():
    q = np.arange(20, dtype=float).reshape(4, 5)
    assert train.transfer(q, np.array([0, 1]), np.array([2, 3])) == 2
    np.testing.assert_allclose(q[2:], 0.8 * np.arange(10).reshape(2, 5))


def test_levels_partition_by_distance(lib):
    goal = lib.delivery_nodes[14]
    levels = train.distance_levels(lib, goal)
    assert len(levels) == 6
    cat = np.concatenate(levels)
    assert sorted(cat.tolist()) == sorted(set(range(lib.n_nodes)) - {int(goal)})  # each cell once, goal excluded
    far = [lib.dist[goal, lv].max() for lv in levels]
    near = [lib.dist[goal, lv].min() for lv in levels]
    assert all(far[i] <= near[i + 1] for i in range(5))  # nearest level first
    assert max(len(lv) for lv in levels) - min(len(lv) for lv in levels) <= 1


TABLES_4_5 = train.TrainConfig(fleet_scale=1, certify=False)
"""The dissertation's budgets alone (no certificate, Table 5's stage 4)."""


@pytest.fixture(scope="module")
def trained(lib):
    return train.train_curriculum(lib, TABLES_4_5, seed=3)


def test_curriculum_budgets(trained):
    eps = {s: sum(r.episodes for r in trained.levels if r.stage == s) for s in (1, 2, 3, 4)}
    assert eps == {1: 7_500, 2: 3_750, 3: 2_700, 4: 10_000}  # stages 1-3: Table 6's 13,950; stage 4: Table 5
    assert trained.repairs == () and trained.certificate == {}
    assert len(trained.levels) == 45  # section 3.4.1's 45 curriculum levels
    rec = [r.episodes for r in trained.levels if r.phase == "recognition"][:6]
    aug = [r.episodes for r in trained.levels if r.phase == "augmentation"][:6]
    assert rec == [50, 100, 150, 200, 250, 300] and aug == [200, 300, 400, 500, 600, 700]  # Table 4
    assert all(r.states_visited > 0 and len(r.returns) == r.episodes for r in trained.levels)
    assert trained.q.shape == (381_600, 5) and np.isfinite(trained.q).all()


def test_default_stage_4_runs_ten_times_table_5():
    small = parse_library(SMALL)
    config = train.TrainConfig(episode_scale=0.01, certify=False)
    assert config.fleet_scale == train.FLEET_SCALE == 10
    res = train.train_curriculum(small, config, seed=0)
    got = [r.episodes for r in res.levels if r.stage == 4]
    assert got == [round(e * 10 * 0.01) for _, _, e in train.FLEET_LEVELS] == [500, 300, 200]


def test_transfer_to_neighbours_keeps_the_states_it_is_told_to():
    q = np.zeros((2 * kernels.N_BITS, 5))
    q[0] = q[kernels.N_BITS] = [10, 15, 20, 35, -5]
    keep = np.zeros(q.shape[0], dtype=bool)
    keep[kernels.N_BITS + 3] = True  # the second state's pattern 3 was learned
    q[kernels.N_BITS + 3] = 7.0
    assert train.transfer_to_neighbours(q, keep=keep) == 2 * 15 - 1
    np.testing.assert_allclose(q[kernels.N_BITS + 3], 7.0)
    np.testing.assert_allclose(q[3], [-100, -100, 16, 28, -4])  # robots up and down: 80 %, -100 onto them
    np.testing.assert_allclose(q[kernels.N_BITS + 4], [8, 12, -100, 28, -4])  # not kept: copied


def test_training_is_bit_reproducible(lib, trained):
    again = train.train_curriculum(lib, TABLES_4_5, seed=3)
    assert np.array_equal(again.q, trained.q)
    other = train.train_curriculum(lib, TABLES_4_5, seed=4, stages=(1,))
    assert not np.array_equal(other.q[: trained.q.shape[0] // 2], trained.q[: trained.q.shape[0] // 2])


def test_plain_budget(lib):
    res = train.train_plain(lib, 500, seed=0)
    assert res.episodes == 500 and res.method == "ql_plain_500" and res.q.any()


def test_reduced_curriculum_learns_to_deliver_on_a_small_layout():
    small = parse_library(SMALL)
    res = train.train_curriculum(small, train.TrainConfig(episode_scale=0.5), seed=0, stages=(1, 2, 3))
    # Every start, one book from the bay to each delivery point: the greedy route is the
    # shortest one (BFS legs: start -> bay -> point -> nearest bay).
    bay = small.bay_nodes[0]
    for d, dp in enumerate(small.delivery_nodes):
        for start in range(small.n_nodes):
            run = run_policy(small, res.q, Task(Books(bay=[0], delivery=[d]), [start]))
            assert run.success, (start, d, run.failure)
            shortest = small.dist[start, bay] + small.dist[bay, dp] + small.dist[dp, small.bay_nodes].min()
            assert run.total_steps == shortest
    untrained = np.zeros_like(res.q)
    assert not run_policy(small, untrained, Task(Books(bay=[0], delivery=[1]), [small.node((1, 0, 0))])).success
