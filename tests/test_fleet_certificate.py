"""The fleet's convergence certificate: exact greedy rollouts, the encounter set, forced-start repair."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import certificate, kernels, train
from qlmujoco.fleet.executor import _arrays
from qlmujoco.fleet.layout import N_ACTIONS, WAIT, parse_library
from qlmujoco.fleet.rules import Rewards, n_states
from qlmujoco.fleet.tasks import CARRY, RETURN, TO_BAY
from fleet_helpers import goal_nodes, python_rollout

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def small():
    return parse_library(SMALL)


def shortest_path_table(lib) -> np.ndarray:
    """Q(s, a) = -(1 + distance to the goal after a): its greedy policy (neighbour bits 0) walks a
    shortest path, ties to the lower action index, never waits off the goal."""
    nb, nd = len(lib.bays), len(lib.delivery)
    q = np.full((n_states(lib), N_ACTIONS), -1e3)
    for node in range(lib.n_nodes):
        for p in range(nb):
            for d in range(nd):
                for stage in (TO_BAY, CARRY, RETURN):
                    goals = sorted(goal_nodes(lib, p, d, stage))
                    s = kernels.encode(node, p, d, stage, 0, nb, nd)
                    for a in range(N_ACTIONS):
                        m = lib.next_node[node, a]
                        if m >= 0:
                            q[s, a] = -1 - lib.dist[m, goals].min() - (a == WAIT)
    return q


def test_single_robot_rows_are_every_state_off_the_goal(small):
    rows = certificate.single_robot_rows(small)
    nb, nd = len(small.bays), len(small.delivery)
    expected = {(n, p, d, st) for st in (TO_BAY, CARRY, RETURN) for n in range(small.n_nodes) for p in range(nb)
                for d in range(nd) if n not in goal_nodes(small, p, d, st)}
    assert {tuple(r) for r in rows.tolist()} == expected and len(rows) == len(expected)


def test_a_shortest_path_table_is_certified_with_no_excess(small):
    check = certificate.single_robot_check(small, shortest_path_table(small))
    assert check.not_arriving()["total"] == 0
    np.testing.assert_array_equal(check.steps, certificate.goal_distance_moves(small, check.rows))
    assert (check.excess == 0).all() and check.summary()["optimal_share"] == 1.0


def test_a_table_with_a_known_cycle_fails_and_forced_starts_clear_it(small):
    q = shortest_path_table(small)
    nb, nd = len(small.bays), len(small.delivery)
    # Carrying book (bay 0 -> 'b' on floor 1): make the floor-1 channel cell send the robot back
    # up the channel, and the floor-0 channel cell send it down again: a two-node cycle.
    d = 1
    up, down = small.node((0, 2, 1)), small.node((1, 2, 1))
    for node, towards in ((up, down), (down, up)):
        s = kernels.encode(node, 0, d, CARRY, 0, nb, nd)
        a = int(np.flatnonzero(small.next_node[node] == towards)[0])
        q[s, a] = 10.0
    check = certificate.single_robot_check(small, q)
    brute = np.array([python_rollout(small, q, *r) for r in check.rows])
    np.testing.assert_array_equal(check.steps, brute)  # the kernel against a plain rollout
    failing = {tuple(r) for r in check.failing.tolist()}
    assert (up, 0, d, CARRY) in failing and (down, 0, d, CARRY) in failing
    assert len(failing) == int((brute < 0).sum()) >= 2
    assert check.not_arriving() == {"to_bay": 0, "carry": len(failing), "return": 0, "total": len(failing)}

    tr = train._Trainer(small, train.TrainConfig(), seed=0)
    tr.q = q.copy()
    after = tr.repair_single(1, (CARRY,))
    assert after.not_arriving()["total"] == 0
    first = tr.repairs[0]
    assert first.episodes == max(train.MIN_REPAIR_EPISODES, train.REPAIR_EPISODES_PER_STATE * len(failing))
    assert tr.checks[0]["single"]["carry"] == len(failing) and tr.checks[-1]["single"]["total"] == 0
    # Forced starts from carrying states never touch the pick-up and return states.
    stage_of = (np.arange(q.shape[0]) // kernels.N_BITS) % 3
    np.testing.assert_array_equal(tr.q[stage_of != CARRY], q[stage_of != CARRY])


def brute_force_encounters(lib) -> set[tuple]:
    """Every head-on encounter by the definition: edge {u, v}, robot on u with a task whose goal
    v is nearer, robot on v with a task whose goal u is nearer, every free index, both orders."""
    nb, nd = len(lib.bays), len(lib.delivery)
    states = [(p, d, st) for p in range(nb) for d in range(nd) for st in (TO_BAY, CARRY, RETURN)]

    def nearer(a, b, p, d, st):  # is node a nearer the goal than node b?
        g = sorted(goal_nodes(lib, p, d, st))
        return lib.dist[a, g].min() < lib.dist[b, g].min()

    out = set()
    for u in range(lib.n_nodes):
        for v in lib.neighbours(u):
            for pa, da, sa in states:
                for pb, db, sb in states:
                    if nearer(v, u, pa, da, sa) and nearer(u, v, pb, db, sb):
                        out.add((u, pa, da, sa, v, pb, db, sb))
    return out


def test_encounters_are_every_head_on_meeting(small):
    rows = certificate.encounters(small)
    got = [tuple(r) for r in rows.astype(int).tolist()]
    assert len(got) == len(set(got))  # no duplicates
    assert set(got) == brute_force_encounters(small)
    sample = certificate.encounters(small, sample=10)
    assert len(sample) == 10 and {tuple(r) for r in sample.astype(int).tolist()} <= set(got)
    np.testing.assert_array_equal(sample, certificate.encounters(small, sample=10))  # seeded


def python_encounter(lib, q, row, cap=2000) -> int:
    """Two robots, greedy, decisions in index order, each leaves at its leg's goal: steps until
    both left, -1 on a collision or when not done within ``cap`` steps (no cycle detection)."""
    nb, nd = len(lib.bays), len(lib.delivery)
    pos, task = [int(row[0]), int(row[4])], [tuple(int(x) for x in row[1:4]), tuple(int(x) for x in row[5:8])]
    active = [True, True]
    for t in range(cap):
        if not any(active):
            return t
        arrived = []
        for i in (0, 1):
            if not active[i]:
                continue
            other = pos[1 - i] if active[1 - i] else -1
            bits = sum(1 << a for a in range(4) if lib.next_node[pos[i], a] >= 0 and lib.next_node[pos[i], a] == other)
            p, d, st = task[i]
            s = kernels.encode(pos[i], p, d, st, bits, nb, nd)
            avail = [a for a in range(N_ACTIONS) if lib.next_node[pos[i], a] >= 0]
            a = max(avail, key=lambda a: (q[s, a], a == WAIT, -a))
            target = int(lib.next_node[pos[i], a])
            if a != WAIT and target == other:
                return -1
            pos[i] = target
            if target in goal_nodes(lib, p, d, st):
                arrived.append(i)  # it holds its node until the step ends
        for i in arrived:
            active[i] = False
    return -1


def test_encounter_check_agrees_with_a_plain_simulation(small):
    trained = train.train_curriculum(small, train.TrainConfig(episode_scale=0.3, fleet_scale=1, certify=False), seed=1)
    rows = certificate.encounters(small)
    check = certificate.encounter_check(small, trained.q, rows)
    brute = np.array([python_encounter(small, trained.q, r) for r in rows])
    np.testing.assert_array_equal(check.steps, brute)
    assert 0 < check.not_arriving() < len(rows)  # the comparison covers both outcomes
    # Each encounter alone gives the same answer: no state carried over between encounters.
    one_by_one = [certificate.encounter_check(small, trained.q, rows[k:k + 1]).steps[0] for k in range(0, len(rows), 7)]
    np.testing.assert_array_equal(one_by_one, check.steps[::7])


def test_robots_that_only_wait_beside_each_other_fail_every_encounter(small):
    q = shortest_path_table(small)
    q4 = q.reshape(-1, kernels.N_BITS, N_ACTIONS)
    q4[:, 1:, :] = -100.0
    q4[:, 1:, WAIT] = 0.0  # any robot around: wait for ever
    check = certificate.encounter_check(small, q)
    assert check.not_arriving() == len(check.rows)  # head-on robots start side by side: a deadlock


def test_encounter_repair_learns_only_states_with_a_robot_around(small):
    trained = train.train_curriculum(small, train.TrainConfig(episode_scale=0.3, fleet_scale=1, certify=False), seed=1)
    q = trained.q.copy()
    rows = certificate.encounter_check(small, q).failing
    assert len(rows)
    seen = np.zeros(q.shape[0], dtype=bool)
    certificate.encounter_episodes(q, *_arrays(small), Rewards().as_array(), rows, 200, 0.2, 0.2, 0.2, 0.9,
                                   kernels.LEARN_NEIGHBOURS, np.array([3], dtype=np.uint64), seen, np.zeros(500))
    bits0 = np.arange(q.shape[0]) % kernels.N_BITS == 0
    np.testing.assert_array_equal(q[bits0], trained.q[bits0])
    assert not np.array_equal(q[~bits0], trained.q[~bits0])


def test_curriculum_records_the_certificate_after_every_stage(small):
    res = train.train_curriculum(small, train.TrainConfig(episode_scale=0.3), seed=0)
    cert = res.certificate
    assert set(cert["not_arriving"]) == {"1", "2", "3", "4"}
    assert cert["not_arriving_final"] == cert["not_arriving"]["4"]["after_repair"]
    assert cert["not_arriving_final"]["total"] == certificate.single_robot_check(small, res.q).not_arriving()["total"]
    assert cert["not_arriving_final"]["encounters"] == certificate.encounter_check(small, res.q).not_arriving()
    assert cert["not_arriving"]["1"]["before_repair"]["encounters"] is None  # no pair check before stage 4
    assert cert["single_robot_states"] == len(certificate.single_robot_rows(small))
    assert res.repair_seconds >= res.check_seconds > 0 and res.episodes > sum(r.episodes for r in res.levels)
