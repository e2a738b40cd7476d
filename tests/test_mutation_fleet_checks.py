"""The fleet kernels' input checks at their boundaries (qlmujoco.fleet.checks; issue 26, the
mutation run): the last valid index accepted, the first invalid one refused, by every public
entry that takes it; one NaN in a row the run acts from refused, one in a row it never reads not."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import checks, kernels, train
from qlmujoco.fleet.env import LibraryFleetEnv
from qlmujoco.fleet.executor import run_policy
from qlmujoco.fleet.layout import N_ACTIONS, WAIT, parse_library
from qlmujoco.fleet.rules import n_states
from qlmujoco.fleet.tasks import TO_BAY, Books, Task

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def lib():
    return parse_library(SMALL)


def waiting_table(lib):
    """Every robot waits for ever (wait is the only action with a value above the others)."""
    q = np.zeros((n_states(lib), N_ACTIONS))
    q[:, WAIT] = 1.0
    return q


def test_start_node_n_nodes_is_refused_and_n_nodes_minus_1_accepted(lib):
    n = lib.n_nodes
    books = Books(bay=[0], delivery=[0])
    np.testing.assert_array_equal(checks.start_nodes(np.array([0, n - 1]), lib), [0, n - 1])
    for bad in (n, -1):
        with pytest.raises(ValueError, match=rf"task.starts: start nodes must lie in 0..{n - 1} .*got {bad}$"):
            checks.start_nodes(np.array([0, bad]), lib)
    q = waiting_table(lib)
    run = run_policy(lib, q, Task(books, [n - 1]), max_steps=2)
    assert run.positions.tolist() == [[n - 1]] * 3
    with pytest.raises(ValueError, match=rf"task.starts: start nodes must lie in 0..{n - 1}"):
        run_policy(lib, q, Task(books, [n]), max_steps=2)
    env = LibraryFleetEnv(lib, n_robots=1, n_books=1, max_steps=2)
    _, infos = env.reset(options={"task": Task(books, [n - 1])})
    assert infos["robot_0"]["node"] == n - 1
    with pytest.raises(ValueError, match=r"options\['task'\].starts: start nodes must lie in"):
        env.reset(options={"task": Task(books, [n])})


def test_book_indices_at_their_boundaries(lib):
    nb, nd = len(lib.bays), len(lib.delivery)
    checks.books(Books(bay=[nb - 1], delivery=[nd - 1]), lib)
    for bay, dp, word in ((nb, 0, "bay"), (-1, 0, "bay"), (0, nd, "delivery"), (0, -1, "delivery")):
        with pytest.raises(ValueError, match=rf"books: Books: {word} index outside"):
            checks.books(Books(bay=[bay], delivery=[dp]), lib)


def test_integer_bounds_are_inclusive():
    assert checks.integer(1, "x", low=1) == 1 and checks.integer(5, "x", low=1, high=5) == 5
    for bad in (0, 6):
        with pytest.raises(ValueError, match=rf"x must be in 1..5, got {bad}"):
            checks.integer(bad, "x", low=1, high=5)
    assert checks.max_steps(1) == 1
    with pytest.raises(ValueError, match="max_steps must be at least 1, got 0"):
        checks.max_steps(0)
    assert checks.seed(0) == 0 and checks.seed(2**64 - 1) == 2**64 - 1
    for bad in (-1, 2**64):
        with pytest.raises(ValueError, match="seed must be in 0..18446744073709551615"):
            checks.seed(bad)
    with pytest.raises(ValueError, match="must be an integer, got True"):
        checks.integer(True, "x")


def test_fleet_level_robots_may_fill_every_node_but_not_more(lib):
    n = lib.n_nodes
    train._check_training(lib, train.TrainConfig(fleet_levels=((n, 1, 0),)), 0, fleet_levels=True)
    with pytest.raises(ValueError, match=rf"config.fleet_levels\[0\] robots must be in 1..{n}, got {n + 1}"):
        train._check_training(lib, train.TrainConfig(fleet_levels=((n + 1, 1, 0),)), 0, fleet_levels=True)


def first_state(lib, node, bay):
    """The state a lone robot acts from at time 0: on ``node``, its book from ``bay`` to delivery
    point 0, heading for the bay, nobody around (eq. 3.1's index, written out)."""
    nb, nd = len(lib.bays), len(lib.delivery)
    return (((node * nb + bay) * nd + 0) * 3 + TO_BAY) * kernels.N_BITS + 0


@pytest.mark.parametrize("action", [0, WAIT])
def test_one_nan_in_a_row_the_run_acts_from_is_refused(lib, action):
    start = next(n for n in range(lib.n_nodes) if n not in lib.bay_nodes)
    task = Task(Books(bay=[0], delivery=[0]), [start])
    q = waiting_table(lib)
    q[first_state(lib, start, 0), action] = np.nan
    with pytest.raises(ValueError, match=rf"non-finite values in 1 of the states .*first: state {first_state(lib, start, 0)}\)"):
        run_policy(lib, q, task, max_steps=3)
    # the same NaN in a row of another start node, which this run never reads: no error
    other = next(n for n in range(lib.n_nodes) if n not in lib.bay_nodes and n != start)
    q = waiting_table(lib)
    q[first_state(lib, other, 0), action] = np.nan
    assert run_policy(lib, q, task, max_steps=3).failure.startswith("step cap")


def test_finite_rows_reports_only_the_rows_in_the_mask():
    q = np.zeros((6, 5))
    q[1, 4] = np.inf
    q[4, 0] = np.nan
    rows = np.array([False, True, False, False, True, False])
    with pytest.raises(ValueError, match=r"in 2 of the states .*first: state 1\)"):
        checks.finite_rows(q, rows)
    checks.finite_rows(q, np.array([True, False, True, True, False, True]))
