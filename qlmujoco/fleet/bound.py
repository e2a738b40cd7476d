"""The library's lower bound on total steps, and the assignment problem it solves.

`lower_bound`: every robot alone on shortest paths, the books chained between robots by the
queue rule at the least total cost (`min_cost_assignment`, the Hungarian method). No method that
serves the stream with the queue rule can take fewer robot-steps.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .layout import Library
from .tasks import Books, Task


def books_and_starts(library: Library, books: Books | Task, starts) -> tuple[Books, np.ndarray | None]:
    """(books, start nodes or None) from a `tasks.Task` or a bare `tasks.Books` and ``starts``, checked
    against the library; ValueError naming what is wrong."""
    if isinstance(books, Task):
        if starts is not None:
            raise ValueError("starts: give the start nodes either in the Task or as starts=, not both")
        books, starts = books.books, books.starts
    books.check(library)
    if starts is not None:
        starts = Task(books, starts).starts  # validates: distinct
        if starts.min() < 0 or starts.max() >= library.n_nodes:
            raise ValueError(f"starts: node ids must lie in 0..{library.n_nodes - 1}")
    return books, starts


def lower_bound(library: Library, books: Books | Task, *, starts: Sequence[int] | None = None) -> int:
    """A lower bound on the total steps (summed over robots) of any method that serves ``books``
    with the queue rule (`tasks.QUEUE_RULE`), ignoring the other robots: the cheapest way to
    chain every book's shortest legs.

    Each robot serves a chain of books: start -> bay -> delivery point -> (next book's bay ->
    its delivery point ...) -> nearest bay. The queue rule gives book k < n to robot k at time 0
    (its pick-up leg starts at robot k's start node); a later book k goes to a robot that has
    just delivered an earlier book j < k, and each book j hands over to at most one next book;
    the n chains' last books are followed by return legs. So, with ``d`` the shortest-path
    distance and ``ret(j)`` the distance from book j's delivery point to the nearest bay,

        total >= sum_k d(bay_k, dp_k) + sum_{k<n} d(start_k, bay_k) + sum_j ret(j)
                 + min over matchings M of sum_{(j, k) in M} [d(dp_j, bay_k) - ret(j)],

    M pairing every book k >= n with a distinct predecessor j < k (an assignment problem, solved
    exactly by `min_cost_assignment`), plus ``d(start_i, nearest bay)`` for each robot i >= B
    that gets no book. With one robot the matching is forced (j = k - 1) and the bound is the
    exact single-robot optimum: every leg a shortest path.

    Args:
        books: the book stream; or a `tasks.Task`, whose start nodes are then used.
        starts: the robots' start nodes (n = their number). None (and a bare `Books`): one robot,
            whose first pick-up leg counts 0 (a bound for any start node).

    Returns:
        The bound in robot-steps.
    """
    books, starts = books_and_starts(library, books, starts)
    dist = library.dist.astype(np.int64)
    bay_k = books.bay_nodes(library)
    dp_k = books.delivery_nodes(library)
    n_books = len(books)
    n = 1 if starts is None else len(starts)
    to_bay = dist[:, library.bay_nodes].min(axis=1)  # nearest bay from every node
    ret = to_bay[dp_k]
    total = int(dist[bay_k, dp_k].sum() + ret.sum())
    if starts is not None:
        total += int(sum(dist[starts[k], bay_k[k]] for k in range(min(n, n_books))))
        total += int(to_bay[starts[n_books:]].sum())
    later = list(range(n, n_books))
    if later:
        forbidden = int(dist.max() + ret.max() + 1) * n_books  # more than any whole matching
        cost = np.full((len(later), n_books), forbidden, dtype=np.int64)
        for row, k in enumerate(later):
            cost[row, :k] = dist[dp_k[:k], bay_k[k]] - ret[:k]
        total += int(cost[np.arange(len(later)), min_cost_assignment(cost)].sum())
    return total


def min_cost_assignment(cost: np.ndarray) -> np.ndarray:
    """Columns assigned to the rows of ``cost`` (rows <= columns), each column at most once,
    minimising the summed cost: the Hungarian method with potentials, O(rows^2 cols) (Kuhn 1955;
    Munkres 1957; here the shortest augmenting path form of Jonker and Volgenant 1987).

    Returns:
        int (rows,), the column of each row.
    """
    cost = np.asarray(cost, dtype=np.float64)
    n_rows, n_cols = cost.shape
    if n_rows > n_cols:
        raise ValueError(f"cost has {n_rows} rows but only {n_cols} columns")
    u = np.zeros(n_rows + 1)
    v = np.zeros(n_cols + 1)
    owner = np.zeros(n_cols + 1, dtype=np.int64)  # owner[j]: row (1-based) holding column j; 0 free
    way = np.zeros(n_cols + 1, dtype=np.int64)
    for row in range(1, n_rows + 1):
        owner[0] = row
        j0 = 0
        low = np.full(n_cols + 1, np.inf)
        used = np.zeros(n_cols + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = owner[j0]
            reduced = cost[i0 - 1] - u[i0] - v[1:]
            free = ~used[1:]
            better = free & (reduced < low[1:])
            low[1:][better] = reduced[better]
            way[1:][better] = j0
            j1 = int(np.argmin(np.where(free, low[1:], np.inf))) + 1
            delta = low[j1]
            u[owner[used]] += delta
            v[used] -= delta
            low[~used] -= delta
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            owner[j0] = owner[j1]
            j0 = j1
    out = np.empty(n_rows, dtype=np.int64)
    for j in range(1, n_cols + 1):
        if owner[j]:
            out[owner[j] - 1] = j - 1
    return out
