"""The fleet executor (section 3.4): all robots step together, with the shared greedy policy or a plan.

`run_policy` steps every robot with the greedy action of the shared Q-table on its own state
(eq. 3.1), robots deciding one after the other in index order (`rules` RULES 3): two robots
never share a node and never swap. A run fails when a robot tries to move onto another (a
collision; the authors' evaluation loop hangs forever there, ``while True: pass``) or when it
has not finished after ``max_steps`` (500) steps; it always ends.

Livelocks: the greedy fleet is deterministic, so a joint state that repeats with no task event
in between (`find_livelock`) is a livelock: the robots would cycle for ever, and the run ends at
the step cap. `run_policy` counts them (`FleetRun.livelocks`) and, with ``escape`` > 0, breaks
them by the escape rule of `kernels.policy_episode` (seeded by ``escape_seed``).

`run_from_positions` scores any method's trajectory (a centralized plan, a learner of one's
own) with the same queue rule and the same accounting, and rejects invalid motion.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
        livelocks: livelocks detected by `run_policy` (`kernels.policy_episode`: each time a
            joint state repeated with no event since the detector's memory last started; 0 for
            a trajectory scored from positions).
        first_livelock: time step of the first detection, -1 if none.
        escapes: escape steps taken (``escape`` > 0 only; one after each detection).
    """

    success: bool
    failure: str
    steps_per_robot: np.ndarray
    total_steps: int
    positions: np.ndarray
    books_delivered: int
    stages: np.ndarray | None = None
    goals: np.ndarray | None = None
    livelocks: int = 0
    first_livelock: int = -1
    escapes: int = 0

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


def find_livelock(positions: np.ndarray, stages: np.ndarray) -> tuple[int, int] | None:
    """The first repeated joint state of a trajectory with no event in between, as (t1, t2),
    t1 < t2 the two times; None if there is none.

    ``positions`` and ``stages`` are `FleetRun`'s (T + 1, n) arrays. Every event (pick-up,
    delivery, hand-over, finish) changes some robot's stage, and between events the books and the
    queue stay as they are, so equal nodes and stages at t1 and t2 with no stage change in
    between are the same joint state (written apart from the compiled detector of
    `kernels.policy_episode`, which it must agree with)."""
    positions, stages = np.asarray(positions), np.asarray(stages)
    seen: dict[bytes, int] = {}
    for t in range(positions.shape[0]):
        if t and not np.array_equal(stages[t], stages[t - 1]):
            seen = {}
        key = positions[t].tobytes()
        if key in seen:
            return seen[key], t
        seen[key] = t
    return None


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
               max_steps: int = MAX_FLEET_STEPS, handover: str = "ours", escape: float = 0.0,
               escape_seed: int = 0) -> FleetRun:
    """Execute ``task`` with every robot following the greedy policy of the shared table ``q``,
    books handed out by the queue rule with ``handover`` (`tasks.HANDOVER_RULES`); livelocks
    counted and, with ``escape`` (a probability, 0 to 1; `kernels.policy_episode`), broken by the
    escape rule, its random numbers from ``escape_seed``.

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
    if not (isinstance(escape, (int, float)) and not isinstance(escape, bool) and 0.0 <= escape <= 1.0):
        raise ValueError(f"escape must be a probability in [0, 1], got {escape!r}")
    escape_seed = checks.seed(escape_seed, "escape_seed")
    trace = np.zeros((max_steps + 1, n), dtype=np.int64)
    visited = np.zeros(q.shape[0], dtype=np.bool_)
    rng = np.array([escape_seed], dtype=np.uint64)
    t, status, culprit, livelocks, first = kernels.policy_episode(
        q, next_node, manhattan, bay_nodes, dp_nodes, kind, rewards.as_array(),
        pos, p, d, stage, active, qptr, bb, bd, max_steps, float(escape), rng, visited, trace,
        np.zeros(n, dtype=np.int64),
    )
    checks.finite_rows(q, visited)
    failure = ""
    if status == kernels.COLLISION:
        failure = f"collision: robot {culprit} tried to move onto another robot at step {t}"
    elif status == kernels.STEP_CAP:
        failure = f"step cap: not finished within {max_steps} steps"
    run = run_from_positions(library, task.books, trace[: t + 1], max_steps=max_steps, failure=failure,
                             handover=handover)
    return replace(run, livelocks=int(livelocks), first_livelock=int(first), escapes=int(livelocks) if escape > 0 else 0)
