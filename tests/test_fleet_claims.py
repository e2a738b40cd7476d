"""What chapter 3's records claim: every training episode counted, labels that say what ran,
intervals on every rate, evaluation streams apart from training, the authors' bay order."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import tasks, train
from qlmujoco.fleet.layout import parse_library
from qlmujoco.intervals import t_interval, wilson_interval
from qlmujoco.studies import library_multiagent_jobs as jobs
from qlmujoco.studies import library_multiagent_records as records
from qlmujoco.studies.library_multiagent_methods import curriculum_label, method_label

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def small():
    return parse_library(SMALL)


def hand_count(scale: float, fleet_scale: float) -> int:
    """Tables 4 and 5 by hand: Recognition 50..300 and Augmentation 200..700 per level; stage 1
    both phases on each of two floors, stage 2 both once, stage 3 Augmentation only; stage 4 the
    fleet levels' 5,000 + 3,000 + 2,000 times ``fleet_scale``; each level rounded, at least 1."""
    level = lambda e: max(1, int(round(e * scale)))  # noqa: E731
    rec = sum(level(e) for e in (50, 100, 150, 200, 250, 300))
    aug = sum(level(e) for e in (200, 300, 400, 500, 600, 700))
    return 2 * (rec + aug) + (rec + aug) + aug + sum(level(e * fleet_scale) for e in (5000, 3000, 2000))


@pytest.mark.parametrize("fleet_scale", [1.0, 3.0])
def test_every_training_episode_is_counted_on_a_tiny_curriculum(small, fleet_scale):
    config = train.TrainConfig(episode_scale=0.1, fleet_scale=fleet_scale, certify=False)
    result = train.train_curriculum(small, config, seed=0)
    assert result.episodes == hand_count(0.1, fleet_scale)  # 2,395 and 4,395
    rec = {"method": "ql_cl_tl", "seed": 0, "robots": 2}
    records.add_provenance(rec, {"ql_cl_tl": jobs.training_record(result, 1.0)}, None)
    assert rec["training_episodes"] == result.episodes
    assert rec["training_seconds"] == pytest.approx(result.total_seconds)


def test_the_arrival_checks_repairs_count_too(small):
    config = train.TrainConfig(episode_scale=0.1, fleet_scale=1.0, certify=True)
    result = train.train_curriculum(small, config, seed=1)
    repairs = sum(r.episodes for r in result.repairs)
    assert repairs > 0  # this seed's table needs repairs on the small library
    assert result.episodes == hand_count(0.1, 1.0) + repairs


def test_plain_q_learning_with_fleet_episodes_splits_its_budget(small):
    result = train.train_plain_fleet(small, 1000, train.TrainConfig(), seed=0)
    assert result.episodes == 1000
    single = [lv for lv in result.levels if lv.stage == 0]
    fleet = [lv for lv in result.levels if lv.stage == 4]
    assert [lv.episodes for lv in single] == [500]
    assert [lv.episodes for lv in fleet] == [250, 150, 100]  # Table 5's 5 : 3 : 2
    assert result.method == "ql_plain_fleet_1000" and result.repairs == ()


def test_the_default_and_a_tables_4_5_run_have_different_labels():
    default = train.TrainConfig().to_dict()
    tables = train.TrainConfig(fleet_scale=1.0, certify=False).to_dict()
    assert curriculum_label(default) == "ql_cl_tl + arrival check + stage 4 x10"
    assert curriculum_label(tables) == "ql_cl_tl (Tables 4-5)"
    assert curriculum_label(train.TrainConfig(gamma=0.99, certify=False, fleet_scale=1.0).to_dict()) == \
        "ql_cl_tl + gamma 0.99"
    assert method_label("ql_plain_27900", episodes=27_900) == "plain QL, 27,900 episodes"
    assert method_label("cbs_500", cbs_budget=500) == "CBS, 500 expansions per event"
    assert method_label("ql_cl_tl_escape", default).endswith("+ livelock escape")


def test_a_record_carries_its_intervals():
    ok = [True] * 94 + [False] * 6
    runs = {"success": ok, "steps_per_robot": list(np.linspace(40, 60, 100)),
            "steps_per_robot_all": list(np.linspace(40, 60, 100)), "total_steps": list(np.linspace(400, 600, 100)),
            "total_steps_all": list(np.linspace(400, 600, 100)), "makespan": [100.0] * 100,
            "failure": [""] * 94 + ["step cap"] * 6, "livelock": [False] * 97 + [True] * 3}
    rec = records.fleet_record("ql_cl_tl", 9, 0, runs)
    assert (rec["success_ci_low"], rec["success_ci_high"]) == wilson_interval(94, 100)
    assert rec["success_ci_low"] < 0.94 < rec["success_ci_high"]
    spr = np.asarray(runs["steps_per_robot"])[np.asarray(ok)]
    assert (rec["steps_per_robot_ci_low"], rec["steps_per_robot_ci_high"]) == pytest.approx(t_interval(spr))
    assert rec["livelocks"] == 3


def test_aggregates_carry_the_spread_over_seeds():
    rows = []
    for s, k in ((0, 90), (1, 100), (2, 95)):
        runs = {"success": [True] * k + [False] * (100 - k), "steps_per_robot": [50.0] * 100,
                "steps_per_robot_all": [50.0] * 100, "total_steps": [500.0] * 100, "total_steps_all": [500.0] * 100,
                "makespan": [1.0] * 100, "failure": [""] * 100}
        rec = records.fleet_record("ql_cl_tl", 9, s, runs)
        rec["efficiency_normalized"] = float("nan")
        rows.append(rec)
    (agg,) = records.aggregate(rows, [0, 1, 2])
    low, high = t_interval([0.90, 1.00, 0.95])
    assert agg["success_rate_mean_ci_low"] == pytest.approx(low) and agg["success_rate_mean_ci_high"] == 1.0  # cut at 1
    assert (agg["success_pooled_ci_low"], agg["success_pooled_ci_high"]) == wilson_interval(285, 300)


def test_eval_seed_changes_the_streams_and_nothing_else(small):
    fresh = tasks.evaluation_tasks(small, 2, 5, 10, seed=0, eval_seed=7)
    same = tasks.evaluation_tasks(small, 2, 5, 10, seed=3, eval_seed=7)
    for a, b in zip(fresh, same):  # the same fresh streams whatever the training seed
        np.testing.assert_array_equal(a.books.bay, b.books.bay)
        np.testing.assert_array_equal(a.books.delivery, b.books.delivery)
        np.testing.assert_array_equal(a.starts, b.starts)
    for other in (tasks.evaluation_tasks(small, 2, 5, 10, seed=0), tasks.evaluation_tasks(small, 2, 5, 10, seed=7)):
        assert any(not np.array_equal(a.books.delivery, b.books.delivery) or not np.array_equal(a.starts, b.starts)
                   for a, b in zip(fresh, other))  # apart from training seed 0's and from seed 7's own
    base = {"library_text": small.to_text(), "library_name": small.name, "books": 4, "handover": "ours",
            "kind": "learned", "method": "ql_plain_300", "seed": 0, "budget": 300, "robots": [1],
            "runs": 4, "config": train.TrainConfig().to_dict()}
    plain, with_eval = jobs.job(base), jobs.job({**base, "eval_seed": 7})
    assert plain["table_sha256"] == with_eval["table_sha256"]  # the training did not change
    def drop(tr):  # everything but the timings
        out = {k: v for k, v in tr.items() if "seconds" not in k}
        out["levels"] = [{k: v for k, v in lv.items() if k != "seconds"} for lv in tr["levels"]]
        return out

    assert drop(plain["training"]) == drop(with_eval["training"])


def test_the_authors_bay_order(small):
    lib = parse_library(SMALL.replace(".S.", "SSS", 1).replace("b..", "bSS", 1))  # 5 bays
    ours = tasks.book_stream(lib, 12, seed=4, run=2)
    theirs = tasks.book_stream(lib, 12, seed=4, run=2, bay_order="authors")
    assert theirs.bay.tolist() == [0, 4, 1, 3, 2, 1, 3, 2, 4, 0, 0, 4]
    np.testing.assert_array_equal(theirs.delivery, ours.delivery)  # only the bays differ
    with pytest.raises(ValueError, match="needs 5 bays"):
        tasks.book_stream(small, 3, seed=0, bay_order="authors")
