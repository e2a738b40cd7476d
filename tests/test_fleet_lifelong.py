"""The lifelong planners (PIBT, LaCAM) on the library's book streams, under chapter 3's movement rule."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import lifelong, tasks
from qlmujoco.fleet.bound import lower_bound
from qlmujoco.fleet.layout import parse_library

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def small():
    return parse_library(SMALL)


def test_the_library_graph_is_the_move_graph(small):
    g = lifelong.library_graph(small)
    for u in range(small.n_nodes):
        moves = {int(v) for v in small.next_node[u, :4] if v >= 0}
        assert {int(v) for v in g.neighbors[u] if v >= 0} == moves  # channel rides included


@pytest.mark.parametrize("planner", ["pibt", "lacam"])
def test_one_robot_drives_the_lower_bound(small, planner):
    """Alone, a robot on shortest paths serves the stream in exactly the bound's steps."""
    for task in tasks.evaluation_tasks(small, 1, 4, 5, seed=2):
        run, stats = lifelong.run_lifelong(small, task, 1, planner, seed=0, time_limit_s=5.0)
        assert run.success and run.total_steps == lower_bound(small, task)
        assert stats.timeouts == 0 and stats.steps == run.makespan


def test_lacam_serves_two_robots_validly(small):
    for k, task in enumerate(tasks.evaluation_tasks(small, 2, 3, 4, seed=0)):
        run, stats = lifelong.run_lifelong(small, task, 2, "lacam", seed=k, time_limit_s=5.0)
        assert run.success, run.failure  # run_from_positions replayed it under the index follow rule
        assert run.total_steps >= lower_bound(small, task)
        assert stats.resets >= 1  # a robot left and the planner went on with the other


def test_pibt_under_the_lower_index_rule_can_deadlock(small):
    """Robot 0 carries to b, where robot 1 has just delivered and now heads for the bay through
    the node robot 0 stands on: robot 0 may not follow robot 1 (a higher index), robot 1 prefers
    staying to the longer way round, and PIBT never pushes it: both wait until the step cap."""
    task = tasks.evaluation_tasks(small, 2, 1, 4, seed=0)[0]
    run, _ = lifelong.run_lifelong(small, task, 2, "pibt", seed=1, max_steps=40)
    assert not run.success and run.failure.startswith("step cap")
    assert np.all(run.positions[-10:] == run.positions[-1])  # frozen


def test_a_bad_planner_name_is_refused(small):
    task = tasks.evaluation_tasks(small, 1, 1, 2, seed=0)[0]
    with pytest.raises(ValueError, match="planner must be one of .*'ql_fleet_escape'"):
        lifelong.run_lifelong(small, task, 1, "astar")


# ----------------------------------------------------------------------------------------------
# The learned floor-state planners (qlmujoco.warehouse.ql_shared, ql_fleet) on the library


@pytest.fixture(scope="module")
def library():
    from qlmujoco.fleet.layout import load_library

    return load_library("library_2floor")


def _violations_lower(library, run):
    """Every violation of the run's transitions among the robots still on the floor, checked by the
    validator (written apart from the planners) under chapter 3's follow rule."""
    from qlmujoco.mapf.validator import check_transition

    graph = lifelong.library_graph(library)
    out = []
    for t in range(run.positions.shape[0] - 1):
        on = run.stages[t] != tasks.DONE  # a robot that left occupies nothing
        out += check_transition(graph, "grid4", run.positions[t, on], None, run.positions[t + 1, on], None,
                                step=t, follow="lower")
    return out


def test_a_learned_floor_state_planner_serves_the_library_validly(library, tmp_path, monkeypatch):
    """ql_shared_escape on two seeded streams of 3 robots: every run finishes, every step is valid
    under follow="lower", and a reset (a robot left, fewer robots) keeps the table: one table load
    per run, of the training seed, not of the reset's seed."""
    from qlmujoco.warehouse import ql_shared

    monkeypatch.chdir(tmp_path)  # the table cache (results/ql_shared) goes here
    loads = []
    real = ql_shared.QLSharedPlanner._load
    monkeypatch.setattr(ql_shared.QLSharedPlanner, "_load", lambda self, g, s: loads.append(s) or real(self, g, s))
    for k, task in enumerate(tasks.evaluation_tasks(library, 3, 2, 10, seed=0)):
        run, stats = lifelong.run_lifelong(library, task, 3, "ql_shared_escape", seed=10 + k, train_seed=1)
        assert run.success, run.failure  # run_from_positions replayed it under the index follow rule
        assert run.books_delivered == 10 and run.total_steps >= lower_bound(library, task)
        assert stats.resets >= 1  # a robot left and the planner went on with fewer
        assert _violations_lower(library, run) == []
    assert loads == [1, 1]


def test_the_table_is_the_training_seeds(library, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rec = lifelong.table_record(library, "ql_shared", 2)
    assert rec["training_seed"] == 2 and rec["n_stored_states"] == 106 * 107  # one block: node x (goal + far key)
    plans = [lifelong.make_planner("ql_shared", s) for s in (0, 2)]
    for p in plans:
        p.reset(lifelong.library_graph(library), "grid4", 2, 99)
    assert [p.table.meta["seed"] for p in plans] == [0, 2]
    assert not np.array_equal(plans[0].table.q, plans[1].table.q)


def test_a_lifelong_job_record_names_its_training_seed(small, tmp_path, monkeypatch):
    from qlmujoco.studies import library_multiagent_jobs as jobs

    monkeypatch.chdir(tmp_path)
    task = {"kind": "planned", "method": "ql_shared_escape", "seed": 3, "robots": 2, "first_run": 0, "n_runs": 2,
            "runs": 2, "books": 4, "handover": "ours", "library_text": SMALL, "library_name": "small",
            "cbs_nodes": None, "follow": "index"}
    rec = jobs.job(task)
    n = small.n_nodes  # one block: node x (goal + far key) stored states, float32 x 5 actions
    assert rec["table"]["training_seed"] == 3 and rec["table"]["table_bytes"] == n * (n + 1) * 5 * 4
    assert len(rec["escapes"]) == 2 and len(rec["success"]) == 2


def test_an_unknown_lifelong_name_is_one_line(tmp_path, capsys):
    from qlmujoco.studies import library_multiagent

    with pytest.raises(SystemExit) as exit_:
        library_multiagent.main(["--centralized", "ql_table", "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--centralized" in err[0] and "ql_fleet_escape" in err[0], err
    assert not (tmp_path / "out").exists()
