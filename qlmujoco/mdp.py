"""The single-agent multi-goal MDP of dissertation sections 2.1.1 and 2.2.2, as dense tables.

State ``s = [row, col, heading, g_1 .. g_K]`` (eq. 2.1) is encoded as the integer

    index = ((row * cols + col) * 4 + heading) * 2**K + visited

where bit ``i`` of ``visited`` is set once target ``i`` has been reached. Every cell gets its block
of indices, obstacles included, so a 16 x 10 map with 4 targets has 16*10*4*16 = 10,240 states, the
count the dissertation gives. Actions: 0 forward one cell, 1 turn left (+90 degrees), 2 turn right.

Dynamics: a forward move into an obstacle or across the grid border leaves the robot where it was
and is a collision. Reaching an unvisited target sets its bit. A state whose every bit is set is
terminal; in the tables it loops to itself with reward 0.

Reward (eq. 2.2 and 2.6): ``step`` on every action, plus ``turn`` on turns, ``collision`` on
collisions and ``target`` on each newly visited target. The learners, the exact solvers and the
environment all read the same `MDP` tables.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .grid import HEADING_DCOL, HEADING_DROW, GridMap

FORWARD, LEFT, RIGHT = 0, 1, 2
N_ACTIONS = 3
N_HEADINGS = 4
ACTION_NAMES = ("forward", "left", "right")


@dataclass(frozen=True)
class RewardWeights:
    """Reward terms, each added when its event happens (the signs are part of the value).

    Attributes:
        step: on every action (the living penalty).
        turn: extra on a 90-degree turn.
        collision: extra on a forward move blocked by an obstacle or the border.
        target: extra on reaching a target not yet visited.
    """

    step: float = -1.0
    turn: float = -4.55
    collision: float = -100.0
    target: float = 100.0

    @classmethod
    def preset(cls, name: str) -> "RewardWeights":
        """``"lars2023"`` (eq. 2.6: -1, -4.55, -100, +100) or ``"cba2022"`` (eq. 2.2: -1, -2, -10, +10)."""
        try:
            return REWARD_PRESETS[name]
        except KeyError:
            raise ValueError(f"unknown reward preset {name!r}; choose from {sorted(REWARD_PRESETS)}") from None

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @property
    def forward_cost(self) -> float:
        """Cost (negated reward) of a forward move that does not collide."""
        return -self.step

    @property
    def turn_cost(self) -> float:
        """Cost (negated reward) of a 90-degree turn."""
        return -(self.step + self.turn)


REWARD_PRESETS = {
    "lars2023": RewardWeights(step=-1.0, turn=-4.55, collision=-100.0, target=100.0),
    "cba2022": RewardWeights(step=-1.0, turn=-2.0, collision=-10.0, target=10.0),
}


@dataclass(frozen=True, eq=False)
class MDP:
    """Dense transition and reward tables of the multi-goal MDP on one map.

    Attributes:
        grid_map: the map.
        weights: the reward weights.
        next_state: int32 (S, 3), the state each action leads to.
        reward: float64 (S, 3), the reward of each action.
        collision: bool (S, 3), True where the action is a blocked forward move.
        terminal: bool (S,), True where every target has been visited.
        valid: bool (S,), True for states the robot can be in: a free cell, with the bit of the
            target under it (if any) set.
    """

    grid_map: GridMap
    weights: RewardWeights
    next_state: np.ndarray
    reward: np.ndarray
    collision: np.ndarray
    terminal: np.ndarray
    valid: np.ndarray

    @property
    def n_states(self) -> int:
        return self.next_state.shape[0]

    @property
    def n_masks(self) -> int:
        return 1 << self.grid_map.n_targets

    @property
    def full_mask(self) -> int:
        return self.n_masks - 1

    def encode(self, row: int, col: int, heading: int, visited: int) -> int:
        """Dense index of state (row, col, heading, visited bits)."""
        return ((row * self.grid_map.cols + col) * N_HEADINGS + heading) * self.n_masks + visited

    def decode(self, state: int) -> tuple[int, int, int, int]:
        """(row, col, heading, visited bits) of a dense index."""
        state, visited = divmod(int(state), self.n_masks)
        cell, heading = divmod(state, N_HEADINGS)
        row, col = divmod(cell, self.grid_map.cols)
        return row, col, heading, visited

    def start_state(self, row: int, col: int, heading: int) -> int:
        """State of a robot placed at (row, col, heading) before any action: the bit of a target
        under the start cell is set at once."""
        if not self.grid_map.is_free((row, col)):
            raise ValueError(f"start cell {(row, col)} is not a free cell of {self.grid_map.name}")
        if heading not in range(N_HEADINGS):
            raise ValueError(f"heading must be 0..3, got {heading}")
        k = self.grid_map.target_index((row, col))
        return self.encode(row, col, heading, 0 if k is None else 1 << k)

    def evaluation_starts(self) -> np.ndarray:
        """Start states from every free cell and all four headings, int64 (n, ) in row-major,
        heading order: the set every table of the dissertation averages over."""
        return np.array(
            [self.start_state(r, c, h) for r, c in self.grid_map.free_cells for h in range(N_HEADINGS)],
            dtype=np.int64,
        )


def build_mdp(grid_map: GridMap, weights: RewardWeights | str = "lars2023") -> MDP:
    """Tabulate the MDP of ``grid_map`` under ``weights`` (a `RewardWeights` or a preset name)."""
    if isinstance(weights, str):
        weights = RewardWeights.preset(weights)
    rows, cols, k = grid_map.rows, grid_map.cols, grid_map.n_targets
    n_masks = 1 << k
    r, c, h, m = np.meshgrid(
        np.arange(rows), np.arange(cols), np.arange(N_HEADINGS), np.arange(n_masks), indexing="ij"
    )
    r, c, h, m = (a.reshape(-1) for a in (r, c, h, m))

    def index(r_, c_, h_, m_):
        return ((r_ * cols + c_) * N_HEADINGS + h_) * n_masks + m_

    target_bit = np.zeros((rows, cols), dtype=np.int64)
    for i, cell in enumerate(grid_map.targets):
        target_bit[cell] = 1 << i
    free = ~grid_map.obstacles
    full = n_masks - 1
    terminal = m == full
    valid = free[r, c] & ((m & target_bit[r, c]) == target_bit[r, c])

    drow = np.asarray(HEADING_DROW)[h]
    dcol = np.asarray(HEADING_DCOL)[h]
    r2, c2 = r + drow, c + dcol
    inside = (r2 >= 0) & (r2 < rows) & (c2 >= 0) & (c2 < cols)
    r2c, c2c = np.clip(r2, 0, rows - 1), np.clip(c2, 0, cols - 1)
    blocked = ~inside | grid_map.obstacles[r2c, c2c]
    r_fwd = np.where(blocked, r, r2c)
    c_fwd = np.where(blocked, c, c2c)
    m_fwd = m | target_bit[r_fwd, c_fwd]

    n_states = rows * cols * N_HEADINGS * n_masks
    next_state = np.empty((n_states, N_ACTIONS), dtype=np.int32)
    reward = np.empty((n_states, N_ACTIONS), dtype=np.float64)
    collision = np.zeros((n_states, N_ACTIONS), dtype=bool)

    next_state[:, FORWARD] = index(r_fwd, c_fwd, h, m_fwd)
    next_state[:, LEFT] = index(r, c, (h + 1) % N_HEADINGS, m)
    next_state[:, RIGHT] = index(r, c, (h - 1) % N_HEADINGS, m)
    new_targets = np.array([bin(x).count("1") for x in range(n_masks)])[m_fwd & ~m]
    reward[:, FORWARD] = weights.step + weights.collision * blocked + weights.target * new_targets
    reward[:, LEFT] = weights.step + weights.turn
    reward[:, RIGHT] = weights.step + weights.turn
    collision[:, FORWARD] = blocked

    states = np.arange(n_states)
    next_state[terminal] = states[terminal, None]
    reward[terminal] = 0.0
    collision[terminal] = False

    for a in (next_state, reward, collision, terminal, valid):
        a.setflags(write=False)
    return MDP(grid_map, weights, next_state, reward, collision, terminal, valid)
