"""The lifelong problem every reader and generator of `qlmujoco.warehouse` returns.

A `Problem` is a graph (a grid of free and blocked cells in row-major order, the League of Robot
Runners' cell index ``row * width + col``, or a plain adjacency for the two-floor library), the
robots' start nodes, a stream of tasks (each a sequence of errands: nodes to visit in order), and
how tasks are revealed and assigned (`ASSIGNMENTS`):

* ``"roundrobin"`` (League 2023, ``InfAssignSystem``): robot k's j-th task is task
  ``(j * n + k) mod len(tasks)`` of the file; each robot holds ``reveal`` tasks at a time (the
  planner is given the first); the stream never ends.
* ``"greedy"`` (League 2023, ``TaskAssignSystem``): one queue, the file's order; every step,
  robots in index order take tasks off its front until each holds ``reveal``; when the queue is
  empty and every robot is idle, the run ends. (The League's "greedy" is first come, first served,
  not nearest-first.)
* ``"nearest"`` (League 2026, the start kit's default scheduler, made deterministic): the pool
  holds ``int(reveal * n)`` revealed tasks, refilled from the file in order and cyclically; every
  step each idle robot, in index order, takes the pool task whose errands it would finish
  soonest alone (the sum of distances from its node through the errands), ties to the lowest task
  number; a robot keeps its task until its last errand is done.

A robot finishes an errand when it stands on the errand's node at the end of a step (one errand per
robot per step, as the start kit checks only the front one).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ASSIGNMENTS = ("roundrobin", "greedy", "nearest")
FORMATS = ("league2023", "league2026", "ours")


class ProblemError(ValueError):
    """A problem that cannot be used: one line naming the file (or generator) and the field."""


@dataclass(frozen=True, eq=False)
class Problem:
    """A lifelong multi-robot problem (module docstring).

    Attributes:
        name: short name (the League file's stem, or the generator's).
        source: where it came from (a path, or the generator and its arguments).
        format: one of `FORMATS`.
        height, width: grid shape (0, 0 for a non-grid graph).
        free: bool (n_nodes,), True where a robot may stand.
        letters: the map's rows as text ('.', '@', 'T', 'E', 'S', ...), () for a non-grid graph.
        adjacency: int (n_nodes, 4) padded with -1 for a non-grid graph, None on a grid.
        starts: int32 (m,), every start node the agents file holds (robots take the first n).
        team_size: the robots the problem asks for (its ``teamSize``).
        tasks: each task's errands, nodes in order.
        reveal: tasks held per robot (roundrobin, greedy) or pool per robot (nearest).
        assignment: one of `ASSIGNMENTS`.
        action_model: the model the problem is meant for ("rotation" for the League's).
        follow: the following rule of the problem ("any": League).
        delay: the League 2026 ``delayConfig`` as read (recorded, not simulated), or None.
        extra: other fields of the problem file, as read.
    """

    name: str
    source: str
    format: str
    height: int
    width: int
    free: np.ndarray
    letters: tuple
    starts: np.ndarray
    team_size: int
    tasks: tuple
    reveal: float
    assignment: str
    action_model: str = "rotation"
    follow: str = "any"
    adjacency: np.ndarray | None = None
    delay: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return int(self.free.shape[0])

    @property
    def n_free(self) -> int:
        return int(self.free.sum())

    def graph(self):
        """The `qlmujoco.mapf.graph.Graph` of the problem."""
        from qlmujoco.mapf.graph import graph_from_adjacency, grid_graph

        if self.height > 0:
            return grid_graph(self.free.reshape(self.height, self.width))
        return graph_from_adjacency(self.adjacency)

    def robots(self, n: int) -> np.ndarray:
        """The start nodes of the first ``n`` robots; ProblemError when the file holds fewer."""
        if n < 1 or n > self.starts.shape[0]:
            raise ProblemError(f"{self.source}: agentFile: asked for {n} robots, it holds {self.starts.shape[0]} "
                               f"starts (allowed 1 to {self.starts.shape[0]})")
        return self.starts[:n].copy()

    def describe(self) -> str:
        shape = f"{self.height} x {self.width} grid" if self.height else f"{self.n_nodes}-node graph"
        return (f"{self.name} ({self.format}, {shape}, {self.n_free} free cells, {self.starts.shape[0]} starts, "
                f"{len(self.tasks)} tasks, {self.assignment}, reveal {self.reveal:g})")
