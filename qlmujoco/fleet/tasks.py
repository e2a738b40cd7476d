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


BAY_ORDERS = ("uniform", "authors")
"""How a stream's books take their bays: each uniform (ours), or `AUTHORS_BAY_ORDER` over and over."""
AUTHORS_BAY_ORDER = (0, 4, 1, 3, 2, 1, 3, 2, 4, 0)
"""The bays of the authors' queued books in the order they come (``GridWorld.generate_demand``,
`rules` RULES), bay indices as in `Library.bays` (left to right on floor 0); repeated for
streams of more than ten books. Their delivery points stay uniform. (Read from their code's
fixed list; that bay 0 is their left-most bay is an assumption.)"""
EVAL_STREAM_KEY = 1
"""Entropy word that sets the streams of ``eval_seed`` apart from those of a training seed."""


def _stream_key(seed: int, run: int, eval_seed: int | None) -> list[int]:
    """SeedSequence entropy of run ``run``: ``[seed, run]``, or ``[eval_seed, run, EVAL_STREAM_KEY]``
    for streams drawn from their own evaluation seed (fresh: none equals a training seed's)."""
    return [seed, run] if eval_seed is None else [eval_seed, run, EVAL_STREAM_KEY]


def book_stream(library: Library, n_books: int, seed: int, run: int = 0, *, bay_order: str = "uniform",
                eval_seed: int | None = None) -> Books:
    """``n_books`` books, bay and delivery point each uniform, from seed ``(seed, run)`` (or from
    ``eval_seed``, `_stream_key`). ``bay_order="authors"``: the bays in `AUTHORS_BAY_ORDER`
    instead, the delivery points the same as in the uniform stream of the same seed."""
    if n_books < 0:
        raise ValueError(f"n_books must be non-negative, got {n_books}")
    if bay_order not in BAY_ORDERS:
        raise ValueError(f"bay_order must be one of {BAY_ORDERS}, got {bay_order!r}")
    rng = np.random.default_rng(_stream_key(seed, run, eval_seed) + [0])
    bay = rng.integers(0, len(library.bays), n_books)
    delivery = rng.integers(0, len(library.delivery), n_books)
    if bay_order == "authors":
        if len(library.bays) < len(set(AUTHORS_BAY_ORDER)):
            raise ValueError(f"bay_order 'authors' needs {len(set(AUTHORS_BAY_ORDER))} bays, "
                             f"library {library.name!r} has {len(library.bays)}")
        bay = np.resize(np.array(AUTHORS_BAY_ORDER, dtype=np.int64), n_books)
    return Books(bay=bay, delivery=delivery)


def start_nodes(library: Library, n_robots: int, seed: int, run: int = 0, *, eval_seed: int | None = None) -> np.ndarray:
    """``n_robots`` distinct start nodes, uniform over the navigable cells, from ``(seed, run, n)``
    (or from ``eval_seed``, `_stream_key`)."""
    if not 1 <= n_robots <= library.n_nodes:
        raise ValueError(f"n_robots must be 1..{library.n_nodes}, got {n_robots}")
    rng = np.random.default_rng(_stream_key(seed, run, eval_seed) + [1, n_robots])
    return rng.choice(library.n_nodes, size=n_robots, replace=False).astype(np.int64)


def evaluation_tasks(library: Library, n_robots: int, n_runs: int = 100, n_books: int = 10, seed: int = 0, *,
                     eval_seed: int | None = None, bay_order: str = "uniform") -> list[Task]:
    """The tasks of Table 8's evaluation: run ``k`` has book stream ``(seed, k)`` for every fleet
    size. With ``eval_seed`` the streams come from it instead, apart from every training seed's
    (`_stream_key`), so that all training seeds serve the same fresh streams; ``bay_order`` as in
    `book_stream`."""
    return [
        Task(book_stream(library, n_books, seed, k, bay_order=bay_order, eval_seed=eval_seed),
             start_nodes(library, n_robots, seed, k, eval_seed=eval_seed))
        for k in range(n_runs)
    ]
