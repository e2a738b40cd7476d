"""Book streams and the queue rule that gives books to robots (the same for every method).

A *book* is a pick-up bay and a delivery point (indices into `Library.bays` and
`Library.delivery`). A *task* is a stream of books plus the robots' start cells. Everything is
drawn from ``numpy.random.default_rng([seed, run, ...])`` (SeedSequence), so a seed gives the
same tasks on every machine; the book stream of run ``k`` does not depend on the fleet size,
so every fleet size and every method delivers the same books.

The queue rule (`QUEUE_RULE`; implemented once, in `kernels.apply_events`):

* At time 0 robot ``i`` takes book ``i`` (robots in index order) while books last; a robot left
  without a book starts in the RETURN stage.
* At every time ``t >= 0`` (the start included), robots in index order: a robot in stage TO_BAY
  standing on its book's bay picks the book up (stage CARRY); a robot in stage CARRY standing on
  the book's delivery point delivers it and takes the next book of the queue (stage TO_BAY) or,
  when the queue is empty, goes to stage RETURN; a robot in stage RETURN standing on any bay is
  DONE: it leaves the floor (as in the authors' code) and occupies no cell from then on.
* Hand-over (`HANDOVER_RULES`): under ``"ours"`` (the default) the next book is handed out at the
  delivery point, as above. Under ``"authors"`` (their evaluation, ``view.py`` and
  ``multi_agent.step``: ``if flag == 2 and gp < 81``) a robot that delivers on floor 1 goes to
  stage RETURN and takes the next book of the queue (stage TO_BAY) on the first floor-0 cell it
  reaches while books are left; on floor 0 nothing changes. (Their training loop,
  ``step_agents``, hands the book out at once, as ours does.)
* A robot's step count is the number of time steps until it is DONE (waits included).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .codes import BAY_NODE, CARRY, DONE, HANDOVER_NODE, N_TASK_STAGES, RETURN, STAGE_NAMES, TO_BAY  # noqa: F401
from .layout import Library

QUEUE_RULE = __doc__[__doc__.index("The queue rule") :]
HANDOVER_RULES = ("ours", "authors")


def node_kinds(library: Library, handover: str = "ours") -> np.ndarray:
    """int8 (n_nodes,): `BAY_NODE` on the service bays, `HANDOVER_NODE` where a
    robot that has delivered takes its next book: every node (``"ours"``) or the nodes of floor 0
    (``"authors"``; `QUEUE_RULE`)."""
    if handover not in HANDOVER_RULES:
        raise ValueError(f"handover must be one of {HANDOVER_RULES}, got {handover!r}")
    kind = np.zeros(library.n_nodes, dtype=np.int8)
    kind[library.bay_nodes] |= BAY_NODE
    kind[library.cells[:, 0] == 0 if handover == "authors" else slice(None)] |= HANDOVER_NODE
    kind.setflags(write=False)
    return kind


def _indices(values, name: str) -> np.ndarray:
    """int64 (k,), read-only, of integer ``values``; ValueError naming ``name`` for fractions, bools
    or other types (which int64 would silently truncate)."""
    given = np.asarray(values)
    if given.size and (given.dtype == np.bool_ or not np.issubdtype(given.dtype, np.integer)):
        raise ValueError(f"{name} must hold integer indices, got dtype {given.dtype}")
    a = np.array(given, dtype=np.int64).reshape(-1)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Books:
    """A book stream, served in order.

    Attributes:
        bay: int (B,), pick-up bay of each book (index into ``library.bays``).
        delivery: int (B,), delivery point of each book (index into ``library.delivery``).
    """

    bay: np.ndarray
    delivery: np.ndarray

    def __post_init__(self) -> None:
        for attr in ("bay", "delivery"):
            object.__setattr__(self, attr, _indices(getattr(self, attr), f"Books.{attr}"))
        if self.bay.shape != self.delivery.shape:
            raise ValueError(f"Books: {self.bay.shape[0]} bays for {self.delivery.shape[0]} delivery points")

    def __len__(self) -> int:
        return int(self.bay.shape[0])

    def check(self, library: Library) -> None:
        """ValueError unless every index names a bay and a delivery point of ``library``."""
        if len(self) and (self.bay.min() < 0 or self.bay.max() >= len(library.bays)):
            raise ValueError(f"Books: bay index outside 0..{len(library.bays) - 1}")
        if len(self) and (self.delivery.min() < 0 or self.delivery.max() >= len(library.delivery)):
            raise ValueError(f"Books: delivery index outside 0..{len(library.delivery) - 1}")

    def bay_nodes(self, library: Library) -> np.ndarray:
        """int (B,): node id of each book's bay."""
        self.check(library)
        return library.bay_nodes[self.bay]

    def delivery_nodes(self, library: Library) -> np.ndarray:
        """int (B,): node id of each book's delivery point."""
        self.check(library)
        return library.delivery_nodes[self.delivery]


@dataclass(frozen=True, eq=False)
class Task:
    """One evaluation run's input: the books and the robots' start nodes (distinct)."""

    books: Books
    starts: np.ndarray

    def __post_init__(self) -> None:
        starts = _indices(self.starts, "Task.starts")
        object.__setattr__(self, "starts", starts)
        if len(set(starts.tolist())) != starts.shape[0]:
            raise ValueError("Task: two robots start on the same node")

    @property
    def n_robots(self) -> int:
        return int(self.starts.shape[0])


def book_stream(library: Library, n_books: int, seed: int, run: int = 0) -> Books:
    """``n_books`` books, bay and delivery point each uniform, from seed ``(seed, run)``."""
    if n_books < 0:
        raise ValueError(f"n_books must be non-negative, got {n_books}")
    rng = np.random.default_rng([seed, run, 0])
    return Books(
        bay=rng.integers(0, len(library.bays), n_books),
        delivery=rng.integers(0, len(library.delivery), n_books),
    )


def start_nodes(library: Library, n_robots: int, seed: int, run: int = 0) -> np.ndarray:
    """``n_robots`` distinct start nodes, uniform over the navigable cells, from ``(seed, run, n)``."""
    if not 1 <= n_robots <= library.n_nodes:
        raise ValueError(f"n_robots must be 1..{library.n_nodes}, got {n_robots}")
    rng = np.random.default_rng([seed, run, 1, n_robots])
    return rng.choice(library.n_nodes, size=n_robots, replace=False).astype(np.int64)


def evaluation_tasks(library: Library, n_robots: int, n_runs: int = 100, n_books: int = 10, seed: int = 0) -> list[Task]:
    """The tasks of Table 8's evaluation: run ``k`` has book stream ``(seed, k)`` for every fleet size."""
    return [
        Task(book_stream(library, n_books, seed, k), start_nodes(library, n_robots, seed, k))
        for k in range(n_runs)
    ]
