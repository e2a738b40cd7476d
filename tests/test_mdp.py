"""MDP tables against a hand-worked example."""

import pytest

from qlmujoco.env import GridNavEnv
from qlmujoco.grid import load_map, parse_map
from qlmujoco.mdp import FORWARD, LEFT, RIGHT, RewardWeights, build_mdp
from qlmujoco.path import Pose

# Row 0: free, target 1.   Row 1: obstacle, target 2.
#   .1
#   #2
TINY = ".1\n#2\n"


def idx(r, c, h, m, cols=2, masks=4):
    return ((r * cols + c) * 4 + h) * masks + m


def test_state_count_matches_the_dissertation():
    assert build_mdp(load_map("lars_map1")).n_states == 10_240  # section 2.2.2
    assert build_mdp(load_map("cba_library"), "cba2022").n_states == 7_744  # section 2.1.1.1


def test_presets():
    assert RewardWeights.preset("lars2023") == RewardWeights(-1, -4.55, -100, 100)
    assert RewardWeights.preset("cba2022") == RewardWeights(-1, -2, -10, 10)
    assert RewardWeights.preset("lars2023").turn_cost == pytest.approx(5.55)
    with pytest.raises(ValueError, match="unknown reward preset 'x'"):
        RewardWeights.preset("x")


def test_encode_decode_round_trip():
    mdp = build_mdp(load_map("lars_map1"))
    for s in (0, 1, 17, 5000, mdp.n_states - 1):
        assert mdp.encode(*mdp.decode(s)) == s
    assert mdp.encode(3, 7, 2, 5) == ((3 * 10 + 7) * 4 + 2) * 16 + 5


def test_hand_worked_transitions_and_rewards():
    mdp = build_mdp(parse_map(TINY), "lars2023")
    assert mdp.n_states == 2 * 2 * 4 * 4
    # (0,0) facing +y, nothing visited: forward reaches target 1: -1 + 100.
    s = idx(0, 0, 1, 0)
    assert mdp.next_state[s, FORWARD] == idx(0, 1, 1, 0b01)
    assert mdp.reward[s, FORWARD] == pytest.approx(99.0)
    assert not mdp.collision[s, FORWARD]
    # (0,0) facing +x: (1,0) is an obstacle: stay, -1 - 100.
    s = idx(0, 0, 0, 0)
    assert mdp.next_state[s, FORWARD] == s
    assert mdp.reward[s, FORWARD] == pytest.approx(-101.0)
    assert mdp.collision[s, FORWARD]
    # Facing -x at row 0: the border is a wall.
    s = idx(0, 0, 2, 0)
    assert mdp.next_state[s, FORWARD] == s and mdp.collision[s, FORWARD]
    # Turns: left +90 (0 -> 1), right -90 (0 -> 3), each -1 - 4.55.
    s = idx(0, 0, 0, 0)
    assert mdp.next_state[s, LEFT] == idx(0, 0, 1, 0)
    assert mdp.next_state[s, RIGHT] == idx(0, 0, 3, 0)
    assert mdp.reward[s, LEFT] == pytest.approx(-5.55) and mdp.reward[s, RIGHT] == pytest.approx(-5.55)
    # Revisiting a visited target gives no reward: (1,1) facing -x, both visited... terminal.
    # Target 2 already visited, target 1 not: forward from (1,1) facing -x into target 1 gives +100.
    s = idx(1, 1, 2, 0b10)
    assert mdp.next_state[s, FORWARD] == idx(0, 1, 2, 0b11)
    assert mdp.terminal[idx(0, 1, 2, 0b11)]
    # Target 1 visited, move onto it again from (1,1) with target 2 visited... use (0,0)->(0,1) with bit 1 set.
    s = idx(0, 0, 1, 0b01)
    assert mdp.reward[s, FORWARD] == pytest.approx(-1.0)
    # Terminal states loop with reward 0.
    t = idx(0, 0, 0, 0b11)
    assert mdp.terminal[t] and (mdp.next_state[t] == t).all() and (mdp.reward[t] == 0).all()


def test_cba_weights_in_the_tables():
    mdp = build_mdp(parse_map(TINY), "cba2022")
    assert mdp.reward[idx(0, 0, 1, 0), FORWARD] == pytest.approx(-1 + 10)
    assert mdp.reward[idx(0, 0, 0, 0), FORWARD] == pytest.approx(-1 - 10)
    assert mdp.reward[idx(0, 0, 0, 0), LEFT] == pytest.approx(-3)


def test_start_on_a_target_sets_its_bit():
    mdp = build_mdp(parse_map(TINY))
    assert mdp.decode(mdp.start_state(0, 1, 0)) == (0, 1, 0, 0b01)
    assert mdp.decode(mdp.start_state(0, 0, 3)) == (0, 0, 3, 0)
    with pytest.raises(ValueError, match="not a free cell"):
        mdp.start_state(1, 0, 0)


def test_valid_states():
    mdp = build_mdp(parse_map(TINY))
    assert not mdp.valid[idx(1, 0, 0, 0)]  # obstacle cell
    assert not mdp.valid[idx(0, 1, 0, 0b00)]  # on target 1 without its bit
    assert mdp.valid[idx(0, 1, 0, 0b01)]
    # 3 free cells x 4 headings; masks: (0,0) any of 4, (0,1) and (1,1) two each.
    assert mdp.valid.sum() == 4 * (4 + 2 + 2)


def test_evaluation_starts_cover_every_free_cell_and_heading():
    mdp = build_mdp(load_map("lars_map1"))
    starts = mdp.evaluation_starts()
    assert len(starts) == 524 == len(set(starts.tolist()))


def test_env_follows_the_tables():
    mdp = build_mdp(parse_map(TINY))
    env = GridNavEnv(mdp, max_steps=3)
    obs, info = env.reset(options={"start": Pose(0, 0, 0)})
    assert obs == idx(0, 0, 0, 0) and info["visited"] == 0
    obs, r, term, trunc, info = env.step(FORWARD)
    assert info["collision"] and r == pytest.approx(-101) and not term and not trunc
    obs, r, term, trunc, info = env.step(LEFT)
    assert info["heading"] == 1
    obs, r, term, trunc, info = env.step(FORWARD)
    assert info["visited"] == 0b01 and r == pytest.approx(99)
    assert trunc and not term  # third step hits max_steps
    with pytest.raises(ValueError, match="action must be"):
        env.step(3)


def test_env_reaches_termination():
    mdp = build_mdp(parse_map(TINY))
    env = GridNavEnv(mdp)
    env.reset(options={"start": Pose(0, 1, 0)})
    _, r, term, trunc, info = env.step(FORWARD)
    assert term and not trunc and info["visited"] == 0b11
    with pytest.raises(RuntimeError, match="terminated"):
        env.step(FORWARD)


def test_env_reset_seed_is_deterministic():
    mdp = build_mdp(load_map("lars_map1"))
    a = [GridNavEnv(mdp).reset(seed=7)[0] for _ in range(2)]
    env = GridNavEnv(mdp)
    firsts = [env.reset(seed=7)[0], env.reset()[0], env.reset()[0]]
    again = GridNavEnv(mdp)
    seconds = [again.reset(seed=7)[0], again.reset()[0], again.reset()[0]]
    assert a[0] == a[1] and firsts == seconds
    assert all(mdp.valid[s] and not mdp.terminal[s] for s in firsts)
