"""State, actions and reward of the fleet (dissertation section 3.2), and every rule the text leaves open.

State (eq. 3.1): ``s = (r, p, d, a, s_f, s_b, s_l, s_r)`` with ``r`` the robot's node (floor
included), ``p`` its book's pick-up bay, ``d`` its delivery point, ``a`` its task stage (TO_BAY,
CARRY, RETURN) and four bits for another robot on the node one move up, down, left and right
(through a channel too). Dense index (`kernels.encode`)::

    index = (((node * n_bays + p) * n_delivery + d) * 3 + a) * 16 + bits,  bit k <-> action k

Count for the library: 106 nodes x 5 bays x 15 delivery points = 7,950 (Table 7's single-robot
count for one stage, bits zero) and x 3 stages x 16 bit patterns = 381,600 (Table 7's
multi-agent count; the text's "381,000" in section 3.2.2 is a typo of it). Not all are
reachable: a bit is never set towards a shelf or the border (`reachable_state_count`).

Actions: up, down, left, right, wait (0..4); `layout.Library.available`.

Reward per robot and step (eq. 3.5), `Rewards`: ``step`` (-1) always; ``-D_M / (2 N_cells)``
with D_M (`layout.Library.manhattan`) from the node reached to the goal of the stage the robot
was in when it acted (its bay, its delivery point, the nearest bay), so 0 on arrival;
``wait`` (-6) when the robot chose to wait; ``collision`` (-150) when it tried to move onto
another robot (it stays where it was); ``pickup`` (+50), ``delivery`` (+100), ``finish``
(+150, on reaching a bay with no book left).

RULES the text leaves open, chosen here (and nowhere else):

1. N_cells = 27, so that the distance term is ``-D_M / 54`` as in the authors' code (their
   ``distance / (2 * (2 * row + row))``); the text does not define N_cells. Halved (13.5),
   doubled (54) or all 162 cells, the success rates move within the spread between training
   seeds (docs/library_fleet.md; ``python -m experiments.library_multiagent --n-cells X`` measures it).
2. D_M across floors goes through the nearest channel, the ride counting as one move (layout).
   The authors' code stacks the floors into one 18 x 9 grid and takes the plain Manhattan
   distance on it, without the detour to the channel (`stacked_manhattan`; ``--distance
   stacked`` of the study measures it, docs/library_fleet.md).
3. Decisions are sequential within a step, in robot index order (section 3.4's video: "the
   yellow robot making a choice, followed by the blue robot's decision"; the authors' code does
   the same): robot i observes its state after robots 0..i-1 have moved and moves at once. So
   the lower index has priority: when two robots want one node or each other's nodes, the first
   takes it, and the second sees it taken (a neighbour bit) and decides again - waiting is one
   of its actions. Moving onto a node a robot stands on is a collision: the robot stays
   (reward -150 in training; the run fails in evaluation). Two robots can never share a node or
   swap. (With simultaneous decisions and a wait-on-conflict rule, tried first, two face-to-face
   robots stepped back and forth in step forever: 19 % success for 2 robots against 90 %.)
4. A robot that finishes keeps its node until the end of that step, then leaves the floor.
5. Queue rule: `tasks.QUEUE_RULE`. Events fire on standing on the goal, at time 0 too; a
   robot that finishes leaves the floor (as in the authors' code) and blocks nobody.
6. A robot that never got a book carries the bay and delivery indices 0 in its state.
7. Stage 4 explores with a constant epsilon 0.2 (the authors' ``set_ep(.2, .2, 1)``;
   Table 4 covers stages 1 to 3 only). gamma = 0.9 (Table 4); the authors' code used 0.99,
   with which our single robot finishes 6 % of the streams (``--gamma 0.99``).
8. Training episodes stop after `MAX_TRAIN_STEPS` single-robot or `MAX_FLEET_STEPS` fleet steps
   (the authors' training loop had no cap: it spun forever when robots never finished).
9. Curriculum levels, sources and transfers, stage 4's budget, the convergence certificate:
   `train.RULES`.

DEPARTURES from the authors' code (Hiago013/rl-multiagent-transfer, read for this;
docs/library_fleet.md gives each one's measured effect where there is one):

- Hand-over after a floor-1 delivery: theirs (evaluation, ``view.py`` with ``multi_agent.step``:
  ``if flag == 2 and gp < 81``) hands the next book out on the first floor-0 cell, ours at the
  delivery point; ``tasks.HANDOVER_RULES`` has both (``--handover authors``). Their training
  loop hands it out at once, as ours.
- Bootstrap at a delivery: theirs from the returning state, ours from the next book's to-bay
  state (`train` RULES 12; ``--delivery-bootstrap authors``).
- The bootstrap's max: theirs over all five actions, the unavailable ones left at 0
  (``np.max(q_table[state_, :])``), ours over the available ones. Not measured.
- Curriculum: theirs confines the robot with temporary obstacles (``FECHAMENTOS``) and defines
  levels as row bands of the stacked 18 x 9 grid, ours by shortest-path distance to the goal
  (`train` RULES 1); their pick-up prior T4 is the fixed vector (-60, -40, -40, -40, -60)
  (``transfer.from_to_reverse``), ours 80 % of the central bay's values. Not measured.
- Collision: theirs moves the robot onto the other's cell with a penalty of the stage's goal
  reward (``kg``; half again while returning) and its evaluation then hangs (``while True``),
  ours keeps the robot where it was with -150 (eq. 3.5's r_c) and fails the run (RULES 3).
- Stage-4 books: theirs 4, 6 and 8 (each robot's first book plus 2, 3, 4 queued), Table 5's 3,
  4 and 5 here (``--stage4-books authors``). Their committed ``training.py`` loops over levels
  ``range(0, 42)``, so its stage-4 branches (42 to 44) do not run as committed.
- Queued books: theirs take the bays in a fixed order (``GridWorld.generate_demand``:
  0, 4, 1, 3, 2, 1, 3, 2, 4, 0 off a stack), ours uniform (`tasks.book_stream`;
  ``--bay-order authors`` serves theirs, `tasks.AUTHORS_BAY_ORDER`). Measured: steps per robot
  and the lower bound move by less than 0.3 % (docs/chapter3_claims.md).
- Ties of the greedy choice: theirs the first best in (down, up, right, left, wait), ours
  waiting first, then up, down, left, right (`kernels._best_available`). Not measured here.
- D_M across floors: theirs on the stacked grid without the detour to the channel
  (`stacked_manhattan`, ``--distance stacked``), ours through the nearest channel (RULES 2).
- gamma: theirs 0.99, Table 4's 0.9 here (RULES 7, ``--gamma 0.99``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .codes import N_BITS, N_TASK_STAGES
from .kernels import R_COLLISION, R_DELIVERY, R_DISTANCE, R_FINISH, R_PICKUP, R_STEP, R_WAIT
from .layout import Library

MAX_TRAIN_STEPS = 200
MAX_FLEET_STEPS = 500


@dataclass(frozen=True)
class Rewards:
    """Eq. 3.5's terms (signs included); ``n_cells`` is N_cells of eq. 3.4 (RULES 1)."""

    step: float = -1.0
    wait: float = -6.0
    collision: float = -150.0
    pickup: float = 50.0
    delivery: float = 100.0
    finish: float = 150.0
    n_cells: float = 27.0

    def as_array(self) -> np.ndarray:
        """float (7,), in the kernels' R_* order."""
        out = np.zeros(7, dtype=np.float64)
        for i, v in ((R_STEP, self.step), (R_WAIT, self.wait), (R_COLLISION, self.collision),
                     (R_PICKUP, self.pickup), (R_DELIVERY, self.delivery), (R_FINISH, self.finish),
                     (R_DISTANCE, self.n_cells)):
            out[i] = v
        return out

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def stacked_manhattan(library: Library) -> np.ndarray:
    """float (N, N): the authors' D_M (``GridWorld.get_reward``): the two floors stacked into one
    grid of ``2 * rows`` rows, floor 1 upside down below floor 0 so that the channel rows meet,
    and the plain Manhattan distance on it, without the detour to a channel (RULES 2 adds it).

    Raises:
        ValueError: the library does not have two floors with its channels on the bottom border.
    """
    sides_ok = library.n_floors == 2 and library.channels and all(r == library.rows - 1 for r, _ in library.channels)
    if not sides_ok:
        raise ValueError(f"{library.name}: the stacked grid needs two floors joined by channels on the bottom row")
    f, r, c = (library.cells[:, i] for i in range(3))
    row = np.where(f == 0, r, 2 * library.rows - 1 - r)
    return (np.abs(row[:, None] - row[None, :]) + np.abs(c[:, None] - c[None, :])).astype(np.float64)


def n_states(library: Library) -> int:
    """Size of the dense state space (381,600 for the library)."""
    return library.n_nodes * len(library.bays) * len(library.delivery) * N_TASK_STAGES * N_BITS


def single_stage_states(library: Library) -> int:
    """States of one task stage with no robot around (Table 7's 7,950)."""
    return library.n_nodes * len(library.bays) * len(library.delivery)


def encode(library: Library, node: int, p: int, d: int, stage: int, bits: int = 0) -> int:
    """Dense index of a state (the kernels' `encode`, for Python callers)."""
    nb, nd = len(library.bays), len(library.delivery)
    if not (0 <= node < library.n_nodes and 0 <= p < nb and 0 <= d < nd and 0 <= stage < N_TASK_STAGES and 0 <= bits < N_BITS):
        raise ValueError(f"state component out of range: node {node}, p {p}, d {d}, stage {stage}, bits {bits}")
    return (((node * nb + p) * nd + d) * N_TASK_STAGES + stage) * N_BITS + bits


def decode(library: Library, state: int) -> tuple[int, int, int, int, int]:
    """(node, p, d, stage, bits) of a dense index."""
    state, bits = divmod(int(state), N_BITS)
    state, stage = divmod(state, N_TASK_STAGES)
    state, d = divmod(state, len(library.delivery))
    node, p = divmod(state, len(library.bays))
    return node, p, d, stage, bits


def reachable_state_count(library: Library) -> int:
    """States whose bits are set only towards available moves (the others never occur)."""
    moves = library.available[:, :4].sum(axis=1)
    return int((2 ** moves).sum()) * len(library.bays) * len(library.delivery) * N_TASK_STAGES
