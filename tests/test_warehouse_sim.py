"""The MuJoCo window of a lifelong warehouse run: two Pioneers in a corridor, the trajectory the
lifelong simulator keeps, the caption's task count, and the study's window options."""

import json

import numpy as np
import pytest

from qlmujoco.control import SPEED
from qlmujoco.mapf.validator import check_transition
from qlmujoco.scene import SWEEP_RADIUS
from qlmujoco.studies import commands
from qlmujoco.studies.warehouse_study import parse_args
from qlmujoco.warehouse.lifelong import run_lifelong
from qlmujoco.warehouse.planners import make_planner
from qlmujoco.warehouse.problems import load_problem
from qlmujoco.warehouse.sim import step_seconds, simulate_window, tasks_after_moves
from warehouse_helpers import study_refused


def test_two_pioneers_in_a_corridor_the_first_slowed():
    free = np.ones((1, 6), dtype=bool)
    plan = np.array([[1, 0], [2, 1], [3, 2], [4, 3]])  # robot 1 follows robot 0 every step
    step = step_seconds()
    assert 0.6 / SPEED <= step < 0.6 / SPEED + 1.0  # one cell at 0.12 m/s, plus the firmware's ramps
    adg = simulate_window(free, plan, speed_factors=[0.4, 1.0])
    assert adg["success"] and adg["robot_contacts"] == 0 and adg["obstacle_contacts"] == 0
    assert adg["min_robot_gap_m"] >= 2 * SWEEP_RADIUS  # each can turn in place without touching the other
    assert adg["adg_wait_s"][0] == 0 and adg["adg_wait_s"][1] > 10  # the follower waited
    lead, follow = adg["delay_steps_per_robot"]
    # the leader drives 3 cells at 0.4 x 0.12 m/s: about 3 x 12.5 s; the follower's last cell, a
    # straight one from rest, starts as the leader's ends and lasts one plan step
    assert lead == pytest.approx(3 * 0.6 / (0.4 * SPEED) / step - 3, abs=0.5)
    assert follow == pytest.approx(lead + 1, abs=0.1)  # within a tenth of a step (where it stopped)
    assert adg["delay_steps"] == pytest.approx(follow)
    # by the plan's clock the follower drives into the slowed leader
    clock = simulate_window(free, plan, speed_factors=[0.4, 1.0], schedule="clock")
    assert clock["robot_contacts"] > 0 and clock["min_robot_gap_m"] < 2 * SWEEP_RADIUS


def test_the_kept_trajectory_is_the_runs():
    problem = load_problem("wh_12x14_s0")
    kept = run_lifelong(problem, make_planner("pibt"), robots=6, steps=40, action_model="grid4", record=True)
    plain = run_lifelong(problem, make_planner("pibt"), robots=6, steps=40, action_model="grid4")
    assert plain.positions is None and plain.goals is None
    for field in ("tasks_finished", "errands_finished", "waits", "livelocks", "valid", "steps_run"):
        assert getattr(kept, field) == getattr(plain, field)
    assert np.array_equal(kept.visits, plain.visits)
    pos, done = kept.positions, kept.tasks_done
    assert pos.shape == (41, 6) and done.shape == (41, 6) and kept.goals.shape == (40, 6) and kept.headings is None
    assert np.array_equal(pos[0], problem.robots(6))
    assert np.array_equal(np.bincount(pos[1:].ravel(), minlength=problem.n_nodes), kept.visits)
    graph = problem.graph()
    for t in range(40):
        assert not check_transition(graph, "grid4", pos[t], None, pos[t + 1], None, step=t, follow=problem.follow)
    assert done[0].sum() == 0 and done[-1].sum() == kept.tasks_finished and np.all(np.diff(done, axis=0) >= 0)
    per_step = np.diff(done.sum(axis=1))
    assert np.array_equal(np.flatnonzero(per_step), np.unique(kept.finished_at))
    t, i = np.nonzero(np.diff(done, axis=0))
    assert kept.tasks_finished > 0 and np.all(kept.goals[t, i] == pos[t + 1, i])  # finished on its goal


def test_tasks_after_moves_by_hand():
    # one robot: moves at steps 0 and 3; tasks finished at time 1 (on arrival) and 3 (waiting)
    plan = np.array([[0], [1], [1], [1], [2]])
    done = np.array([[0], [1], [1], [2], [2]])
    assert tasks_after_moves(plan, done)[0].tolist() == [0, 2, 2]


def test_bad_window_options_are_one_line_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    a_file = tmp_path / "file"
    a_file.write_text("")
    small = ["--problem", "warehouse_small_10", "--robots", "5", "10", "--steps", "50"]
    cases = [
        (small + ["--sim-robots", "5"], "--sim-robots needs --simulate"),
        (small + ["--video", str(tmp_path / "v.mp4")], "--video needs --simulate"),
        (small + ["--simulate", "--sim-robots", "11"], "--sim-robots 11: more than the study's largest fleet (--robots up to 10)"),
        (small + ["--simulate", "--sim-steps", "51"], "--sim-steps 51: longer than the study's runs (--steps 50)"),
        (small + ["--simulate", "--sim-steps", "0"], "--sim-steps must be at least 1, got 0"),
        (small + ["--simulate", "--sim-schedule", "late"], "--sim-schedule"),
        (small + ["--simulate", "--video", str(tmp_path / "v.avi")], f"--video {tmp_path / 'v.avi'}: the video is an MP4"),
        (small + ["--simulate", "--video", str(tmp_path)], "is a folder"),
        (small + ["--simulate", "--video", str(a_file / "v.mp4")], "is a file, not a folder"),
        (["--problem", "library", "--robots", "5", "--simulate"], "--simulate: library is not a grid"),
    ]
    for argv, says in cases:
        study_refused(capsys, argv + ["--out", str(out)], says)
    assert not out.exists()
    args = parse_args(small + ["--simulate", "--sim-robots", "10", "--sim-steps", "50", "--out", str(out)])
    assert (args.sim_robots, args.sim_steps, args.sim_schedule) == (10, 50, "adg")  # the limits themselves pass
    args = parse_args(small + ["--simulate", "--out", str(out)])
    assert (args.sim_robots, args.sim_steps) == (10, 50)  # defaults 20 and 200 cut to the study's


def test_the_study_records_its_window(tmp_path):
    out = tmp_path / "out"
    commands.run("warehouse_study", ["--problem", "wh_12x14_s0", "--robots", "2", "--methods", "pibt", "--steps", "6",
                                     "--seeds", "1", "--jobs", "1", "--simulate", "--out", str(out)])
    rec = json.loads((out / "summary.json").read_text())["sim_records"][0]
    assert (rec["sim_robots"], rec["sim_steps"], rec["robot_contacts"]) == (2, 6, 0)
    assert rec["action_model"] == "grid4" and rec["robots"] == 2 and rec["steps"] == 6
    assert rec["delay_steps"] == pytest.approx(rec["time_s"] / rec["step_s"] - 6)
    assert json.loads((out / "sim.json").read_text())["sim_records"] == [rec]
