"""The fleet curriculum as data (`qlmujoco.fleet.curriculum`): Tables 4 and 5, one generated from a
tiny layout against the same curriculum worked out by hand, training with either."""

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import curriculum as cl
from qlmujoco.fleet import train
from qlmujoco.fleet.layout import load_library, parse_library
from qlmujoco.fleet.tasks import CARRY
from qlmujoco.studies import library_multiagent

TINY = """name: tiny
floor: 0
S.S..
.#.#.
a..b.
"""
"""One floor, bays S0 (0,0) and S1 (0,2), delivery points a (2,0) and b (2,3). Nodes in reading
order: 0 S0, 1, 2 S1, 3, 4 / 5, 6, 7 / 8 a, 9, 10, 11 b, 12; row 0 and row 2 are corridors joined
by columns 0, 2 and 4."""

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def tiny():
    return parse_library(TINY)


@pytest.fixture(scope="module")
def lib():
    return load_library("library_2floor")


def tiny_by_hand() -> cl.Curriculum:
    """G1-G6 on TINY, every number counted on the map by hand.

    G1: both bays are 2 moves apart (a tie); summed over every node S0 gives 39, S1 29: S1 (index 1).
    G2: from S1, a is 4 moves away, b 3: b (index 1), also the fixed delivery point.
    G3, G4 (pools: nodes by (distance, id), halved when there are two levels):
      stage 1 Recognition, to b: eccentricity 5 -> 2 levels: [10 12 6 7 9 2] (distances 1 1 2 2 2 3,
        sum 11) and [4 8 1 3 5 0] (3 3 4 4 4 5, sum 23); x1.0.
      stage 1 Augmentation, to a (eccentricity 6) and b: 2 levels; a's [5 9 0 10 1 6] (sum 12) and
        [11 2 12 3 7 4] (27), with b's: 23 and 50 moves; x0.25 -> 5.75 and 12.5 -> 6 and 13.
      stage 2 Recognition, to S1: eccentricity 4 -> 1 level, the other 12 nodes, sum 29.
      stage 2 Augmentation, to S0 (eccentricity 6) and S1: 2 levels; S0's 12 and 27, S1's
        [1 3 6 0 4 10] 9 and [5 7 9 11 8 12] 20: 21 and 47 moves -> 5.25, 11.75 -> 6 and 12.
      stage 3, to either bay: eccentricity 4 (node 12) -> 1 level, the 11 other nodes, 23 moves -> 6.
    G5: 2 levels: epsilon_max 1.0 and 0.5; 1 level: 1.0.
    G6: max(2, min(2 - 1, 13 // 20)) = 2 robots, 3 books, 1.25 x 13 x 2 x 2 = 65 epochs.
    """
    two, one = (1.0, 0.5), (1.0,)
    phases = (cl.PhasePlan(1, "recognition", 0, (11, 23), two), cl.PhasePlan(1, "augmentation", 0, (6, 13), two),
              cl.PhasePlan(2, "recognition", None, (29,), one), cl.PhasePlan(2, "augmentation", None, (6, 12), two),
              cl.PhasePlan(3, "augmentation", None, (6,), one))
    return cl.Curriculum("generated", 1, ((0, 1),), 1, phases, ((2, 3, 65),))


def test_generated_curriculum_of_a_tiny_layout_is_the_one_counted_by_hand(tiny):
    got = cl.generated_curriculum(tiny)
    assert got == tiny_by_hand()
    assert got.n_levels == 9 and got.single_robot_epochs == 11 + 23 + 6 + 13 + 29 + 6 + 12 + 6


def test_generated_pools_are_the_hand_counted_ones(tiny):
    cur = cl.generated_curriculum(tiny)
    goals = cl.phase_goals(tiny, cur, 1, "recognition", 0)
    pool = cl.level_pool(tiny, goals, 0, 2)
    assert pool[:, 0].tolist() == [10, 12, 6, 7, 9, 2]
    assert (pool[:, 1] == 1).all() and (pool[:, 2] == 1).all() and (pool[:, 3] == CARRY).all()
    aug = cl.level_pool(tiny, cl.phase_goals(tiny, cur, 1, "augmentation", 0), 1, 2)
    assert aug[:, 0].tolist() == [11, 2, 12, 3, 7, 4] + [4, 8, 1, 3, 5, 0] and aug[:, 2].tolist() == [0] * 6 + [1] * 6


def test_the_table_curriculum_of_a_tiny_layout_differs_where_the_rules_do(tiny):
    table = cl.table_curriculum(tiny)
    assert table.central_bay == 0  # the middle of two bays by index; G1's distances pick S1
    assert table.recognition_delivery == ((0, 0),)  # a is the delivery point nearest S0
    assert table.fixed_delivery == 0 and all(len(p.epochs) == 6 for p in table.phases)


def test_g1_sums_distances_to_the_other_bays_first(lib):
    # The library's bays: summed to the other bays 10 7 6 7 10 (bay 2); to every node bay 1 is least.
    assert cl.generated_central_bay(lib) == 2
    assert int(np.argmin(lib.dist[lib.bay_nodes].sum(axis=1))) == 1


def test_g6_fleet_levels_follow_bays_and_free_nodes(lib):
    # 5 bays, 106 nodes: up to min(4, 5) robots; 1.25 x 106 x 5 x 15 = 9,937.5 epochs, 1/2 : 1/3 : 1/4
    assert cl.generated_fleet_levels(lib) == ((2, 3, 4587), (3, 4, 3058), (4, 5, 2294))
    open_floor = parse_library("floor: 0\nSSSSSSSS\n" + "........\n" * 6 + "abc.....\n")
    # 8 bays, 64 free nodes: min(7, 64 // 20 = 3) = 3 robots at most
    assert [r for r, _, _ in cl.generated_fleet_levels(open_floor)] == [2, 3]


def test_table_curriculum_is_tables_4_and_5(lib):
    c = cl.table_curriculum(lib)
    assert c.n_levels == 45 and c.single_robot_epochs == 13_950  # section 3.4.1, Table 6
    assert [p.epochs for p in c.phases if p.phase == "recognition"] == [(50, 100, 150, 200, 250, 300)] * 3
    assert [p.epochs for p in c.phases if p.phase == "augmentation"] == [(200, 300, 400, 500, 600, 700)] * 4
    assert all(p.eps_max == (1.0, 0.9, 0.8, 0.7, 0.6, 0.5) for p in c.phases)
    assert c.fleet_levels == ((2, 3, 5000), (3, 4, 3000), (4, 5, 2000))
    assert c.central_bay == 2 and c.recognition_delivery == ((0, 3), (1, 8)) and c.fixed_delivery == 0


def test_training_with_the_table_curriculum_is_the_table_before_the_refactor():
    # sha256 of the table this call gave at commit 442a999, before the curriculum became data
    small = parse_library(SMALL)
    res = train.train_curriculum(small, train.TrainConfig(episode_scale=0.05), seed=1)
    assert hashlib.sha256(res.q.tobytes()).hexdigest()[:16] == "95962093d4ca6f81"
    again = train.train_curriculum(small, train.TrainConfig(episode_scale=0.05), seed=1,
                                   curriculum=cl.table_curriculum(small))
    assert np.array_equal(again.q, res.q) and res.curriculum.name == "table"


def test_training_runs_the_generated_curriculum_and_checks_every_stage(tiny):
    cur = cl.generated_curriculum(tiny)
    res = train.train_curriculum(tiny, train.TrainConfig(fleet_scale=1), seed=0, curriculum=cur)
    want = [e for p in cur.phases for e in p.epochs] + [65]
    assert [r.episodes for r in res.levels] == want and res.curriculum is cur
    assert set(res.certificate["not_arriving"]) == {"1", "2", "3", "4"}  # the arrival check after every stage
    assert res.certificate["not_arriving_final"] == {"to_bay": 0, "carry": 0, "return": 0, "total": 0, "encounters": 0}
    table = train.train_curriculum(tiny, train.TrainConfig(fleet_scale=1), seed=0)
    assert not np.array_equal(table.q, res.q)


def test_a_curriculum_of_another_layout_is_refused_before_training(tiny, lib):
    with pytest.raises(ValueError, match="central bay 2 or fixed delivery point 0 is not in tiny"):
        train.train_curriculum(tiny, curriculum=cl.table_curriculum(lib))
    with pytest.raises(ValueError, match=r"recognition delivery points \(\(0, 3\), \(1, 8\)\)"):
        train.train_curriculum(tiny, curriculum=replace(cl.table_curriculum(lib), central_bay=0))
    with pytest.raises(KeyError, match="no stage 3 augmentation"):
        train.train_curriculum(tiny, curriculum=replace(tiny_by_hand(), phases=tiny_by_hand().phases[:-1]))


@pytest.mark.parametrize("argv, says", [
    (["--curriculum", "auto"], "--curriculum: invalid choice: 'auto'"),
    (["--curriculum", "generated", "--stage4-books", "authors"], "--stage4-books authors"),
])
def test_a_bad_curriculum_option_is_one_line(argv, says, capsys):
    with pytest.raises(SystemExit) as exc:
        library_multiagent.parse_args(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and says in err, err


def test_route_report_counts_arrivals_and_shortest_routes(tiny):
    from qlmujoco.fleet.layout import N_ACTIONS
    from qlmujoco.fleet.rules import n_states

    q = np.zeros((n_states(tiny), N_ACTIONS))  # every action ties: the greedy robot waits, never arrives
    report = cl.route_report(tiny, q)
    # 13 nodes x 2 bays x 2 delivery points per task stage, less the states already at their goal
    # (to bay: on the bay, 2 x 2 each; carrying: on the point, 2 x 2 each; return: on either bay)
    assert {k: v["states"] for k, v in report.items()} == {"to_bay": 48, "carry": 48, "return": 44}
    assert all(v["arriving"] == 0 and v["shortest"] == 0 and np.isnan(v["mean_excess"]) for v in report.values())


def test_compare_pools_seeds_with_a_wilson_interval():
    from qlmujoco.studies import curriculum_compare as cc

    recs = [{"robots": 9, "seed": s, "runs": 100, "successful_runs": k, "steps_per_robot": st,
             "steps_per_robot_all_runs": al, "training_episodes": 1, "training_seconds": 1.0}
            for s, k, st, al in ((0, 99, 40.0, 41.0), (1, 97, 44.0, 47.0))]
    row = cc.table({"generated": recs}).splitlines()[1].split()
    # 196 of 200; Wilson with z = 1.96: (0.98 + z^2/400 -+ z sqrt(0.98 * 0.02 / 200 + z^2 / 160000)) / (1 + z^2/200)
    z = 1.959963984540054
    centre, half = 0.98 + z * z / 400, z * np.sqrt(0.98 * 0.02 / 200 + z * z / 160000)
    lo, hi = (centre - half) / (1 + z * z / 200), (centre + half) / (1 + z * z / 200)
    assert row[2] == "196/200" and row[3] == f"{100 * lo:.1f}-{100 * hi:.1f}"
    assert row[4] == f"{(99 * 40 + 97 * 44) / 196:.2f}" and row[5] == "44.00"  # weighted by runs, not by seeds


def test_every_start_of_a_phase_is_trained_once(tiny, monkeypatch):
    # Each phase's levels together draw from every node but the goal, for every goal, once.
    seen = []
    original = train._Trainer.run

    def spy(self, stage, phase, level, goal, episodes, pool, *rest, **kw):
        if phase in cl.PHASES:
            seen.append((stage, phase, pool.copy()))
        return original(self, stage, phase, level, goal, episodes, pool, *rest, **kw)

    monkeypatch.setattr(train._Trainer, "run", spy)
    cur = cl.generated_curriculum(tiny)
    train.train_curriculum(tiny, train.TrainConfig(certify=False), seed=0, stages=(1, 2, 3), curriculum=cur)
    for plan in cur.phases:
        rows = np.concatenate([p for s, ph, p in seen if (s, ph) == (plan.stage, plan.phase)])
        want = []
        for goal_nodes, b, d, st in cl.phase_goals(tiny, cur, plan.stage, plan.phase, plan.floor):
            want += [(n, b, d, st) for n in range(tiny.n_nodes) if n not in np.atleast_1d(goal_nodes)]
        assert sorted(map(tuple, rows.tolist())) == sorted(want), (plan.stage, plan.phase)
