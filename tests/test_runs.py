"""Runs at scale: run keys, the store, resume, independence of the worker count, crash records, Ray."""

import json
import math

import pytest

from qlmujoco import Pose, RewardWeights, parse_map
from qlmujoco import batch
from qlmujoco.runs import Planning, make_spec, read_store, run_specs
from qlmujoco.store import keep_only
from qlmujoco.studies.grid_sim import sample_starts, summarize_sim

# Two targets, one obstacle: paths of a few cells, a fraction of a second to simulate each.
TINY = parse_map("1...\n.#..\n...2\n", name="tiny_runs")
WEIGHTS = RewardWeights.preset("lars2023")
STARTS = [Pose(0, 3, 2), Pose(2, 0, 0), Pose(1, 2, 1)]


def specs(controllers=("vector_field",), planners=("dijkstra", "astar", "optimal", "ql")):
    return [make_spec(TINY, p, c, s, WEIGHTS, episodes=3000, seed=1)
            for p in planners for c in controllers for s in STARTS]


def run(spec_list, store, **kw):
    totals = []
    records = run_specs(spec_list, store, planning=Planning([TINY]), progress=lambda done, total: totals.append(total),
                        quiet=True, **kw)
    return records, (totals[0] if totals else 0)


def test_key_hashes_every_input():
    base = make_spec(TINY, "optimal", "vector_field", STARTS[0], WEIGHTS)
    assert base.key == make_spec(TINY, "optimal", "vector_field", STARTS[0], WEIGHTS).key
    others = [
        make_spec(TINY, "dijkstra", "vector_field", STARTS[0], WEIGHTS),
        make_spec(TINY, "optimal", "waypoint", STARTS[0], WEIGHTS),
        make_spec(TINY, "optimal", "vector_field", STARTS[1], WEIGHTS),
        make_spec(TINY, "optimal", "vector_field", STARTS[0], RewardWeights(turn=-2.0)),
        make_spec(TINY, "optimal", "vector_field", STARTS[0], WEIGHTS, seed=3),
        make_spec(TINY, "optimal", "vector_field", STARTS[0], WEIGHTS, params={"friction": {"x": 1.0}}),
        make_spec(parse_map("1...\n....\n...2\n", name="tiny_runs"), "optimal", "vector_field", STARTS[0], WEIGHTS),
    ]
    assert len({base.key} | {o.key for o in others}) == len(others) + 1


def test_jobs_do_not_change_results_and_resume_runs_only_what_is_missing(tmp_path):
    todo = specs(("vector_field", "waypoint"))
    one, sims_one = run(todo, tmp_path / "one.jsonl", jobs=1)
    two, _ = run(todo, tmp_path / "two.jsonl", jobs=2)
    assert one == two
    assert [r["key"] for r in one] == [s.key for s in todo]
    assert all(r["success"] for r in one), [r["failure"] for r in one if not r["success"]]
    # Identical paths (Dijkstra and A* agree here) are driven once and give identical records.
    assert sims_one < len(todo)
    # Interrupted: a third of the runs on disk, then a line cut off mid-write.
    store = tmp_path / "resumed.jsonl"
    first, _ = run(todo[: len(todo) // 3], store, jobs=1)
    with open(store, "a") as f:
        f.write('{"key": "' + todo[-1].key + '", "success": tr')
    resumed, sims_resumed = run(todo, store, jobs=2, resume=True)
    assert resumed == one
    assert 0 < sims_resumed < sims_one
    lines = store.read_text().splitlines()
    assert len(lines) == len(todo) and all(json.loads(line) for line in lines)
    # Resuming a finished study runs nothing.
    again, sims_again = run(todo, store, jobs=1, resume=True)
    assert again == one and sims_again == 0
    # Without --resume nothing stored is reused, and nothing stored is lost until the study keeps
    # only its own records.
    fresh, sims_fresh = run(todo[:2], store, jobs=1)
    assert sims_fresh == 2 and fresh == one[:2]
    assert len(read_store(store)) == len(todo)
    keep_only(store, [r["key"] for r in fresh])
    assert list(read_store(store)) == [s.key for s in todo[:2]]


def test_a_crashing_run_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    real = batch._simulate

    def flaky(grid_map, path, controller, params):
        if path.start == STARTS[1]:
            raise RuntimeError("boom")
        return real(grid_map, path, controller, params)

    monkeypatch.setattr(batch, "_simulate", flaky)
    records, _ = run(specs(planners=("optimal",)), tmp_path / "s.jsonl", jobs=1)
    crashed = [r for r in records if r["crashed"]]
    assert [(r["row"], r["col"]) for r in crashed] == [(2, 0)]
    assert crashed[0]["failure"] == "crash: RuntimeError: boom" and not crashed[0]["success"]
    assert math.isnan(crashed[0]["battery_energy_j"])
    assert sum(r["success"] for r in records) == 2


def test_a_failed_plan_is_a_failed_run_and_is_not_driven(tmp_path):
    cut = parse_map("1.#.\n..#.\n.2#.\n", name="cut_runs")
    spec = make_spec(cut, "dijkstra", "vector_field", Pose(0, 3, 0), WEIGHTS)
    (rec,) = run_specs([spec], tmp_path / "s.jsonl", planning=Planning([cut]), quiet=True)
    assert not rec["planned_ok"] and not rec["success"] and not rec["crashed"]
    assert rec["failure"].startswith("plan failed: ")
    assert math.isnan(rec["time_s"])


def test_ray_backend_gives_the_process_pool_results(tmp_path):
    pytest.importorskip("ray")
    todo = specs(planners=("dijkstra", "optimal"))
    pool, _ = run(todo, tmp_path / "pool.jsonl", jobs=2)
    on_ray, _ = run(todo, tmp_path / "ray.jsonl", jobs=2, backend="ray")
    assert on_ray == pool


def test_summaries_never_average_failed_runs():
    rows = [
        {"planner": "ql", "success": True, "time_s": 10.0, "effort_rad": 1.0, "mechanical_energy_j": 2.0,
         "battery_energy_j": 30.0, "tracking_rms_m": 0.01},
        {"planner": "ql", "success": False, "time_s": 0.0, "effort_rad": 9.0, "mechanical_energy_j": 9.0,
         "battery_energy_j": 0.0, "tracking_rms_m": 0.5},
        {"planner": "ql", "success": True, "time_s": 20.0, "effort_rad": 3.0, "mechanical_energy_j": 4.0,
         "battery_energy_j": 50.0, "tracking_rms_m": 0.03},
        {"planner": "bfs", "success": False, "time_s": math.nan, "effort_rad": math.nan,
         "mechanical_energy_j": math.nan, "battery_energy_j": math.nan, "tracking_rms_m": math.nan},
    ]
    ql = summarize_sim(rows, "ql")
    assert (ql["sim_runs"], ql["sim_runs_ok"]) == (3, 2)
    assert ql["sim_success_rate"] == pytest.approx(2 / 3)
    assert (ql["sim_time_s"], ql["battery_energy_j"], ql["tracking_rms_m"]) == pytest.approx((15.0, 40.0, 0.02))
    bfs = summarize_sim(rows, "bfs")
    assert bfs["sim_runs_ok"] == 0 and bfs["sim_success_rate"] == 0 and math.isnan(bfs["sim_time_s"])
    assert summarize_sim(rows, "astar")["sim_runs"] == 0


def test_asking_for_more_starts_than_there_are_says_so(capsys):
    starts = list(range(10))
    assert sample_starts(starts, 100000, 0) == starts
    assert "100000 is more than the 10 start poses" in capsys.readouterr().err
    a, b = sample_starts(starts, 4, 7), sample_starts(starts, 4, 7)
    assert a == b and len(set(a)) == 4 and a == sorted(a)


def test_grid_experiment_simulate_resumes(tmp_path, capsys):
    from qlmujoco.studies.grid_study import main

    out = tmp_path / "map1"
    argv = ["--seeds", "1", "--episodes", "3000", "--repeats", "1", "--simulate", "--starts", "2", "--jobs", "1",
            "--out", str(out)]
    first = main(argv, map_name="lars_map1")
    table = (out / "sim_per_start.csv").read_text()
    capsys.readouterr()
    again = main(argv + ["--resume"], map_name="lars_map1")
    assert "resume: 10 runs on disk" in capsys.readouterr().err
    assert (out / "sim_per_start.csv").read_text() == table
    sim = ("sim_runs", "sim_runs_ok", "sim_time_s", "battery_energy_j")
    assert [[r[k] for k in sim] for r in first["planners"]] == [[r[k] for k in sim] for r in again["planners"]]
    assert all(r["sim_runs"] == 2 for r in first["planners"])


def test_a_stored_run_whose_energy_was_changed_is_simulated_again(tmp_path, capsys):
    store = tmp_path / "s.jsonl"
    todo = specs(planners=("dijkstra",))[:2]
    fresh, _ = run(todo, store, jobs=1)
    lines = store.read_text().splitlines(keepends=True)
    rec = json.loads(lines[0])
    rec["battery_energy_j"] *= 36  # edited by hand; the digest no longer matches
    lines[0] = json.dumps(rec) + "\n"
    store.write_text("".join(lines))
    again, simulated = run(todo, store, jobs=1, resume=True)
    assert simulated == 1 and again == fresh
    assert "1 stored line cannot be used" in capsys.readouterr().err
