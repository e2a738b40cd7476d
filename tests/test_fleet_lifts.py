"""Lifts as resources (`qlmujoco.fleet.lifts`): two calls at once with every time counted by hand,
the blackout and the held exit landing, zero-time lifts against the compiled executor, and the
study's bad lift options (one line, exit 2)."""

import math

import numpy as np
import pytest

from qlmujoco.fleet import executor, lifts
from qlmujoco.fleet.codes import N_ACTIONS, N_BITS, WAIT
from qlmujoco.fleet.layout import load_library
from qlmujoco.fleet.tasks import Books, Task, evaluation_tasks
from qlmujoco.studies import library_multiagent as study
from qlmujoco.studies.library_multiagent_jobs import job_list

LIB = load_library("library_2floor")
UP, DOWN = 0, 1
E0, E1 = (int(v) for v in LIB.channel_nodes[0])  # lift 0's landings: floor 0 and floor 1, (8, 2)
CROSS = {E0: int(np.flatnonzero(LIB.next_node[E0, :4] == E1)[0]), E1: int(np.flatnonzero(LIB.next_node[E1, :4] == E0)[0])}
STATES_PER_NODE = len(LIB.bays) * len(LIB.delivery) * 3 * N_BITS


def _table(rules: dict) -> np.ndarray:
    """A Q-table whose greedy action is ``rules[node](bits)`` at the listed nodes, waiting elsewhere."""
    q = np.zeros((LIB.n_nodes * STATES_PER_NODE, N_ACTIONS))
    for node, rule in rules.items():
        for s in range(node * STATES_PER_NODE, (node + 1) * STATES_PER_NODE):
            a = rule(s % N_BITS)
            if a != WAIT:
                q[s, a] = 1.0
    return q


def _task(starts) -> Task:
    k = len(starts)
    return Task(Books(bay=np.zeros(k, dtype=np.int64), delivery=np.zeros(k, dtype=np.int64)),
                np.array(starts, dtype=np.int64))


ALWAYS_RIDE = {E0: lambda bits: CROSS[E0], E1: lambda bits: CROSS[E1]}


def test_the_ride_takes_call_two_doors_and_travel_by_hand():
    """Default times 3 / 4 / 8 s, 5-s steps, car at floor 0: called at step 0 (0 s), doors open
    at 3 s, boards at step 1 (5 s), doors close at 7 s, arrives 15 s, may leave at 19 s: step 4."""
    assert lifts.STEP_S == pytest.approx(5.0)  # 0.6 m cells at 0.12 m/s
    run = lifts.run_policy_lifts(LIB, _table(ALWAYS_RIDE), _task([E0]), max_steps=6)
    assert run.run.positions[:, 0].tolist() == [E0, E0, -1, -1, -1, E1, E1]
    assert run.in_car[:, 0].tolist() == [False, False, True, True, True, False, False]
    # riding up and down for ever: back on floor 0's landing, the car idle there, at step 10 (5 + 5
    # steps), the first repeat of the joint state with the cars in it; none before (a car's
    # countdown is part of the state)
    loop = lifts.run_policy_lifts(LIB, _table(ALWAYS_RIDE), _task([E0]), max_steps=12)
    assert (loop.run.first_livelock, loop.run.livelocks) == (10, 1)


def test_two_robots_calling_at_once_one_waits_no_overlap_in_the_car():
    """Robot 0 on floor 0's landing and robot 1 on floor 1's call in step 0. Robot 0 rides as
    above and leaves at step 4 (20 s) onto floor 1's landing, where robot 1 waits: they swap
    (rule 5), robot 1 boards at 20 s, the car leaves at once (its doors opened at 15 s), arrives
    at 28 s, robot 1 may leave at 32 s: step 7 (35 s)."""
    run = lifts.run_policy_lifts(LIB, _table(ALWAYS_RIDE), _task([E0, E1]), max_steps=8)
    pos = run.run.positions
    assert pos[:, 0].tolist() == [E0, E0, -1, -1, -1, E1, E1, E1, E1]
    assert pos[:, 1].tolist() == [E1, E1, E1, E1, E1, -1, -1, -1, E0]
    assert not (run.in_car[:, 0] & run.in_car[:, 1]).any()  # capacity one: never both inside
    assert run.run.steps_per_robot.tolist() == [8, 8]  # waiting, queued and riding steps count


def test_the_oldest_call_first_and_the_empty_car_travels():
    """Robot 0 calls on floor 1 first (index order), robot 1 on floor 0 in the same step; the car
    idles at floor 0 and goes to robot 0: doors open at 0 + 3 + 8 = 11 s, boards at step 3 (15 s),
    leaves at max(15, 15) = 15 s, arrives 23 s, may leave at 27 s: step 6 (30 s), swapping with
    robot 1, who leaves at 30 + 8 + 4 = 42 s: step 9 (45 s)."""
    run = lifts.run_policy_lifts(LIB, _table(ALWAYS_RIDE), _task([E1, E0]), max_steps=10)
    pos = run.run.positions
    assert pos[:, 0].tolist() == [E1] * 4 + [-1] * 3 + [E0] * 4
    assert pos[:, 1].tolist() == [E0] * 7 + [-1] * 3 + [E1]


def test_capacity_two_takes_a_robot_that_calls_while_the_doors_are_open():
    """Doors held 12 s: robot 0 boards at step 1 (5 s), robot 1 steps onto the landing in step 1
    (it sees no one there: the blackout), calls in step 2 (10 s) and boards: both ride. With
    capacity one it waits for the next trip."""
    x0 = int(LIB.node((0, 7, 2)))
    rules = {**ALWAYS_RIDE, x0: lambda bits: WAIT if bits & (1 << DOWN) else DOWN}
    slow = lifts.LiftTimes(call_s=3.0, door_s=12.0, travel_s=8.0, capacity=2)
    both = lifts.run_policy_lifts(LIB, _table(rules), _task([E0, x0]), slow, max_steps=5)
    assert (both.in_car[3] == [True, True]).all()
    # at 10 s robot 0 waits aboard for the doors (15 s): it may leave at 15 + 8 + 12 = 35 s, 25 s on
    assert both.lift_log[2][0] == ((0,), (), pytest.approx(25.0))
    one = lifts.run_policy_lifts(LIB, _table(rules), _task([E0, x0]), lifts.LiftTimes(3.0, 12.0, 8.0, 1), max_steps=8)
    assert one.in_car[3].tolist() == [True, False] and one.run.positions[3, 1] == E0
    # full, it leaves when its doors close (15 s) though robot 1 waits: arrives 23 s, robot 0 out
    # 12 s later, 35 s: step 7
    assert one.run.positions[7:, 0].tolist() == [-1, E1]


def test_blackout_and_the_held_exit_landing():
    """Robot 0 calls on floor 0 and boards in step 1. Robot 1, above floor 0's landing, moves onto
    it when it sees no one there: in step 1, right after robot 0 boarded (a rider is no
    neighbour). Robot 2, two cells above floor 1's landing, reaches the cell above it in step 0;
    from step 1 that landing is held for robot 0, so robot 2 waits there though the landing is
    empty, until robot 0 stands on it (step 4)."""
    x0, x1, y1 = (int(LIB.node(c)) for c in ((0, 7, 2), (1, 7, 2), (1, 6, 2)))
    go_down = lambda bits: WAIT if bits & (1 << DOWN) else DOWN  # noqa: E731
    rules = {**ALWAYS_RIDE, x0: go_down, x1: go_down, y1: go_down}
    run = lifts.run_policy_lifts(LIB, _table(rules), _task([E0, x0, y1]), max_steps=6)
    pos = run.run.positions
    assert pos[:3, 1].tolist() == [x0, x0, E0]  # enters the landing the step robot 0 boards
    assert pos[:6, 2].tolist() == [y1, x1, x1, x1, x1, x1]  # held: never on E1 while robot 0 rides
    assert pos[5, 0] == E1
    rules[x1] = lambda bits: DOWN  # a robot that drives onto the held landing collides, as onto a robot
    bad = lifts.run_policy_lifts(LIB, _table(rules), _task([E0, x0, y1]), max_steps=6)
    assert bad.run.failure.startswith("collision: robot 2") and bad.run.positions.shape[0] == 3


def test_a_rider_is_no_ones_neighbour_in_the_steps_after_it_boarded():
    """Robot 1 calls on floor 0's landing and boards in step 1, after robot 0 (lower index, above
    the landing) has decided; in step 2 robot 0 sees the landing empty and moves onto it."""
    x0 = int(LIB.node((0, 7, 2)))
    rules = {**ALWAYS_RIDE, x0: lambda bits: WAIT if bits & (1 << DOWN) else DOWN}
    run = lifts.run_policy_lifts(LIB, _table(rules), _task([x0, E0]), max_steps=3)
    assert run.run.positions[:, 0].tolist() == [x0, x0, x0, E0]
    assert run.run.positions[2:, 1].tolist() == [-1, -1]


def test_a_free_car_goes_to_the_oldest_call_when_it_is_free():
    times = lifts.LiftTimes()
    car = lifts.Car((E0, E1), times)
    car.call(5, 1, 0.0)  # first call: floor 1, while the car (at floor 0) is not yet asked
    car.call(6, 0, 0.0)
    car.advance(0.0)
    assert (car.floor, car.open_at) == (1, 0.0 + 3.0 + 8.0)
    busy = lifts.Car((E0, E1), times)
    busy.free_at = 20.0  # idle from 20 s on; a call at 10 s is served from then
    busy.call(7, 0, 10.0)
    busy.advance(20.0)
    assert (busy.floor, busy.open_at) == (0, 23.0)


def _shortest_path_table() -> np.ndarray:
    """Greedy = a shortest move to the stage's goal, never onto a neighbour (bits), else wait."""
    nodes, bays, dps = LIB.n_nodes, len(LIB.bays), len(LIB.delivery)
    dist = LIB.dist.astype(float)
    goal = np.empty((nodes, bays, dps, 3))
    goal[:, :, :, 0] = dist[:, LIB.bay_nodes][:, :, None]
    goal[:, :, :, 1] = dist[:, LIB.delivery_nodes][:, None, :]
    goal[:, :, :, 2] = dist[:, LIB.bay_nodes].min(axis=1)[:, None, None]
    q = np.full((nodes, bays, dps, 3, N_BITS, N_ACTIONS), -1e6)
    bits = np.arange(N_BITS)
    for a in range(4):
        ok = LIB.next_node[:, a] >= 0
        nxt = np.where(ok, LIB.next_node[:, a], 0)
        val = -goal[nxt] - 1.0
        blocked = (bits >> a) & 1
        q[ok, :, :, :, :, a] = (val[ok][..., None] - 1000.0 * blocked)
    q[..., WAIT] = -goal[..., None] - 1.5
    return q.reshape(-1, N_ACTIONS)


def test_zero_time_lifts_are_the_compiled_teleport_on_seeded_streams():
    q = _shortest_path_table()
    rides = 0
    for n in (1, 3, 6):
        for task in evaluation_tasks(LIB, n, 8, 10, 0):
            want = executor.run_policy(LIB, q, task)
            got = lifts.run_policy_lifts(LIB, q, task, lifts.ZERO_TIMES)
            assert np.array_equal(got.run.positions, want.positions)
            assert got.run.steps_per_robot.tolist() == want.steps_per_robot.tolist()
            assert (got.run.success, got.run.livelocks, got.run.books_delivered) == (
                want.success, want.livelocks, want.books_delivered)
            assert got.run.failure.split(":")[0] == want.failure.split(":")[0]
            floors = LIB.cells[want.positions][..., 0]
            rides += int((floors[1:] != floors[:-1]).sum())
    assert rides > 20  # the streams do use the lifts
    slow = lifts.run_policy_lifts(LIB, q, evaluation_tasks(LIB, 1, 1, 10, 0)[0])
    assert slow.run.total_steps > executor.run_policy(LIB, q, evaluation_tasks(LIB, 1, 1, 10, 0)[0]).total_steps
    assert slow.run.success and slow.run.livelocks == 0  # one robot on shortest paths never cycles


@pytest.mark.parametrize("kwargs, word", [
    (dict(call_s=-1.0), "call_s"), (dict(door_s=math.inf), "door_s"), (dict(travel_s=math.nan), "travel_s"),
    (dict(capacity=0), "capacity"), (dict(capacity=1.5), "capacity")])
def test_lift_times_refuse_bad_values(kwargs, word):
    with pytest.raises(ValueError, match=word):
        lifts.LiftTimes(**kwargs)


@pytest.mark.parametrize("argv, words", [
    (["--lifts", "resource", "--no-centralized", "--lift-travel-s", "-1"], "--lift-travel-s"),
    (["--lifts", "resource", "--no-centralized", "--lift-call-s", "inf"], "--lift-call-s"),
    (["--lifts", "resource", "--no-centralized", "--lift-door-s", "nan"], "--lift-door-s"),
    (["--lifts", "resource", "--no-centralized", "--lift-capacity", "0"], "--lift-capacity"),
    (["--lift-travel-s", "4"], "--lift-travel-s applies to --lifts resource"),
    (["--lifts", "teleport", "--lift-capacity", "2"], "--lift-capacity applies to --lifts resource"),
    (["--lifts", "resource"], "--no-centralized"),
])
def test_bad_lift_options_are_one_line_exit_2(capsys, argv, words):
    with pytest.raises(SystemExit) as exc:
        study.parse_args(argv + ["--runs", "1"])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], lines


def test_teleport_jobs_unchanged_and_resource_jobs_carry_the_lift():
    plain = study.parse_args(["--runs", "1", "--robots", "2", "--no-centralized", "--no-plain"])
    assert plain.lift_times is None and all("lifts" not in t for t in job_list(plain))
    res = study.parse_args(["--runs", "1", "--robots", "2", "--no-centralized", "--no-plain", "--lifts", "resource",
                            "--lift-capacity", "2", "--lift-travel-s", "16"])
    assert res.lift_times == lifts.LiftTimes(travel_s=16.0, capacity=2)
    assert all(t["lifts"] == res.lift_times.to_dict() for t in job_list(res))


def test_the_caption_names_each_lifts_riders_and_seconds_left():
    assert lifts.lift_caption((((3,), (), 4.2), ((), (2, 5), 0.0))) == (
        "lift A: robot 3, 4 s left   lift B: empty, robot 2, robot 5 waiting")
    assert lifts.lift_caption((((), (), 0.0),)) == "lift A: free"
    # seconds left of the log, by hand: called at 0 s, may leave at 19 s; at step 2 (10 s) 9 s left
    run = lifts.run_policy_lifts(LIB, _table(ALWAYS_RIDE), _task([E0]), max_steps=4)
    assert [entry[0][2] for entry in run.lift_log[2:5]] == pytest.approx([9.0, 4.0, 0.0])
    assert run.lift_log[1][0][:2] == ((), (0,)) and run.lift_log[2][0][:2] == ((0,), ())


def test_mujoco_parks_a_rider_for_its_whole_ride_and_puts_it_on_the_exit_landing():
    """A hand-written ride: on floor 0's landing, two steps in the car (node -1), then on floor 1's."""
    from qlmujoco.fleet import sim

    stages = np.zeros((5, 1), dtype=np.int64)
    run = executor.FleetRun(success=True, failure="", steps_per_robot=np.array([4]), total_steps=4,
                            positions=np.array([[E0], [-1], [-1], [E1], [E1]]), books_delivered=0, stages=stages)
    out = sim.simulate_fleet(LIB, run, record=True)
    assert out["completed"], out["failure"]
    traj = out["trajectory"]
    adr = sim.compile_fleet_scene(LIB, 1, run.positions[0]).qpos_adr[0]
    at = lambda t: traj["qpos"][np.searchsorted(traj["t"], t, side="right") - 1, adr: adr + 2]  # noqa: E731
    steps = traj["step_times"]
    assert at(steps[1] + 1.0)[0] == pytest.approx(sim.PARK_X)  # in the car during the ride
    assert at(steps[2] + 1.0)[0] == pytest.approx(sim.PARK_X)
    cell_s = sim.ELEVATOR_CELLS * sim.DEFAULT_CELL_SIZE / sim.SPEED  # each step of the ride a timed hold
    assert np.diff(steps)[:3] == pytest.approx([cell_s] * 3, abs=0.1) and np.diff(steps)[3] < 1.0
    assert at(steps[-1]) == pytest.approx(sim.node_xy(LIB, E1, sim.DEFAULT_CELL_SIZE), abs=1e-6)
