"""Task allocation (`qlmujoco.fleet.allocation`): the auction on hand-made instances against
assignments counted by hand, and ``--allocation queue`` leaving the study's jobs as they were."""

import numpy as np
import pytest

from qlmujoco.fleet import allocation, executor
from qlmujoco.fleet.layout import load_library, parse_library
from qlmujoco.fleet.tasks import Books, Task, evaluation_tasks
from qlmujoco.studies import library_multiagent as study
from qlmujoco.studies.library_multiagent_jobs import eval_tasks, job_key, job_list

CORRIDOR = "floor: 0\nS..a..S\n"
"""One row of seven cells c0 .. c6: bay 0 at c0, bay 1 at c6, delivery point a at c3 (node k = c_k)."""
MIDDLE = "floor: 0\na..S..b\n"
"""Delivery point a at c0, b at c6, the one bay at c3."""


def test_corridor_nodes_are_columns():
    lib = parse_library(CORRIDOR)
    assert [lib.node((0, 0, c)) for c in range(7)] == list(range(7))
    assert lib.bay_nodes.tolist() == [0, 6] and lib.delivery_nodes.tolist() == [3]


def test_auction_three_robots_by_hand():
    """Robots at c1, c5, c2; books (bay 1, a), (bay 0, a), (bay 1, a); bay to a is 3 moves.
    Book 0 (bay c6): bids 5 + 3 = 8, 1 + 3 = 4, 4 + 3 = 7: robot 1. Book 1 (bay c0): robots 0 and
    2 bid 1 + 3 = 4 and 2 + 3 = 5: robot 0. Book 2: robot 2 alone. The queue would give robot i
    book i."""
    lib = parse_library(CORRIDOR)
    starts = [1, 5, 2]
    books = Books(bay=[1, 0, 1], delivery=[0, 0, 0])
    assert allocation.auction_bids(lib, starts, 1, 0).tolist() == [8, 4, 7]
    assert allocation.auction_bids(lib, starts, 0, 0).tolist() == [4, 8, 5]
    assert allocation.auction_assignment(lib, starts, books).tolist() == [1, 0, 2]
    task = allocation.auction_task(lib, Task(books, starts))
    assert task.books.bay.tolist() == [0, 1, 1] and task.starts.tolist() == starts
    run = executor.run_from_positions(lib, task.books, np.array([starts]))  # time 0 only: the first goals
    assert run.goals[0].tolist() == [0, 6, 6]


def test_bids_are_moves_round_shelves_not_manhattan():
    """Bay at (0, 0), a shelf at (0, 1), a at (0, 2): bay to a is 4 moves (Manhattan 2); a robot
    at (1, 0) bids 1 + 4 = 5, one at (1, 2) 3 + 4 = 7."""
    lib = parse_library("floor: 0\nS#a\n...\n")
    nodes = [lib.node((0, 1, 0)), lib.node((0, 1, 2))]
    assert allocation.auction_bids(lib, nodes, 0, 0).tolist() == [5, 7]


def test_auction_ties_go_to_the_lower_index():
    """The bay at c3: robots at c1 and c5 both bid 2 + 3 = 5, the robot at c0 bids 3 + 3 = 6;
    book 0 goes to the lower index of the two tied robots, in either order of their starts."""
    lib = parse_library(MIDDLE)
    books = Books(bay=[0, 0, 0], delivery=[1, 0, 1])
    for starts, winner in (([0, 1, 5], 1), ([0, 5, 1], 1), ([1, 0, 5], 0), ([5, 0, 1], 0)):
        won = allocation.auction_assignment(lib, starts, books)
        assert won[winner] == 0, (starts, won)
        assert sorted(won.tolist()) == [0, 1, 2]


def test_auction_keeps_the_rest_of_the_stream_and_is_a_permutation():
    lib = load_library("library_2floor")
    for task in evaluation_tasks(lib, 4, n_runs=5, n_books=10, seed=3):
        out = allocation.auction_task(lib, task)
        assert out.books.bay[4:].tolist() == task.books.bay[4:].tolist()
        assert out.books.delivery[4:].tolist() == task.books.delivery[4:].tolist()
        pairs = sorted(zip(task.books.bay[:4].tolist(), task.books.delivery[:4].tolist()))
        assert sorted(zip(out.books.bay[:4].tolist(), out.books.delivery[:4].tolist())) == pairs
        won = allocation.auction_assignment(lib, task.starts, task.books)
        # no robot would rather have had a book auctioned before the one it won
        for i, k in enumerate(won):
            bid = allocation.auction_bids(lib, task.starts[i:i + 1], task.books.bay[k], task.books.delivery[k])[0]
            for j in range(k):
                earlier = allocation.auction_bids(lib, task.starts, task.books.bay[j], task.books.delivery[j])
                assert earlier[np.flatnonzero(won == j)[0]] <= earlier[i]
            assert bid >= 0


def test_auction_refuses_more_robots_than_books():
    lib = parse_library(CORRIDOR)
    with pytest.raises(ValueError, match="at least as many books as robots"):
        allocation.auction_task(lib, Task(Books(bay=[0], delivery=[0]), [1, 2]))
    with pytest.raises(ValueError, match="allocation must be one of"):
        allocation.allocate(lib, Task(Books(bay=[0], delivery=[0]), [1]), "lottery")


def test_queue_leaves_jobs_and_streams_as_before():
    """``--allocation queue`` (the default): the same job keys as a run without the option (so
    the store's records are the same), and the same streams as `tasks.evaluation_tasks`;
    ``auction`` changes the keys."""
    base = ["--robots", "1", "3", "--runs", "4", "--no-plain"]
    default, queue, auction = (study.parse_args(base + extra) for extra in
                               ([], ["--allocation", "queue"], ["--allocation", "auction"]))
    lib = default.library_map
    keys = [[job_key(t, lib) for t in job_list(a)] for a in (default, queue, auction)]
    assert keys[0] == keys[1] and not set(keys[0]) & set(keys[2])
    job = next(t for t in job_list(queue) if t["kind"] == "bound")
    for got, want in zip(eval_tasks(lib, job, 3), evaluation_tasks(lib, 3, 4, 10, 0)):
        assert got.books.bay.tolist() == want.books.bay.tolist() and got.starts.tolist() == want.starts.tolist()
    job = next(t for t in job_list(auction) if t["kind"] == "bound")
    assert job["allocation"] == "auction"
    got = eval_tasks(lib, job, 3)
    assert any(g.books.bay.tolist() != w.books.bay.tolist() for g, w in zip(got, evaluation_tasks(lib, 3, 4, 10, 0)))


def test_auction_with_too_many_robots_is_one_line_exit_2(capsys):
    for argv in (["--allocation", "auction", "--robots", "3", "12"],
                 ["--allocation", "auction", "--robots", "3", "--books", "2"]):
        with pytest.raises(SystemExit) as exc:
            study.parse_args(argv + ["--runs", "1"])
        assert exc.value.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and "--allocation auction" in lines[0], lines
    study.parse_args(["--allocation", "auction", "--robots", "3", "--books", "3", "--runs", "1"])  # enough books
