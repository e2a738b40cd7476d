"""The fleet executor (section 3.4): all robots step together, with the shared greedy policy or a plan.

`run_policy` steps every robot with the greedy action of the shared Q-table on its own state
(eq. 3.1), robots deciding one after the other in index order (`rules` RULES 3): two robots
never share a node and never swap. A run fails when a robot tries to move onto another (a
collision; the authors' evaluation loop hangs forever there, ``while True: pass``) or when it
has not finished after ``max_steps`` (500) steps; it always ends.

`run_from_positions` scores any method's trajectory (a centralized plan, a learner of one's
own) with the same queue rule and the same accounting, and rejects invalid motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import checks, kernels
from .layout import Library
from .rules import MAX_FLEET_STEPS, Rewards
from .tasks import Books, Task, node_kinds

_REPLAY_PROBLEMS = {
    1: "a robot jumped: consecutive nodes are not one move apart",
    2: "two robots on one node",
    3: "two robots swapped nodes",
    4: "a robot moved after it was done",
    5: "a robot moved onto the node a higher-indexed robot left in the same step (robots decide in index order)",
}


@dataclass(frozen=True, eq=False)
class FleetRun:
    """One fleet run.

    Attributes:
        success: every book delivered and every robot back at a bay within the step cap.
        failure: why not ("" on success).
        steps_per_robot: int (n_robots,), steps each robot was on the floor (waits included).
        total_steps: their sum.
        positions: int (T + 1, n_robots), node of each robot at each time (a done robot keeps
            its last node; it occupies nothing).
        books_delivered: books delivered.
        stages: int (T + 1, n_robots), `tasks` stage of each robot (TO_BAY .. DONE).
        goals: int (T + 1, n_robots), node each robot is heading for (its bay or delivery
            point), -1 while returning or done.
    """

    success: bool
    failure: str
    steps_per_robot: np.ndarray
    total_steps: int
    positions: np.ndarray
    books_delivered: int
    stages: np.ndarray | None = None
    goals: np.ndarray | None = None

    @property
    def n_robots(self) -> int:
        return int(self.positions.shape[1])

    @property
    def makespan(self) -> int:
        """Time steps until the last robot finished (or the run stopped)."""
        return int(self.positions.shape[0] - 1)

    @property
    def mean_steps(self) -> float:
        """Table 8's "Steps": average steps per robot."""
        return float(self.total_steps) / self.n_robots


def _arrays(library: Library, handover: str = "ours"):
    """The kernels' map arrays: next_node, manhattan, bay_nodes, dp_nodes, `tasks.node_kinds`."""
    return (library.next_node, library.manhattan, library.bay_nodes, library.delivery_nodes,
            node_kinds(library, handover))


def run_from_positions(library: Library, books: Books, positions: np.ndarray, *,
                       max_steps: int = MAX_FLEET_STEPS, failure: str = "", handover: str = "ours",
                       follow: str = "index") -> FleetRun:
    """Score a trajectory with the queue rule; invalid motion or an unfinished task is a failure.

    Args:
        positions: int (T + 1, n_robots) node ids; row 0 holds the start nodes.
        failure: a reason the caller already knows the run failed for (kept if nothing else is wrong).
        handover: the queue rule's hand-over (`tasks.HANDOVER_RULES`).
        follow: ``"index"``: a robot may move onto a node another robot left in the same step only
            if that robot has the lower index (it decided first, `rules` RULES 3), as in
            `run_policy`; ``"any"``: in any order (`centralized` measures the difference).
    """
    if follow not in ("index", "any"):
        raise ValueError(f"follow must be 'index' or 'any', got {follow!r}")
    checks.library(library)
    checks.books(books, library)
    max_steps = checks.max_steps(max_steps)
    if not np.issubdtype(np.asarray(positions).dtype, np.integer):
        raise ValueError(f"positions must be integer node ids, got dtype {np.asarray(positions).dtype}")
    positions = np.ascontiguousarray(positions, dtype=np.int64)
    if positions.ndim != 2 or positions.shape[0] < 1 or positions.shape[1] < 1:
        raise ValueError(f"positions must be (T + 1, n_robots), got shape {positions.shape}")
    if positions.min() < 0 or positions.max() >= library.n_nodes:
        raise ValueError(f"positions hold node ids outside 0..{library.n_nodes - 1}")
    next_node, _, bay_nodes, dp_nodes, kind = _arrays(library, handover)
    stages, goals, steps, delivered, bad_t, code = kernels.replay(
        next_node, bay_nodes, dp_nodes, kind, positions, books.bay, books.delivery, follow == "index"
    )
    done = bool((stages[-1] == kernels.DONE).all())
    if bad_t >= 0:
        failure = f"invalid motion at step {bad_t}: {_REPLAY_PROBLEMS[code]}"
    elif not failure and positions.shape[0] - 1 > max_steps:
        failure = f"step cap: not finished within {max_steps} steps"
    elif not failure and not done:
        failure = f"unfinished: {delivered} of {len(books)} books delivered, {int((stages[-1] != kernels.DONE).sum())} robots not back at a bay"
    return FleetRun(
        success=not failure and done,
        failure=failure,
        steps_per_robot=steps,
        total_steps=int(steps.sum()),
        positions=positions,
        books_delivered=int(delivered),
        stages=stages,
        goals=goals,
    )


def run_policy(library: Library, q: np.ndarray, task: Task, *, rewards: Rewards = Rewards(),
               max_steps: int = MAX_FLEET_STEPS, handover: str = "ours") -> FleetRun:
    """Execute ``task`` with every robot following the greedy policy of the shared table ``q``,
    books handed out by the queue rule with ``handover`` (`tasks.HANDOVER_RULES`).

    Raises:
        ValueError: naming the parameter, for a table of the wrong shape or type or with
            non-finite values where the robots read it, a start node or book off the library, or a
            step cap below 1.
    """
    checks.library(library)
    q = checks.q_table(q, library)
    checks.task(task, library)
    checks.rewards(rewards)
    max_steps = checks.max_steps(max_steps)
    n = task.n_robots
    next_node, manhattan, bay_nodes, dp_nodes, kind = _arrays(library, handover)
    pos = task.starts.copy()
    p, d, stage, active, qptr = kernels.queue_state(n)
    bb, bd = task.books.bay.copy(), task.books.delivery.copy()
    kernels.start_robots(pos, p, d, stage, active, qptr, bb, bd, bay_nodes, dp_nodes, kind)
    trace = np.zeros((max_steps + 1, n), dtype=np.int64)
    visited = np.zeros(q.shape[0], dtype=np.bool_)
    t, status, culprit = kernels.fleet_episode(
        q, next_node, manhattan, bay_nodes, dp_nodes, kind, rewards.as_array(),
        pos, p, d, stage, active, qptr, bb, bd,
        kernels.FINISH, max_steps, 0.0, 0.0, 0.0, kernels.LEARN_NONE, True,
        np.zeros(1, dtype=np.uint64), visited, trace, np.zeros(n, dtype=np.int64), np.zeros(n),
    )
    checks.finite_rows(q, visited)
    failure = ""
    if status == kernels.COLLISION:
        failure = f"collision: robot {culprit} tried to move onto another robot at step {t}"
    elif status == kernels.STEP_CAP:
        failure = f"step cap: not finished within {max_steps} steps"
    return run_from_positions(library, task.books, trace[: t + 1], max_steps=max_steps, failure=failure,
                              handover=handover)
