"""Who takes which book: the fixed queue of chapter 3, or a sequential single-item auction.

Section 4.3 of the dissertation names task allocation "via auction (where robots 'bid' to perform
a task based on their estimated cost)", as fleet managers such as Open-RMF do (its dispatcher
asks each fleet for a cost estimate and gives the task to the lowest bid). `ALLOCATION_RULE`:

* ``"queue"`` (the default, `tasks.QUEUE_RULE`): at time 0 robot ``i`` takes book ``i``.
* ``"auction"``: at time 0 the books are auctioned one after another in stream order (book 0
  first) among the robots that have no book yet. Robot ``i``'s bid for book ``k`` is its
  estimated cost from its current state, the start node ``s_i``:
  ``Library.dist[s_i, bay_k] + Library.dist[bay_k, delivery_k]`` (shortest paths in moves,
  lifts as one move, other robots ignored). The lowest bid takes the book; ties go to the lower
  robot index. With ``n`` robots and at least ``n`` books every robot wins exactly one of books
  ``0 .. n - 1``.
* After time 0 both rules are the same: robots decide and meet their events one after another in
  index order (`rules` RULES 3), so a robot that delivers (or, under the ``authors`` hand-over,
  reaches floor 0) is the only robot without a book at that moment; the auction of the next book
  then has one bidder, who takes it, as under the queue. (An auction in which busy robots bid too,
  for a book to take after their current one, is another rule, not built here.)

The auction is therefore applied to the task, not to the kernels: `auction_task` reorders the
first ``n`` books so that the queue rule's hand-out at time 0 gives each robot the book it won,
and leaves the rest of the stream as it is. Every method (the learned fleet, the centralized and
lifelong planners, the lower bound) then serves the auction's assignment through the one queue
rule of `kernels.apply_event`, on the same books.
"""

from __future__ import annotations

import numpy as np

from .layout import Library
from .tasks import Books, Task

ALLOCATIONS = ("queue", "auction")
ALLOCATION_RULE = __doc__[__doc__.index("`ALLOCATION_RULE`:") :]


def auction_bids(library: Library, nodes, bay: int, delivery: int) -> np.ndarray:
    """int64 (len(nodes),): each robot's bid for a book of bay ``bay`` and delivery point
    ``delivery`` (indices into ``library.bays`` / ``library.delivery``): moves from its node to
    the bay plus moves from the bay to the delivery point (`Library.dist`)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    bay_node = int(library.bay_nodes[bay])
    dp_node = int(library.delivery_nodes[delivery])
    return library.dist[nodes, bay_node] + library.dist[bay_node, dp_node]


def auction_assignment(library: Library, starts, books: Books) -> np.ndarray:
    """int64 (n,): the stream index of the book each robot wins at time 0 (`ALLOCATION_RULE`),
    -1 for a robot that wins none (more robots than books)."""
    starts = np.asarray(starts, dtype=np.int64)
    books.check(library)
    n = starts.shape[0]
    won = np.full(n, -1, dtype=np.int64)
    for k in range(min(n, len(books))):
        bids = auction_bids(library, starts, int(books.bay[k]), int(books.delivery[k])).astype(float)
        bids[won >= 0] = np.inf  # a robot with a book does not bid
        won[int(np.argmin(bids))] = k  # argmin: the first (lowest index) of equal bids
    return won


def auction_task(library: Library, task: Task) -> Task:
    """``task`` with its first ``n`` books reordered so that the queue rule's time-0 hand-out
    (robot ``i`` takes book ``i``) is the auction's assignment; books ``n ..`` unchanged.

    Raises:
        ValueError: with more robots than books (a robot that wins nothing would have to start
            returning, which a reordered stream cannot say).
    """
    n, n_books = task.n_robots, len(task.books)
    if n > n_books:
        raise ValueError(f"allocation 'auction' needs at least as many books as robots, got {n_books} books "
                         f"for {n} robots")
    won = auction_assignment(library, task.starts, task.books)
    order = np.concatenate([won, np.arange(n, n_books, dtype=np.int64)])
    return Task(Books(bay=task.books.bay[order], delivery=task.books.delivery[order]), task.starts)


def allocate(library: Library, task: Task, allocation: str) -> Task:
    """The task as ``allocation`` (`ALLOCATIONS`) hands its books out through the queue rule."""
    if allocation not in ALLOCATIONS:
        raise ValueError(f"allocation must be one of {ALLOCATIONS}, got {allocation!r}")
    return task if allocation == "queue" else auction_task(library, task)
