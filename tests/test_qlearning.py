"""Q-learning: determinism, convergence to the value-iteration policy, saving and loading."""

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from qlmujoco.exact import value_iteration
from qlmujoco.grid import load_map, parse_map
from qlmujoco.mdp import build_mdp
from qlmujoco.metrics import path_metrics
from qlmujoco.path import Pose
from qlmujoco.planners import plan_ql
from qlmujoco.qlearning import (
    QLearningConfig,
    TableMismatchError,
    _run_episodes,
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


def test_each_recorded_check_is_what_an_independent_check_of_that_table_gives():
    """With a constant epsilon the first e episodes do not depend on the budget, so a run of e
    episodes reproduces the table at the check after episode e; re-checking it must give the
    recorded count exactly."""
    mdp = build_mdp(load_map("lars_map1"))
    config = QLearningConfig(episodes=3_000, check_every=500, epsilon_start=0.5, epsilon_end=0.5)
    result = train(mdp, config, seed=3)
    assert [e for e, _ in result.checks] == [500, 1_000, 1_500, 2_000, 2_500]
    for episode, count in result.checks:
        prefix = train(mdp, replace(config, episodes=episode), seed=3)
        assert np.array_equal(prefix.returns, result.returns[:episode])
        assert len(not_converged(mdp, prefix.q, training_starts(mdp), config.max_steps)) == count


def test_episodes_after_a_check_start_from_the_states_it_found_not_converged():
    """Algorithm 2, line 3-4: after a check, every episode starts from a state the check found
    not converged (the forced starts), until the next check."""
    mdp = build_mdp(parse_map(".1..#\n.#.3.\n..#..\n2....\n"))
    config = QLearningConfig(episodes=600, check_every=200, epsilon_start=0.5, epsilon_end=0.5)
    result = train(mdp, config, seed=8)
    first = train(mdp, replace(config, episodes=200), seed=8)  # the table at the first check
    forced = set(not_converged(mdp, first.q, training_starts(mdp), config.max_steps).tolist())
    assert 0 < len(forced) < len(training_starts(mdp)) / 2 and result.checks[0] == (200, len(forced))
    after = result.starts[200:400]
    assert set(after.tolist()) <= forced
    assert len(set(after.tolist())) > min(len(forced), 200) / 4  # drawn across the set, not one state
    # Before the first check the starts are drawn from every valid state, not only those.
    assert not set(result.starts[:200].tolist()) <= forced


def test_every_exploring_start_is_a_valid_non_terminal_state():
    grid_map = parse_map(".1..#\n.#.3.\n..#..\n2....\n")
    mdp = build_mdp(grid_map)
    # Counted by hand from the rules: a free cell, any heading, any visited set that contains the
    # bit of the target under the cell, and not every bit.
    expected = set()
    for r, c in grid_map.free_cells:
        k = grid_map.target_index((r, c))
        for h in range(4):
            for m in range(2**3 - 1):
                if k is None or m >> k & 1:
                    expected.add(mdp.encode(r, c, h, m))
    assert set(training_starts(mdp).tolist()) == expected
    for config in (QLearningConfig(episodes=2_000, check_every=200), QLearningConfig(episodes=2_000, check_every=None)):
        starts = train(mdp, config, seed=4).starts
        assert set(starts.tolist()) <= expected
        assert len(set(starts.tolist())) > len(expected) / 2  # uniform over the set: most are drawn


@pytest.mark.parametrize("alpha", [0.1, 0.5, 1.0])
def test_one_update_moves_q_by_alpha_times_the_error(alpha):
    """One episode of one step from an all-zero table: the one updated entry is
    0 + alpha * (r + gamma * max Q(s') - 0) = alpha * r (eq. 2.5), r from the tables."""
    mdp = build_mdp(parse_map(SMALL))
    result = train(mdp, QLearningConfig(episodes=1, check_every=None, max_steps=1, alpha=alpha), seed=9)
    (s,), (a,) = np.nonzero(result.q)
    assert s == result.starts[0]
    assert result.q[s, a] == pytest.approx(alpha * mdp.reward[s, a])
    assert result.returns[0] == pytest.approx(mdp.reward[s, a])


def test_one_update_by_hand_with_alpha_and_gamma():
    """Eq. 2.5 on a hand-filled table, through the training kernel itself: map `..1`, start
    (0, 0) facing +y, epsilon 0. Forward (greedy: Q(s) = [0, -1, -1]) reaches (0, 1) with reward
    -1, where max Q = 5: Q(s, F) <- 0 + 0.3 * (-1 + 0.9 * 5 - 0) = 1.05."""
    mdp = build_mdp(parse_map("..1"))
    s, s1 = mdp.start_state(0, 0, 1), mdp.start_state(0, 1, 1)
    q = np.zeros((mdp.n_states, 3))
    q[s] = [0.0, -1.0, -1.0]
    q[s1] = [5.0, 2.0, 1.0]
    returns, starts, lengths = np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int32)
    _run_episodes(
        mdp.next_state, mdp.reward, mdp.terminal, q, 0, 1, 1, 0.3, 0.9, 0.0, 0.0, 1,
        np.array([s]), np.array([s]), np.array([1], dtype=np.uint64), returns, starts, lengths,
    )
    assert q[s, 0] == pytest.approx(0.3 * (-1 + 0.9 * 5))
    assert q[s1].tolist() == [5.0, 2.0, 1.0] and q[s, 1:].tolist() == [-1.0, -1.0]
    assert returns[0] == -1.0 and starts[0] == s and lengths[0] == 1


MASK64 = (1 << 64) - 1


def splitmix64(state):
    """(new state, uniform float in [0, 1)): the generator the package documents, in Python ints."""
    state = (state + 0x9E3779B97F4A7C15) & MASK64
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    z ^= z >> 31
    return state, (z >> 11) * (1.0 / 9007199254740992.0)


def greedy_fails(mdp, q, s, max_steps):
    """True if the greedy rollout from s collides, repeats a state or runs out of steps."""
    seen = {s}
    for _ in range(max_steps):
        if mdp.terminal[s]:
            return False
        a = int(np.argmax(q[s]))  # the first of equal values, as the package breaks ties
        if mdp.collision[s, a]:
            return True
        s = int(mdp.next_state[s, a])
        if s in seen:
            return True
        seen.add(s)
    return not mdp.terminal[s]


def reference_train(mdp, config, seed):
    """Algorithm 2 (and 1 when check_every is None) written out in plain Python: exploring starts
    from the valid non-terminal states, epsilon-greedy with eq. 2.7's linear epsilon, eq. 2.5's
    update, and after every check_every episodes the not-converged states as the only starts."""
    q = np.zeros((mdp.n_states, 3))
    every = [int(x) for x in np.flatnonzero(mdp.valid & ~mdp.terminal)]
    forced, checks, returns, starts, rng = [], [], [], [], seed
    for episode in range(config.episodes):
        if config.check_every and episode > 0 and episode % config.check_every == 0:
            forced = [x for x in every if greedy_fails(mdp, q, x, config.max_steps)]
            checks.append((episode, len(forced)))
        decay = config.epsilon_decay_episodes or config.episodes
        eps = config.epsilon_start - (config.epsilon_start - config.epsilon_end) * min(episode / decay, 1.0)
        pool = forced or every
        rng, u = splitmix64(rng)
        s = pool[int(u * len(pool))]
        starts.append(s)
        total = 0.0
        for _ in range(config.max_steps):
            rng, u = splitmix64(rng)
            if u < eps:
                rng, u = splitmix64(rng)
                a = int(u * 3)
            else:
                a = int(np.argmax(q[s]))
            s2, r = int(mdp.next_state[s, a]), float(mdp.reward[s, a])
            future = 0.0 if mdp.terminal[s2] else float(q[s2].max())
            q[s, a] += config.alpha * (r + config.gamma * future - q[s, a])
            total += r
            s = s2
            if mdp.terminal[s]:
                break
        returns.append(total)
    return q, np.array(returns), np.array(starts), tuple(checks)


@pytest.mark.parametrize(
    "config",
    [
        QLearningConfig(episodes=300, check_every=100, max_steps=40),
        QLearningConfig(episodes=200, check_every=None, max_steps=30, alpha=0.5, gamma=0.9, epsilon_end=0.3),
        QLearningConfig(episodes=300, check_every=100, max_steps=40, epsilon_decay_episodes=120, epsilon_end=0.05),
    ],
)
def test_training_equals_a_plain_python_transcription_of_the_algorithm(config):
    mdp = build_mdp(parse_map(".1..#\n.#.3.\n..#..\n2....\n"))
    q, returns, starts, checks = reference_train(mdp, config, seed=17)
    result = train(mdp, config, seed=17)
    assert result.checks == checks
    assert np.array_equal(result.starts, starts)
    assert np.array_equal(result.returns, returns)
    assert np.array_equal(result.q, q)


# Pinned: a seeded lars2023-style run on lars_map1 (6,000 episodes, a check every 2,000, seed 2025).
# The table's SHA-256 (float64, little-endian, C order), the checks and three greedy paths were
# taken from this package on 2026-12-14 and match the code the repository started from. They change
# legitimately only when the training itself is meant to change: the random stream (splitmix64
# and the order in which it is drawn), the epsilon schedule, the update, the start-state sets,
# the MDP's state encoding or rewards. Any such change must say so in its commit; to re-pin, run
#   python -c "import hashlib; from qlmujoco.grid import load_map; from qlmujoco.mdp import build_mdp; \
#   from qlmujoco.qlearning import QLearningConfig, train; \
#   r = train(build_mdp(load_map('lars_map1')), QLearningConfig.preset('lars2023', episodes=6000, \
#   check_every=2000), seed=2025); print(hashlib.sha256(r.q.tobytes()).hexdigest(), r.checks)"
# and update the path metrics below from plan_ql on that table.
PINNED_SHA256 = "1f60954aea2f02ce9030b2cf08e2f2955376b4d03e98a3bd0dd273b03efeed1d"
PINNED_CHECKS = ((2000, 1251), (4000, 170))
PINNED_PATHS = {(0, 0, 0): (40, 6, 46), (15, 9, 2): (64, 10, 74), (7, 4, 1): (34, 7, 41)}  # moves, turns, actions


def test_a_seeded_training_run_gives_the_pinned_table_and_paths():
    mdp = build_mdp(load_map("lars_map1"))
    result = train(mdp, QLearningConfig.preset("lars2023", episodes=6_000, check_every=2_000), seed=2025)
    assert result.checks == PINNED_CHECKS
    assert hashlib.sha256(result.q.tobytes()).hexdigest() == PINNED_SHA256
    for (r, c, h), (moves, turns, actions) in PINNED_PATHS.items():
        path = plan_ql(mdp, result.q, Pose(r, c, h))
        m = path_metrics(path, 0.5, mdp.weights)
        assert path.success and (m.forward_moves, m.turns, len(path.actions)) == (moves, turns, actions)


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


@pytest.mark.parametrize(
    "field, value",
    [("episodes", 1.5), ("episodes", 0), ("check_every", 2.0), ("max_steps", True), ("alpha", float("nan")),
     ("gamma", 1.5), ("epsilon_start", -0.1)],
)
def test_bad_hyper_parameters_are_errors_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"QLearningConfig.{field}"):
        QLearningConfig(**{field: value})


def test_bad_reward_weights_and_seeds_are_errors():
    from qlmujoco.mdp import RewardWeights

    with pytest.raises(ValueError, match="RewardWeights.turn must be a finite number"):
        RewardWeights(turn=float("nan"))
    with pytest.raises(ValueError, match="seed must be an integer"):
        train(build_mdp(parse_map(SMALL)), QLearningConfig(episodes=10), seed=-1)
    with pytest.raises(ValueError, match="max_steps must be an integer"):
        mdp = build_mdp(parse_map(SMALL))
        plan_ql(mdp, np.zeros((mdp.n_states, 3)), Pose(0, 0, 0), max_steps=2.5)


@pytest.mark.parametrize("seed", range(4))
def test_greedy_outcomes_classify_every_state_as_a_rollout_from_it_would(seed):
    """The memoised pass against one plain rollout per state (greedy_fails), on random tables
    that collide, cycle and finish in every mix. A walk that mislabels a state on a cycle's tail,
    or counts steps off by one at the cap, fails here."""
    from qlmujoco.qlearning import greedy_outcomes

    mdp = build_mdp(parse_map(".1..#\n.#.3.\n..#..\n2....\n"))
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(mdp.n_states, 3))
    steps, cost = greedy_outcomes(mdp, q, with_cost=True)
    for max_steps in (1, 3, 8, 40):
        fails = np.array([greedy_fails(mdp, q, s, max_steps) for s in range(mdp.n_states)])
        assert np.array_equal(fails, (steps < 0) | (steps > max_steps))
        assert np.array_equal(not_converged(mdp, q, np.arange(mdp.n_states), max_steps), np.flatnonzero(fails))
    for s in rng.choice(np.flatnonzero(steps > 0), 20):
        path = plan_ql(mdp, q, Pose(*mdp.decode(s)[:3]), 100) if mdp.decode(s)[3] == 0 else None
        if path is not None and path.success:
            assert path_metrics(path, 0.5, mdp.weights).cost == pytest.approx(cost[s])
            assert len(path.actions) == steps[s]


def test_stop_when_converged_ends_at_the_first_clean_check_and_on_check_can_stop_training():
    mdp = build_mdp(parse_map(SMALL))
    full = train(mdp, QLearningConfig(episodes=5_000, check_every=200), seed=3)
    first = next(e for e, n in full.checks if n == 0)
    early = train(mdp, QLearningConfig(episodes=5_000, check_every=200, stop_when_converged=True), seed=3)
    assert early.converged_at == first == early.episodes_run
    assert np.array_equal(early.returns, full.returns[:first])  # the same run, cut short
    seen = []
    stopped = train(mdp, QLearningConfig(episodes=5_000, check_every=200), seed=3,
                    on_check=lambda e, n, q: seen.append((e, n)) or e >= 600)
    assert stopped.episodes_run == 600 and seen == list(full.checks[:3])
    with pytest.raises(ValueError, match="stop_when_converged"):
        QLearningConfig(check_every=None, stop_when_converged=True)


def test_the_exact_backward_pass_equals_a_forward_search_from_every_state():
    """One Dijkstra backwards from the terminal states against the forward search per state."""
    from qlmujoco.exact import optimal_actions, optimal_costs

    mdp = build_mdp(parse_map(".1..#\n.#.3.\n..#..\n2....\n"))
    best = optimal_costs(mdp)
    for s in np.flatnonzero(mdp.valid):
        assert best[s] == pytest.approx(optimal_actions(mdp, int(s))[1])


def test_check_growth_spaces_the_checks_by_a_fraction_of_the_episodes_done():
    mdp = build_mdp(parse_map(SMALL))
    result = train(mdp, QLearningConfig(episodes=3_000, check_every=100, check_growth=0.25), seed=1)
    # 100 apart while a quarter of the episodes done is under 200, then floor(0.25 * done / 100) * 100.
    assert [e for e, _ in result.checks] == [100, 200, 300, 400, 500, 600, 700, 800, 1000, 1200, 1500, 1800, 2200,
                                             2700]
