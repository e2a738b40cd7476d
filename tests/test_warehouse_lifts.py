"""Lifts as resources in the lifelong simulator (`qlmujoco.warehouse.lifts`), against hand counts.

The two-floor test graph: floor 0 is the path 0 - 1 - 2, floor 1 the path 3 - 4 - 5, and one lift
joins landing 2 (floor 0) to landing 3 (floor 1); its seat is node 6. Default times (3 s call, 4 s
doors, 8 s travel, 5 s steps): hand timings in each test.
"""

import json

import numpy as np
import pytest
from warehouse_helpers import AlonePlanner, study_refused

from qlmujoco.fleet.lifts import LiftTimes
from qlmujoco.mapf.graph import graph_from_adjacency
from qlmujoco.mapf.lacam import LaCAMPlanner
from qlmujoco.mapf.pibt import PIBTPlanner
from qlmujoco.warehouse.lifelong import run_lifelong
from qlmujoco.warehouse.lifts import LiftBank, ride_steps_from_idle
from qlmujoco.warehouse.problem import Problem, ProblemError
from qlmujoco.warehouse.problems import load_problem

ADJACENCY = [[1], [0, 2], [1, 3], [2, 4], [3, 5], [4]]
SEAT = 6


def two_floors(starts, tasks, extra_channels=True):
    extra = {"channels": [[2, 3]]} if extra_channels else {}
    return Problem(name="two_floors", source="test", format="ours", height=0, width=0, free=np.ones(6, dtype=bool),
                   letters=(), starts=np.array(starts, dtype=np.int32), team_size=len(starts),
                   tasks=tuple((t,) for t in tasks), reveal=1.0, assignment="roundrobin", action_model="grid4",
                   adjacency=np.array([r + [-1] * (4 - len(r)) for r in ADJACENCY], dtype=np.int32), extra=extra)


def run(problem, steps, lifts=LiftTimes(), planner=None):
    # no time limit: a first call that compiles a kernel must not time out and make the robot wait
    return run_lifelong(problem, planner or AlonePlanner(), steps=steps, lifts=lifts, record=True, bound=False,
                        time_limit_s=1e9)


def test_one_ride_from_an_idle_car_by_hand():
    # robot 0 from 0 to 5: on landing 2 at time 2 (10 s), where it calls; doors open at 13 s, it
    # boards at its next turn, step 3 (15 s); the doors close at 17 s, the car arrives at 25 s, the
    # rider may leave at 29 s: step 6 (30 s). On 3 from time 7, on 5 at time 9.
    r = run(two_floors([0], [5]), 9)  # the task is done at the end of step 8
    where = r.positions[:, 0].tolist()
    assert where[:10] == [0, 1, 2, 2, SEAT, SEAT, SEAT, 3, 4, 5]
    assert ride_steps_from_idle(LiftTimes()) == 5 == 7 - 2
    rec = r.record()
    assert rec["lifts"] == "resource" and rec["lift_rides"] == 1 and rec["lift_ride_steps_mean"] == 5
    assert rec["lift_queue_steps"] == 1 and rec["lift_car_steps"] == 3  # after step 2 queued, after 3, 4, 5 in the car
    assert r.tasks_finished == 1 and r.valid
    assert r.waits == 0  # queued and riding steps are not waits; on the floor it always moved


@pytest.mark.parametrize("steps, tasks", [(35, 3), (36, 4)])
def test_bound_counts_each_ride_at_its_least_time_and_one_robot_reaches_it(steps, tasks):
    # each leg: 2 moves, the ride (5 steps from the landing, the car always on the robot's floor),
    # 2 moves: 9 steps a task
    r = run_lifelong(two_floors([0], [5, 0]), AlonePlanner(), steps=steps, lifts=LiftTimes(), time_limit_s=1e9)
    assert r.tasks_finished == r.upper_bound == tasks and "least time" in r.bound_rule


@pytest.mark.parametrize("times, steps", [
    (LiftTimes(), 5),                    # boards at 5 s; doors closed 7 s; leaves 19 s: step 4, on the landing at 5
    (LiftTimes(1.5, 2.0, 4.0), 4),       # boards at 5 s (its turn; doors open since 1.5 s): leaves at 5 + 4 + 2 = 11 s: step 3
    (LiftTimes(0.0, 0.0, 0.0), 1),       # all in the step of the call
    (LiftTimes(6.0, 8.0, 16.0), 9),      # boards 10 s; closed 14 s; leaves 38 s: step 8
])
def test_a_lone_ride_takes_the_least_time_by_hand(times, steps):
    assert ride_steps_from_idle(times) == steps
    r = run(two_floors([2], [5]), 12, times)  # on the landing at the start: it calls at step 0
    assert r.record()["lift_ride_steps_mean"] == steps and r.positions[steps, 0] == 3
    assert (r.positions[1:steps, 0] != 3).all()


def test_the_car_comes_from_the_other_floor_by_hand():
    # robot on floor 1 at 5, to 0: on landing 3 at time 2 (10 s); the car idles at floor 0, so the
    # doors open at 10 + 3 + 8 = 21 s, boarding at step 5 (25 s), doors closed 25 s, arrival 33 s,
    # leaving at 37 s: step 8 (40 s). On 2 from time 9.
    r = run(two_floors([5], [0]), 12)
    assert r.positions[:12, 0].tolist() == [5, 4, 3, 3, 3, 3, SEAT, SEAT, SEAT, 2, 1, 0]


def test_zero_times_ride_in_one_step_as_teleportation():
    zero = LiftTimes(0.0, 0.0, 0.0)
    p = two_floors([0], [5, 0])
    lift, teleport = run(p, 30, zero), run(p, 30, None)
    assert lift.positions.tolist() == teleport.positions.tolist()
    assert lift.tasks_finished == teleport.tasks_finished == 6  # 5 moves each way (the ride one of them), 30 steps
    assert lift.record()["lift_ride_steps_mean"] == 1 and teleport.record()["lifts"] == "teleport"


def test_two_robots_calling_from_both_landings_one_waits_and_they_swap():
    # both call at step 0 (0 s); robot 0's call is the older (index order), the car is at floor 0:
    # doors at 3 s, robot 0 boards at step 1 (5 s), doors closed 7 s, floor 1 at 15 s, leaves at
    # 19 s: step 4 (20 s), as robot 1 (queued on landing 3 all along) boards; the car leaves at
    # 20 s, floor 0 at 28 s, robot 1 leaves at 32 s: step 7 (35 s).
    r = run(two_floors([2, 3], [5, 0]), 10)
    p0, p1 = r.positions[:, 0].tolist(), r.positions[:, 1].tolist()
    assert p0[:8] == [2, 2, SEAT, SEAT, SEAT, 3, 4, 5]
    assert p1[:9] == [3, 3, 3, 3, 3, SEAT, SEAT, SEAT, 2]
    assert ((r.positions == SEAT).sum(axis=1) <= 1).all()  # never two in a car of one seat
    assert r.valid and r.record()["lift_rides"] == 2


def test_a_rider_waits_in_the_car_while_its_landing_is_taken():
    # robot 1 stands on landing 3 with its goal there (it never calls): robot 0 arrives at 29 s
    # but cannot leave; the car keeps it
    r = run(two_floors([0, 3], [5, 3]), 20)
    assert (r.positions[7:, 0] == SEAT).all() and (r.positions[:, 1] == 3).all()
    assert r.record()["lift_rides"] == 0
    assert r.waits == 20  # robot 1 holds a task and stands still every step; robot 0's lift steps are not waits


def test_stopped_behind_a_parked_robot_by_hand():
    # robot 0 queued on landing 2; robot 1 on 1 planned onto 2, robot 2 on 0 planned onto 1: both
    # must stay (two stops); a planned move onto a node that is vacated stands
    bank = LiftBank(two_floors([2, 1, 0], [5, 5, 5]), LiftTimes(), 3)
    bank.call(np.array([2, 1, 0]), np.array([5, 5, 5]), 0)
    assert bank.parked().tolist() == [True, False, False]
    made = bank.execute(np.array([2, 1, 0]), np.array([3, 2, 1]), 0)
    assert made.tolist() == [2, 1, 0] and bank.stops == 2
    free = LiftBank(two_floors([4, 1, 0], [5, 5, 5]), LiftTimes(), 3)
    assert free.execute(np.array([4, 1, 0]), np.array([5, 2, 1]), 0).tolist() == [5, 2, 1] and free.stops == 0


def test_the_planner_sees_parked_robots_at_their_goals_and_riders_bound_for_their_landing():
    bank = LiftBank(two_floors([2, 0], [5, 5]), LiftTimes(0.0, 0.0, 0.0), 2)
    pos = np.array([2, 0], dtype=np.int32)
    bank.call(pos, np.array([5, 5]), 0)
    assert bank.planner_goals(pos, np.array([5, 5])).tolist() == [2, 5]
    bank.cars[0].advance(0.0)
    bank._event(0, 0.0, pos, {2: 0, 0: 1}, 0)  # boards at once (zero times)
    assert pos.tolist() == [SEAT, 0] and bank.where[0] == ("car", 0)
    assert bank.task_positions(pos).tolist() == [3, 0]  # its exit landing, a node of the problem's graph


def test_a_planned_ride_is_a_call():
    bank = LiftBank(two_floors([2], [1]), LiftTimes(), 1)
    bank.call(np.array([2]), np.array([1]), 0)  # its goal is on its own floor: no call
    assert not bank.parked()[0]
    assert bank.execute(np.array([2]), np.array([3]), 4).tolist() == [2]
    assert bank.where[0] == ("queue", 0, 0) and bank.called_at[0] == 4


def test_a_robot_passing_a_landing_does_not_call():
    bank = LiftBank(two_floors([2], [0]), LiftTimes(), 1)
    bank.call(np.array([2]), np.array([0]), 0)
    assert bank.where == [None]


@pytest.mark.parametrize("planner", [lambda: PIBTPlanner(tiebreak="index"), LaCAMPlanner])
def test_parked_robots_are_held_and_never_pushed(planner):
    # a line 0 - 1 - 2 - 3 with a side cell 4 off 2; robot 0 on 2 is parked (its goal is 2), robot 1
    # on 1 goes to 3. With the mask robot 0 stays and robot 1 cannot enter its node.
    graph = graph_from_adjacency([[1], [0, 2], [1, 3, 4], [2], [2]])
    p = planner()
    p.reset(graph, "grid4", 2, 0)
    held, _ = p.step(np.array([2, 1]), None, np.array([2, 3]), 1.0, parked=np.array([True, False]))
    assert held[0] == 2 and held[1] != 2


def test_pibt_pushes_the_same_robot_without_the_mask():
    graph = graph_from_adjacency([[1], [0, 2], [1, 3, 4], [2], [2]])
    p = PIBTPlanner(tiebreak="index")  # robot 1 decides first and pushes robot 0 off its goal
    p.reset(graph, "grid4", 2, 0)
    pushed, _ = p.step(np.array([2, 1]), None, np.array([2, 3]), 1.0)
    assert pushed[1] == 2 and pushed[0] in (3, 4)


def test_library_with_lifts_runs_valid_and_records_its_lifts():
    p = load_problem("library")
    r = run_lifelong(p, PIBTPlanner(), robots=6, steps=150, seed=0, lifts=LiftTimes(), time_limit_s=1e9)
    rec = r.record()
    assert r.valid and rec["lifts"] == "resource" and rec["lift_rides"] > 0
    assert rec["lift_ride_steps_mean"] >= ride_steps_from_idle(LiftTimes())
    assert r.visits.shape == (p.n_nodes,)  # seats are not counted as floor cells
    assert run_lifelong(p, PIBTPlanner(), robots=2, steps=5).record()["lifts"] == "teleport"
    assert "lifts" not in run_lifelong(load_problem("wh_12x12_s0"), PIBTPlanner(), robots=2, steps=5).record()


def test_a_planner_that_does_not_know_the_lifts_is_kept_legal_by_the_stops():
    # prioritized planning is not told who is parked (no takes_parked); it plans from the goals it is
    # given, and whatever it plans for a parked robot, or into one's node, the simulator's stops
    # undo (by hand: test_stopped_behind_a_parked_robot_by_hand); every step made is validated
    from qlmujoco.warehouse.planners import make_planner

    p = load_problem("library")
    r = run_lifelong(p, make_planner("prioritized"), robots=6, steps=120, seed=0, lifts=LiftTimes(), time_limit_s=1e9)
    rec = r.record()
    assert not getattr(make_planner("prioritized"), "takes_parked", False)
    assert r.valid and rec["lift_rides"] > 0 and r.tasks_finished > 0


def test_lifts_on_a_problem_without_them_or_with_rotation_are_refused():
    with pytest.raises(ProblemError, match="--lifts resource: two_floors has no lifts"):
        run(two_floors([0], [5], extra_channels=False), 3)
    with pytest.raises(ValueError, match="grid4"):
        run_lifelong(load_problem("wh_12x12_s0"), PIBTPlanner(), robots=2, steps=3, lifts=LiftTimes())


def test_study_lift_options_refused_in_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    lib = ["--problem", "library", "--robots", "3", "--methods", "pibt"]
    cases = [
        (["--problem", "warehouse_small_10", "--robots", "3", "--lifts", "resource"],
         "--lifts resource: --problem warehouse_small_10 has no lifts"),
        (lib + ["--lift-travel-s", "4"], "--lift-travel-s applies to --lifts resource only"),
        (lib + ["--lifts", "resource", "--lift-capacity", "0"], "--lift-capacity must be at least 1, got 0"),
        (lib + ["--lifts", "resource", "--lift-door-s", "-1"], "--lift-door-s"),
        (lib + ["--lifts", "resource", "--lift-call-s", "nan"], "--lift-call-s"),
        (["--problem", "library", "--robots", "3", "--methods", "ql_shared", "--action-model", "grid4", "--lifts",
          "resource"], "--methods ql_shared: a learned table is trained without the lift cars"),
        (lib + ["--lifts", "resource", "--simulate"], "the MuJoCo window (--simulate) drives no lift cars"),
    ]
    for argv, says in cases:
        study_refused(capsys, argv + ["--out", str(out)], says)
    assert not out.exists()


def test_study_records_carry_the_lifts(tmp_path):
    from qlmujoco.studies import commands

    out = tmp_path / "lifts"
    commands.run("warehouse_study", ["--problem", "library", "--robots", "2", "--methods", "pibt", "--steps", "60",
                                     "--seeds", "1", "--lifts", "resource", "--lift-travel-s", "16", "--jobs", "1",
                                     "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    rec = summary["records"][0]
    assert rec["lifts"] == "resource" and rec["lift_times"]["travel_s"] == 16 and summary["meta"]["lifts"] == "resource"
    assert rec["lift_rides"] >= 1 and summary["aggregates"][0]["lift_rides"]["mean"] == rec["lift_rides"]
    # 3 + 2 x 4 + 16 = 27 s from the call: 1 + ceil(27 / 5) = 7 steps a ride at least
    assert rec["lift_ride_steps_mean"] >= 7
