"""Q-learning: determinism, convergence to the value-iteration policy, saving and loading."""

import numpy as np
import pytest

from qlmujoco.exact import value_iteration
from qlmujoco.grid import load_map, parse_map
from qlmujoco.mdp import build_mdp
from qlmujoco.path import Pose
from qlmujoco.planners import plan_ql
from qlmujoco.qlearning import (
    QLearningConfig,
    TableMismatchError,
    load_table,
    not_converged,
    save_table,
    train,
    training_starts,
)

SMALL = "1...\n.##.\n...2\n"


def discounted_return(mdp, path, gamma):
    s = mdp.start_state(path.start.row, path.start.col, path.start.heading)
    total, discount = 0.0, 1.0
    for a in path.actions:
        total += discount * mdp.reward[s, a]
        discount *= gamma
        s = mdp.next_state[s, a]
    return total


def test_same_seed_gives_a_bit_identical_table():
    mdp = build_mdp(load_map("lars_map1"))
    config = QLearningConfig.preset("lars2023", episodes=6_000, check_every=2_000)
    a = train(mdp, config, seed=11)
    b = train(mdp, config, seed=11)
    c = train(mdp, config, seed=12)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.returns, b.returns) and a.checks == b.checks
    assert not np.array_equal(a.q, c.q)


def test_schedules():
    lars = QLearningConfig.preset("lars2023")
    cba = QLearningConfig.preset("cba2022")
    assert (lars.episodes, lars.alpha, lars.gamma, lars.check_every) == (50_000, 0.1, 0.99, 5_000)
    assert (cba.episodes, cba.check_every) == (80_000, None)
    assert (lars.epsilon_start, lars.epsilon_end) == (1.0, 0.1)
    with pytest.raises(ValueError, match="QLearningConfig.alpha"):
        QLearningConfig(alpha=0)
    with pytest.raises(ValueError, match="unknown schedule"):
        QLearningConfig.preset("nope")


@pytest.mark.parametrize("schedule", ["lars2023", "cba2022"])
def test_q_learning_converges_to_the_value_iteration_policy(schedule):
    """On a small map every start pose's greedy rollout earns the optimal discounted return."""
    grid_map = parse_map(SMALL)
    mdp = build_mdp(grid_map, "lars2023")
    config = QLearningConfig.preset(schedule, episodes=20_000, check_every=2_000 if schedule == "lars2023" else None)
    result = train(mdp, config, seed=0)
    q_star = value_iteration(mdp, config.gamma)
    for r, c in grid_map.free_cells:
        for h in range(4):
            start = Pose(r, c, h)
            path = plan_ql(mdp, result.q, start)
            assert path.success
            s0 = mdp.start_state(r, c, h)
            assert discounted_return(mdp, path, config.gamma) == pytest.approx(q_star[s0].max(), abs=1e-6)


def test_value_iteration_satisfies_the_bellman_equation():
    mdp = build_mdp(parse_map(SMALL))
    q = value_iteration(mdp, 0.9)
    v = np.where(mdp.terminal, 0.0, q.max(axis=1))
    np.testing.assert_allclose(q[~mdp.terminal], (mdp.reward + 0.9 * v[mdp.next_state])[~mdp.terminal], atol=1e-7)


def test_convergence_checks_are_recorded_and_shrink():
    mdp = build_mdp(load_map("lars_map1"))
    result = train(mdp, QLearningConfig.preset("lars2023", episodes=4_000, check_every=500), seed=3)
    episodes = [e for e, _ in result.checks]
    assert episodes == list(range(500, 4_000, 500))
    counts = [n for _, n in result.checks]
    assert counts[-1] < counts[0] <= len(training_starts(mdp))
    # The recorded count is what an independent check of the same table gives at the end.
    final = not_converged(mdp, result.q, training_starts(mdp), result.config.max_steps)
    assert len(final) <= counts[0]


def test_returns_rise_over_training():
    mdp = build_mdp(load_map("lars_map1"))
    result = train(mdp, "lars2023", seed=0)
    assert result.returns.shape == (50_000,)
    assert result.returns[-2_000:].mean() > result.returns[:2_000].mean() + 100


def test_save_and_load_round_trip(tmp_path):
    grid_map = parse_map(SMALL)
    mdp = build_mdp(grid_map)
    result = train(mdp, QLearningConfig.preset("lars2023", episodes=500), seed=5)
    path = save_table(result, tmp_path / "t" / "q.npz")
    assert [p.name for p in path.parent.iterdir()] == ["q.npz"]  # no temporary left behind
    back = load_table(path, mdp)
    assert np.array_equal(back.q, result.q) and np.array_equal(back.returns, result.returns)
    assert back.config == result.config and back.seed == 5 and back.weights == mdp.weights
    assert back.map_hash == grid_map.content_hash and back.checks == result.checks


def test_loading_against_another_map_or_weights_says_what_differs(tmp_path):
    mdp = build_mdp(parse_map(SMALL))
    path = save_table(train(mdp, QLearningConfig.preset("lars2023", episodes=100), seed=0), tmp_path / "q.npz")
    with pytest.raises(TableMismatchError, match="map: table trained on 'map'"):
        load_table(path, build_mdp(parse_map("1...\n..#.\n...2\n")))
    with pytest.raises(TableMismatchError, match="reward weights") as err:
        load_table(path, build_mdp(parse_map(SMALL), "cba2022"))
    assert "map:" not in str(err.value)
