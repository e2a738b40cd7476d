"""ql_shared (issue 22): the state count by hand, the trained policy's arrival and path lengths
against breadth-first distances, the stall detector and the livelock-breaking rule on hand-made
jams, the digest refusal, and each bad input's one line."""

import json
from dataclasses import replace

import numpy as np
import pytest

from qlmujoco.mapf.graph import distances_to, grid_graph
from qlmujoco.studies import commands
from qlmujoco.warehouse import ql_shared as Q
from qlmujoco.warehouse.league import write_league
from qlmujoco.warehouse.lifelong import run_lifelong
from qlmujoco.warehouse.problem import Problem
from qlmujoco.warehouse.problems import load_problem
from warehouse_helpers import study_refused


def _grid(rows):
    return grid_graph(np.array([[c != "@" for c in r] for r in rows], dtype=bool))


def test_state_count_by_hand_on_5x5():
    # 5 x 5 open, b = 2: blocks of rows (2, 2, 1) x cols (2, 2, 1); a region's side is the sum of
    # its block rows' sizes within one block: RS = (2+2, 2+2+1, 2+1) = (4, 5, 3), so |R(r, c)| =
    # RS[r] * RS[c]. Each node holds |R| + 9 keys: sum = (sum_r s_r RS_r)^2 + 9 * 25
    # = (2*4 + 2*5 + 1*3)^2 + 225 = 441 + 225 = 666.
    g = _grid(["....."] * 5)
    enc = Q.build_encoding(g, 2)
    assert enc.n_blocks == 9 and enc.n_stored == 666 and Q.count_states(g, 2) == 666
    assert enc.n_states == 666 * 16 and enc.table_bytes == 666 * 5 * 4
    # the centre (2, 2) blocked: it lies in every region, so the 24 others lose one key each and
    # its own 25 + 9 keys go: 666 - 34 - 24 = 608
    h = _grid([".....", ".....", "..@..", ".....", "....."])
    assert Q.build_encoding(h, 2).n_stored == 608 == Q.count_states(h, 2)
    # b = 1: 25 blocks, |R| = (cells within Chebyshev 1) = 4 corners * 4 + 12 edges * 6 + 9 inner * 9
    assert Q.count_states(g, 1) == 4 * 4 + 12 * 6 + 9 * 9 + 25 * 25


def test_library_is_one_block_node_by_goal():
    g = load_problem("library").graph()
    assert Q.count_states(g) == 106 * (106 + 1)


def test_state_index_distinct_for_local_goals_shared_for_far_ones():
    g = _grid(["......"] * 6)
    enc = Q.build_encoding(g, 2)
    seen = {}
    for v in range(36):
        for goal in range(36):
            s = Q.state_of(enc.offset, enc.node_block, enc.near, enc.local, enc.region_size, v, goal)
            assert enc.offset[v] <= s < enc.offset[v + 1]
            far = max(abs(v // 6 // 2 - goal // 6 // 2), abs(v % 6 // 2 - goal % 6 // 2)) > 1
            key = (v, "far", goal // 6 // 2 * 3 + goal % 6 // 2) if far else (v, goal)
            assert seen.setdefault(key, s) == s
    assert len(set(seen.values())) == len(seen)  # distinct keys, distinct states


@pytest.fixture(scope="module")
def shelf_table():
    g = _grid(["......", ".@@.@.", "......", ".@.@@.", "......", "......"])
    return g, Q.train_table(g, 0, Q.QLConfig(block_size=6))


def test_one_block_policy_arrives_by_shortest_paths(shelf_table):
    g, table = shelf_table
    assert table.meta["not_arriving_parts_final"] == 0 and table.meta["longer_parts_final"] == 0
    assert table.meta["masked_claim"]
    nbr = np.asarray(g.neighbors, dtype=np.int64)
    e = table.encoding
    for goal in np.flatnonzero(g.free):
        fails, steps = Q.composed_failures(table.q, nbr, e.offset, e.node_block, e.near, e.local, e.region_size,
                                           np.asarray(g.free), int(goal))
        d = distances_to(g, int(goal))
        assert fails == 0
        assert (steps[g.free] == d[g.free]).all()  # one block: every key exact, the BFS distance


def test_small_blocks_policy_arrives_everywhere():
    g = _grid(["........", ".@@.@@..", "........", ".@@..@@.", "........", "...@@...", "........"])
    table = Q.train_table(g, 1, Q.QLConfig(block_size=2))
    check = Q.composed_check(table, g)
    assert table.meta["not_arriving_parts_final"] == 0
    assert check["not_arriving"] == 0 and check["pairs"] == int(g.free.sum()) ** 2


def _corridor_problem(rows, starts, tasks, follow="any"):
    free = np.array([[c != "@" for c in r] for r in rows], dtype=bool).ravel()
    return Problem(name="jam", source="test", format="ours", height=len(rows), width=len(rows[0]), free=free,
                   letters=tuple(rows), starts=np.array(starts, dtype=np.int32), team_size=len(starts),
                   tasks=tuple(tasks), reveal=1.0, assignment="roundrobin", action_model="grid4", follow=follow)


class _Table:
    def __init__(self, g, q):
        self.q, self.encoding, self.meta = q, Q.build_encoding(g, 8), {}


def test_stall_detector_counts_a_hand_made_oscillation():
    # 1 x 4 corridor, goal at node 3; a hand-made table sends node 0 east and node 1 west: the robot
    # oscillates 0 <-> 1, its value never rises after the first step: one stall per run; the
    # simulator's own counter sees one livelock (a repeated joint state, nothing finished).
    rows = ["...."]
    p = _corridor_problem(rows, [0], [(3,)])
    g = p.graph()
    enc = Q.build_encoding(g, 8)
    q = np.zeros((enc.n_stored, 5), dtype=np.float32)
    s0 = Q.state_of(enc.offset, enc.node_block, enc.near, enc.local, enc.region_size, 0, 3)
    s1 = Q.state_of(enc.offset, enc.node_block, enc.near, enc.local, enc.region_size, 1, 3)
    q[s0, 0], q[s1, 2] = 5.0, 5.0  # east at node 0, west at node 1 (slots 0 east, 2 west)
    planner = Q.QLSharedPlanner(patience=4)
    planner.reset = lambda graph, model, n, seed: _reset(planner, g, q, n, seed)
    r = run_lifelong(p, planner, steps=30, bound=False)
    assert r.tasks_finished == 0 and r.livelocks == 1 and planner.stalls == 1 and r.valid


def _reset(planner, g, q, n, seed):
    planner.table = _Table(g, q)
    e = planner.table.encoding
    planner._args = (q, np.asarray(g.neighbors, dtype=np.int64), e.offset, e.node_block, e.near, e.local, e.region_size)
    planner.best, planner.stall = np.full(n, -np.inf), np.zeros(n, dtype=np.int64)
    planner.last_goal, planner.out = np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.int64)
    planner.rng = np.array([seed + 1], dtype=np.uint64)
    planner.escapes = planner.stalls = 0


@pytest.mark.parametrize("follow", ["any", "none"])
def test_head_on_jam_stands_greedy_and_the_rule_breaks_it(tmp_path, follow):
    # a corridor with one pocket: two robots swap ends; greedy they meet and stand (masked moves,
    # both wait: a deadlock the simulator counts as a livelock); the rule lets one step aside.
    rows = ["......", "@@.@@@"]
    p = _corridor_problem(rows, [0, 5], [(5,), (0,)], follow=follow)
    greedy = Q.QLSharedPlanner(folder=tmp_path, follow=follow)
    r = run_lifelong(p, greedy, steps=60, bound=False)
    assert r.valid and r.tasks_finished == 0 and r.livelocks >= 1 and greedy.stalls >= 1
    rule = Q.QLSharedEscapePlanner(folder=tmp_path, follow=follow)
    r2 = run_lifelong(p, rule, steps=300, bound=False)
    assert r2.valid and rule.escapes >= 1
    if follow == "any":  # under "none" the seeded back-off of seed 0 pushes one robot to its corridor's end,
        assert r2.tasks_finished >= 2  # and the other must random-walk three cells back: not in 300 steps
    handoff = Q.QLSharedPIBTPlanner(folder=tmp_path, follow=follow)
    r3 = run_lifelong(p, handoff, steps=60, bound=False)
    assert r3.valid and handoff.handoffs >= 1  # PIBT itself cannot swap two robots through one pocket


def test_pibt_handoff_only_while_a_robot_is_stalled(tmp_path):
    # an open 2 x 6 floor: the greedy table swaps the two robots without a stall, PIBT never called
    p = _corridor_problem(["......", "......"], [0, 5], [(5,), (0,)])
    handoff = Q.QLSharedPIBTPlanner(folder=tmp_path)
    r = run_lifelong(p, handoff, steps=60, bound=False)
    greedy = run_lifelong(p, Q.QLSharedPlanner(folder=tmp_path), steps=60, bound=False)
    assert handoff.handoffs == 0 and r.tasks_finished == greedy.tasks_finished >= 100


def test_fleet_steps_pass_the_validator_under_each_follow_rule(tmp_path):
    base = load_problem("wh_12x12_s0")
    for follow in ("any", "lower", "none"):
        r = run_lifelong(replace(base, follow=follow), Q.QLSharedEscapePlanner(folder=tmp_path, follow=follow),
                         robots=40, steps=60, action_model="grid4", bound=False)
        assert r.valid, (follow, r.violations[:2])
        assert r.tasks_finished > 0


def test_table_of_another_layout_refused_by_digest(tmp_path):
    a, b = _grid(["...", "..."]), _grid(["...", ".@."])
    path = Q.save_table(Q.train_table(a, 0, Q.QLConfig(block_size=2)), tmp_path / "a.npz")
    assert Q.load_table(path, a).q.shape == (Q.count_states(a, 2), 5)
    with pytest.raises(Q.TableError, match=f"trained on layout {Q.layout_digest(a)}, this layout is {Q.layout_digest(b)}"):
        Q.load_table(path, b)
    assert Q.layout_digest(a) != Q.layout_digest(b)


def test_rotation_model_refused_by_the_planner():
    with pytest.raises(ValueError, match="grid4 moves only"):
        Q.QLSharedPlanner().reset(_grid(["..."]), "rotation", 1, 0)


def test_bad_input_one_line_exit_2_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    # a station cut off: a map of two rooms, a task's errand in the room without robots
    cut = _corridor_problem(["..@..", "..@.."], [0, 1], [(1,), (3,)])
    cut_file = write_league(cut, tmp_path / "cut", "cut")
    other = Q.save_table(Q.train_table(_grid(["...", "..."]), 0, Q.QLConfig(block_size=2)), tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_text("not a table")
    cases = [
        (["--problem", str(cut_file), "--robots", "2", "--methods", "pibt"], "task 1's errand at node 3 cannot be reached"),
        (["--problem", "library", "--robots", "200", "--methods", "ql_shared"], "--robots 200"),
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "ql_shared", "--action-model", "grid4",
          "--ql-table", str(other)], f"trained on layout {Q.layout_digest(_grid(['...', '...']))}"),
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "ql_shared", "--action-model", "grid4",
          "--ql-table", str(tmp_path / "junk.npz")], "not a ql_shared table"),
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "ql_shared", "--action-model", "grid4",
          "--ql-memory-mb", "1"], "--ql-memory-mb 1: warehouse_small with --ql-block 4 has 286344 states"),
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "ql_shared"], "--methods ql_shared: plans grid4 moves only"),
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "ql_eq31", "--action-model", "grid4"],
         "serves the library only"),
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "pibt", "--ql-block", "3"],
         "--ql-block: only with --methods ql_shared"),
        # ql_fleet trains its own table (the neighbour part stored): a saved table would be ignored
        (["--problem", "warehouse_small", "--robots", "10", "--methods", "ql_shared", "ql_fleet_escape",
          "--action-model", "grid4", "--ql-table", str(other)], "not --methods ql_fleet_escape"),
    ]
    for argv, says in cases:
        study_refused(capsys, argv + ["--out", str(out)], says)
    assert not out.exists()
    assert not (tmp_path / "results").exists()


def test_study_records_carry_the_training(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    commands.run("warehouse_study", ["--problem", "wh_12x12_s0", "--robots", "4", "--methods", "pibt", "ql_shared",
                                     "--action-model", "grid4", "--steps", "20", "--seeds", "1", "--ql-block", "3",
                                     "--jobs", "1", "--out", str(tmp_path / "o")])
    rec = next(r for r in json.loads((tmp_path / "o" / "summary.json").read_text())["records"]
               if r["method"] == "ql_shared")
    g = load_problem("wh_12x12_s0").graph()
    assert rec["table_bytes"] == Q.count_states(g, 3) * 20 and rec["n_states"] == Q.count_states(g, 3) * 16
    assert rec["training_seconds"] > 0 and rec["training_episodes"] > 0 and rec["valid"]
    assert list((tmp_path / "results" / "ql_shared").glob(f"{Q.layout_digest(g)}_*.npz"))


def test_t8_expansion_by_hand_and_stage4_learns_only_states_with_a_robot_around(tmp_path):
    from qlmujoco.warehouse import ql_fleet as F

    q = np.array([[10.0, 15.0, 20.0, 35.0, -5.0]], dtype=np.float32)  # section 3.3.4.1's example
    qf = F.expand_t8(q)
    assert qf.shape == (16, 5) and (qf[0] == q[0]).all()
    np.testing.assert_allclose(qf[0b1000], [8, 12, 16, -100, -4])  # a robot behind slot 3 only
    np.testing.assert_allclose(qf[0b0101], [-100, 12, -100, 28, -4])
    g = _grid(["......", ".@..@.", "......", "......"])
    table = F.train_fleet_table(g, 0, Q.QLConfig(block_size=2), F.FleetConfig(robot_steps=36_000, robots=4, steps=30),
                                folder=tmp_path)
    base = Q.cached_table(g, 0, Q.QLConfig(block_size=2), tmp_path)
    assert (table.q[::16] == base.q).all()  # the single-robot part is left as the arrival check passed it
    assert not np.allclose(table.q, F.expand_t8(base.q)) and table.meta["fleet_updates"] > 0
    assert table.meta["table_bytes"] == Q.count_states(g, 2) * 16 * 5 * 4


def test_fleet_planner_steps_pass_the_validator(tmp_path, monkeypatch):
    from qlmujoco.warehouse import ql_fleet as F

    monkeypatch.chdir(tmp_path)
    r = run_lifelong(load_problem("wh_12x12_s0"), F.QLFleetEscapePlanner(fleet=F.FleetConfig(robot_steps=120_000, robots=6)),
                     robots=30, steps=60, action_model="grid4", bound=False)
    assert r.valid and r.tasks_finished > 0


def test_a_table_with_the_neighbour_part_is_read_on_the_state_with_its_bits():
    """`fleet_step` with ``with_bits`` (ql_fleet's table, row ``state * 16 + bits``): robot 0 in the
    middle of a 3 x 3 floor, robot 1 to its north (graph slot 3). Its bits-0 row prefers east, its
    row with the north bit set prefers west: it must go west, and without ``with_bits`` (a table of
    bits-0 rows, ql_shared's) east. A step that read the bits-0 row for both would go east twice."""
    g = _grid(["..."] * 3)
    enc = Q.build_encoding(g, 4)
    nbr = np.asarray(g.neighbors, dtype=np.int64)
    centre, north, goal = 4, 1, 8
    s0 = Q.state_of(enc.offset, enc.node_block, enc.near, enc.local, enc.region_size, centre, goal)

    def step(q, with_bits):
        out = np.zeros(2, dtype=np.int64)
        Q.fleet_step(q, nbr, enc.offset, enc.node_block, enc.near, enc.local, enc.region_size,
                     np.array([centre, north], dtype=np.int64), np.array([goal, north], dtype=np.int64), False, 0.0, 4,
                     np.full(2, -np.inf), np.zeros(2, dtype=np.int64), np.full(2, -1, dtype=np.int64),
                     np.array([1], dtype=np.uint64), out, with_bits)
        return out.tolist()

    east, west = 0, 2
    q_bits = np.zeros((enc.n_stored * Q.N_BITS, Q.N_ACTIONS), dtype=np.float32)
    q_bits[s0 * Q.N_BITS, east] = 1.0
    q_bits[s0 * Q.N_BITS + (1 << 3), west] = 1.0
    assert step(q_bits, True) == [centre - 1, north]  # west (col - 1), robot 1 on its goal waits
    q_plain = np.zeros((enc.n_stored, Q.N_ACTIONS), dtype=np.float32)
    q_plain[s0, east], q_plain[s0, west] = 1.0, 0.5
    assert step(q_plain, False) == [centre + 1, north]
