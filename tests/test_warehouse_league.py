"""The League's problem files: read as the start kit reads them, written back, and refused in one line."""

import json

import numpy as np
import pytest

from qlmujoco.warehouse.league import read_league, write_league
from qlmujoco.warehouse.problem import ProblemError
from qlmujoco.warehouse.problems import league_files, load_problem


def test_warehouse_small_as_the_start_kit_reads_it():
    p = load_problem("warehouse_small_10")
    assert (p.height, p.width, p.team_size, p.assignment, p.reveal) == (33, 57, 10, "roundrobin", 1.0)
    # hand count of the map file: '@' blocked, '.', 'E', 'S' free
    text = (league_files()["warehouse_small_10"].parent / "maps" / "warehouse_small.map").read_text().splitlines()[4:]
    assert p.n_free == sum(ch in ".ES" for row in text for ch in row)
    assert p.letters[1][5] == "E" and p.free[1 * 57 + 5]          # an endpoint is free
    assert p.letters[7][8] == "S" and p.free[7 * 57 + 8]          # a storage face is free
    assert p.letters[0][0] == "@" and not p.free[0]
    # agents and tasks: the first lines of the files, linearised row-major
    assert p.starts.tolist()[:3] == [1032, 944, 761]
    assert len(p.tasks) == 20000 and p.tasks[:3] == ((1298,), (1443,), (445,))
    assert all(p.free[t[0]] for t in p.tasks)


def test_2026_format_errands_and_fractional_reveal():
    p = load_problem("maze-example_40")
    assert p.format == "league2026" and p.assignment == "nearest" and p.reveal == 1.5
    assert p.tasks[0] == (203, 453)
    assert p.delay["pDelay"] == 0.0003 and p.extra["version"] == "2026 LoRR"


@pytest.mark.parametrize("name", ["warehouse_small_10", "maze-example_40", "wh_12x14_s3"])
def test_round_trip(tmp_path, name):
    p = load_problem(name)
    back = read_league(write_league(p, tmp_path, "copy"))
    assert (back.height, back.width, back.team_size, back.reveal, back.assignment) == \
        (p.height, p.width, p.team_size, p.reveal, p.assignment)
    assert np.array_equal(back.free, p.free) and back.letters == p.letters
    assert np.array_equal(back.starts, p.starts) and back.tasks == p.tasks
    assert back.delay == p.delay


def _problem(tmp_path, **change):
    p = load_problem("warehouse_small_10")
    path = write_league(p, tmp_path, "x")
    data = json.loads(path.read_text())
    for k, v in change.items():
        if v is None:
            del data[k]
        else:
            data[k] = v
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("field", ["mapFile", "agentFile", "teamSize", "taskFile"])
def test_missing_field(tmp_path, field):
    with pytest.raises(ProblemError, match=rf"x.json: {field}: missing"):
        read_league(_problem(tmp_path, **{field: None}))


def test_bad_files_are_refused_naming_file_and_field(tmp_path):
    path = _problem(tmp_path)
    m = tmp_path / "maps" / "x.map"
    lines = m.read_text().splitlines()
    m.write_text("\n".join(lines[:-1]) + "\n")  # one row short of the height
    with pytest.raises(ProblemError, match=r"x.json: mapFile .*32 map rows, but its height line says 33"):
        read_league(path)
    m.write_text("\n".join(lines[:5] + [lines[5][:-1]] + lines[6:]) + "\n")
    with pytest.raises(ProblemError, match=r"mapFile .*:6: 56 characters, but its width line says 57"):
        read_league(path)
    m.write_text("\n".join(lines) + "\n")
    a = tmp_path / "agents" / "x.agents"
    a.write_text("2\n0\n5\n")  # cell 0 is '@'
    with pytest.raises(ProblemError, match=r"agentFile: .*x.agents:2: cell 0 is blocked"):
        read_league(path)
    a.write_text("2\n5\n")
    with pytest.raises(ProblemError, match=r"agentFile: .*holds 1 agents, its first line says 2"):
        read_league(path)
    a.write_text("10\n" + "".join(f"{v}\n" for v in np.flatnonzero(load_problem('warehouse_small_10').free)[:10]))
    t = tmp_path / "tasks" / "x.tasks"
    t.write_text("3\n5\n6\n")
    with pytest.raises(ProblemError, match=r"taskFile: .*holds 2 tasks, its first line says 3"):
        read_league(path)
    t.write_text("1\n0\n")
    with pytest.raises(ProblemError, match=r"taskFile: .*:2: cell 0 is blocked"):
        read_league(path)


def test_team_size_limits(tmp_path):
    with pytest.raises(ProblemError, match=r"teamSize: 11 robots, but agentFile holds 10"):
        read_league(_problem(tmp_path, teamSize=11))
    with pytest.raises(ProblemError, match=r"teamSize: 5000 robots, but the map has 1277 free cells"):
        read_league(_problem(tmp_path, teamSize=5000))
    with pytest.raises(ProblemError, match=r"taskAssignmentStrategy: 'fifo'"):
        read_league(_problem(tmp_path, taskAssignmentStrategy="fifo"))
    assert read_league(_problem(tmp_path), robots=4).team_size == 4


def test_unknown_problem_name():
    with pytest.raises(ProblemError, match=r"--problem nowhere: not a file nor a known problem"):
        load_problem("nowhere")


def test_start_kit_actions_and_their_replay():
    """The start kit's letters from our (cell, heading) steps, and back through our simulator."""
    from qlmujoco.warehouse.league_peer import Replay, actions_of
    from qlmujoco.warehouse.lifelong import run_lifelong
    from qlmujoco.warehouse.problem import Problem

    pos, head = np.array([0, 5, 7, 9]), np.array([0, 3, 1, 2])
    assert actions_of(pos, head, np.array([1, 5, 7, 9]), np.array([0, 0, 0, 2])) == ["F", "R", "C", "W"]
    # a 1 x 4 corridor, task at cell 3 then 0: F F F (done at 3), R R (face west), F F F (done at 6... 8)
    p = Problem(name="c", source="test", format="ours", height=1, width=4, free=np.ones(4, bool), letters=(),
                starts=np.array([0], np.int32), team_size=1, tasks=((3,), (0,)), reveal=1.0, assignment="roundrobin")
    r = run_lifelong(p, Replay([list("FFFRRFFF")]), steps=8, bound=False)
    assert r.valid and r.tasks_finished == 2
    r = run_lifelong(p, Replay([list("FFFRFFFF")]), steps=8, bound=False)  # one turn short: forward off the map
    assert not r.valid and r.violations[0].kind == "off_map"
