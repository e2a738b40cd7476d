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

Diagonal moves: ``build_mdp(..., moves=8)`` builds the 8-move model of `qlmujoco.diagonal`
(eight headings, turns of 45 degrees, no corner cutting, diagonals sqrt(2) cells long, the
near-obstacle term `RewardWeights.diagonal`); ``moves=4``, this docstring's model, is the default.

Size: the tables hold 41 bytes per state (`MDP_BYTES_PER_STATE`). `build_mdp` computes the size
first and refuses a map whose tables, build temporaries and one Q-table would exceed a memory
budget (`estimate_mdp_bytes`, default budget 4 GB): a 100 x 100 map with 8 targets has 10.24
million states and needs about 0.74 GB.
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
        diagonal: extra on a diagonal move next to an obstacle (8-move model only,
            `qlmujoco.diagonal`; ``--diagonal-penalty W`` is ``diagonal = -W``), <= 0. Left out
            of `to_dict` when 0, so the orthogonal model's records and keys are as before.
    """

    step: float = -1.0
    turn: float = -4.55
    collision: float = -100.0
    target: float = 100.0
    diagonal: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ValueError(f"RewardWeights.{name} must be a finite number, got {value!r}")
        if self.diagonal > 0:
            raise ValueError(f"RewardWeights.diagonal is a penalty and must be <= 0, got {self.diagonal!r}")

    @classmethod
    def preset(cls, name: str) -> "RewardWeights":
        """``"lars2023"`` (eq. 2.6: -1, -4.55, -100, +100) or ``"cba2022"`` (eq. 2.2: -1, -2, -10, +10)."""
        try:
            return REWARD_PRESETS[name]
        except KeyError:
            raise ValueError(f"unknown reward preset {name!r}; choose from {sorted(REWARD_PRESETS)}") from None

    def to_dict(self) -> dict[str, float]:
        out = asdict(self)
        if out["diagonal"] == 0:
            del out["diagonal"]
        return out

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
        moves: the action model, 4 (orthogonal, 4 headings) or 8 (`qlmujoco.diagonal`, 8 headings).
        action_cost: float64 (S, 3), the cost (negated reward, a target's aside) of each action
            that does not collide, for the 8-move model whose forward cost depends on the move;
            None for the 4-move model (forward ``-step``, turn ``-(step + turn)``).
    """

    grid_map: GridMap
    weights: RewardWeights
    next_state: np.ndarray
    reward: np.ndarray
    collision: np.ndarray
    terminal: np.ndarray
    valid: np.ndarray
    moves: int = 4
    action_cost: np.ndarray | None = None

    @property
    def n_headings(self) -> int:
        """Headings per cell: 4, or 8 in the 8-move model."""
        return self.moves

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
        return ((row * self.grid_map.cols + col) * self.n_headings + heading) * self.n_masks + visited

    def decode(self, state: int) -> tuple[int, int, int, int]:
        """(row, col, heading, visited bits) of a dense index."""
        state, visited = divmod(int(state), self.n_masks)
        cell, heading = divmod(state, self.n_headings)
        row, col = divmod(cell, self.grid_map.cols)
        return row, col, heading, visited

    def start_state(self, row: int, col: int, heading: int) -> int:
        """State of a robot placed at (row, col, heading) before any action: the bit of a target
        under the start cell is set at once."""
        if not self.grid_map.is_free((row, col)):
            raise ValueError(f"start cell {(row, col)} is not a free cell of {self.grid_map.name}")
        if heading not in range(self.n_headings):
            raise ValueError(f"heading must be 0..{self.n_headings - 1}, got {heading}")
        k = self.grid_map.target_index((row, col))
        return self.encode(row, col, heading, 0 if k is None else 1 << k)

    def evaluation_starts(self) -> np.ndarray:
        """Start states from every free cell and all four headings, int64 (n, ) in row-major,
        heading order: the set every table of the dissertation averages over (in the 8-move model
        the four orthogonal headings 0, 2, 4, 6, so that both models start from the same poses)."""
        step = self.n_headings // N_HEADINGS
        return np.array(
            [self.start_state(r, c, step * h) for r, c in self.grid_map.free_cells for h in range(N_HEADINGS)],
            dtype=np.int64,
        )


TURN8_SHARE = 0.5
"""Share of a 90-degree turn's reward (``step + turn``) that one 45-degree turn of the 8-move model
pays: a 90-degree turn there is two turn actions (two steps of the MDP) and costs what the
orthogonal model's one 90-degree turn costs, so the 8-move model's actions contain the orthogonal
model's at the same cost and its optimum can only be cheaper."""

MDP_BYTES_PER_STATE = 4 * N_ACTIONS + 8 * N_ACTIONS + N_ACTIONS + 2
"""Bytes the tables hold per state: next_state int32, reward float64 and collision bool per
action, terminal and valid bool (41)."""
BUILD_BYTES_PER_STATE = 4 + 2 + 1
"""Extra bytes per state that `build_mdp` holds at its peak: an int32, a uint16 and a bool
temporary over every state."""
BUILD_BYTES_PER_CELL_HEADING = 32
"""Bytes per (cell, heading) of the build's per-pose arrays at its peak (measured with
tracemalloc: 28 on a one-target map, where they weigh most)."""
Q_BYTES_PER_STATE = 8 * N_ACTIONS
"""Bytes per state of one float64 Q-table (24)."""
MAX_TABULAR_TARGETS = 16
"""Most targets the tables hold: the visited set is a uint16 bit set (and 2**K blocks of states
per pose). Maps with more targets are for `qlmujoco.tour`."""
DEFAULT_MEMORY_BUDGET_BYTES = 4 * 10**9
"""Default ceiling (4 GB) on `estimate_mdp_bytes` for `build_mdp`."""


def n_states_of(grid_map: GridMap, moves: int = 4) -> int:
    """Dense state count: rows * cols * headings (4, or 8 with ``moves=8``) * 2**targets."""
    return grid_map.rows * grid_map.cols * moves * (1 << grid_map.n_targets)


def estimate_mdp_bytes(grid_map: GridMap, moves: int = 4) -> int:
    """Bytes that building the MDP of ``grid_map`` and training one Q-table on it hold at their
    peak: the tables, the build's temporaries and one float64 Q-table, computed before anything
    is allocated."""
    n_cell_headings = grid_map.rows * grid_map.cols * moves
    per_state = MDP_BYTES_PER_STATE + BUILD_BYTES_PER_STATE + Q_BYTES_PER_STATE + (8 * N_ACTIONS if moves == 8 else 0)
    return n_states_of(grid_map, moves) * per_state + n_cell_headings * BUILD_BYTES_PER_CELL_HEADING


def check_mdp_size(grid_map: GridMap, memory_budget_bytes: float = DEFAULT_MEMORY_BUDGET_BYTES, moves: int = 4) -> int:
    """The MDP's state count, after checking that it fits int32 indices and ``memory_budget_bytes``.

    Raises:
        ValueError: naming the map, the states and the bytes, when the MDP would not fit (more
            than `MAX_TABULAR_TARGETS` targets, int32 indices or the budget).
    """
    n_states, need = n_states_of(grid_map, moves), estimate_mdp_bytes(grid_map, moves)
    size = (
        f"map {grid_map.name!r} ({grid_map.rows} x {grid_map.cols} cells, {grid_map.n_targets} targets) "
        f"has {n_states:,} states"
    )
    if grid_map.n_targets > MAX_TABULAR_TARGETS:
        raise ValueError(f"{size}: the tabular MDP's visited set holds at most {MAX_TABULAR_TARGETS} targets")
    if n_states >= 2**31:
        raise ValueError(f"{size}: more than the 2**31 - 1 that int32 state indices hold")
    check_memory_budget(size, need, memory_budget_bytes, "a smaller map or fewer targets")
    return n_states


def check_memory_budget(size: str, need: int, memory_budget_bytes: float, smaller: str,
                        error: type[ValueError] = ValueError) -> None:
    """Raise ``error`` with the memory-budget message when ``need`` bytes exceed the budget.

    The one wording of every size check (the single-robot MDP here, the fleet's library in
    `qlmujoco.fleet.layout`): ``size`` says what is being built, ``smaller`` what to use instead.
    """
    if need > memory_budget_bytes:
        raise error(
            f"{size}; its tables and one Q-table need about {need / 1e9:.2f} GB "
            f"({need:,} bytes), above the memory budget of {memory_budget_bytes / 1e9:.2f} GB: use "
            f"{smaller}, or pass a larger memory_budget_bytes"
        )


def build_mdp(
    grid_map: GridMap,
    weights: RewardWeights | str = "lars2023",
    memory_budget_bytes: float = DEFAULT_MEMORY_BUDGET_BYTES,
    moves: int = 4,
) -> MDP:
    """Tabulate the MDP of ``grid_map`` under ``weights`` (a `RewardWeights` or a preset name).

    The size is checked first (`check_mdp_size`): a map whose tables and one Q-table would need
    more than ``memory_budget_bytes`` (default 4 GB) is refused before anything is allocated.
    The tables are filled as (cell x heading, visited set, action) blocks, so that the build
    needs only `BUILD_BYTES_PER_STATE` beyond the tables. ``moves=8`` builds the 8-move model
    (`qlmujoco.diagonal`); a non-zero ``weights.diagonal`` needs it.
    """
    from .diagonal import check_moves, forward_steps8

    if isinstance(weights, str):
        weights = RewardWeights.preset(weights)
    moves = check_moves(moves)
    if moves == 4 and weights.diagonal != 0:
        raise ValueError(f"a diagonal penalty ({weights.diagonal!r}) needs the 8-move model (moves=8)")
    n_states = check_mdp_size(grid_map, memory_budget_bytes, moves)
    n_masks = 1 << grid_map.n_targets
    step = _forward_steps(grid_map) if moves == 4 else forward_steps8(grid_map, weights)
    masks = np.arange(n_masks, dtype=np.uint16)[None, :]
    shape = (step.n_cell_headings, n_masks, N_ACTIONS)
    next_state = np.empty(shape, dtype=np.int32)
    reward = np.empty(shape, dtype=np.float64)
    collision = np.zeros(shape, dtype=bool)

    # Forward: the cell ahead (or this one when blocked), the target bit of that cell added.
    gained = np.bitwise_and(step.fwd_bit[:, None], ~masks)  # uint16 temporary
    np.add(np.bitwise_or(masks, step.fwd_bit[:, None], dtype=np.int32), step.fwd_base[:, None], out=next_state[:, :, FORWARD])
    np.multiply(gained != 0, weights.target, out=reward[:, :, FORWARD])
    del gained
    reward[:, :, FORWARD] += (weights.step + weights.collision * step.blocked if step.fwd_reward is None
                              else step.fwd_reward)[:, None]
    collision[:, :, FORWARD] = step.blocked[:, None]
    # Turns: same cell and visited set, heading +1 (left) or -1 (right).
    np.add(step.left_base[:, None], masks, out=next_state[:, :, LEFT], casting="unsafe")
    np.add(step.right_base[:, None], masks, out=next_state[:, :, RIGHT], casting="unsafe")
    reward[:, :, LEFT:] = weights.step + weights.turn if moves == 4 else TURN8_SHARE * (weights.step + weights.turn)

    full = n_masks - 1
    terminal = np.zeros(shape[:2], dtype=bool)
    terminal[:, full] = True
    own = (np.arange(step.n_cell_headings, dtype=np.int64) * n_masks + full).astype(np.int32)
    next_state[:, full, :] = own[:, None]
    reward[:, full, :] = 0.0
    collision[:, full, :] = False
    valid = (np.bitwise_and(masks, step.cell_bit[:, None]) == step.cell_bit[:, None]) & step.free[:, None]

    tables = [a.reshape(n_states, *a.shape[2:]) for a in (next_state, reward, collision, terminal, valid)]
    action_cost = None
    if step.fwd_cost is not None:
        cost = np.empty(shape, dtype=np.float64)
        cost[:, :, FORWARD] = step.fwd_cost[:, None]
        cost[:, :, LEFT:] = TURN8_SHARE * weights.turn_cost
        cost[:, full, :] = 0.0
        action_cost = cost.reshape(n_states, N_ACTIONS)
        tables.append(action_cost)
    for a in tables:
        a.setflags(write=False)
    return MDP(grid_map, weights, *tables[:5], moves=moves, action_cost=action_cost)


@dataclass(frozen=True)
class _ForwardSteps:
    """Per (cell, heading), in dense order: what a forward move does, and the turn targets.

    Attributes:
        n_cell_headings: rows * cols * headings.
        fwd_base: int32, dense index (visited set 0) of the pose after a forward move.
        fwd_bit: uint16, target bit of the cell a forward move enters (0 if none or blocked).
        blocked: bool, the forward move is blocked (obstacle or border).
        left_base, right_base: int32, dense index (visited set 0) after a left / right turn.
        cell_bit: uint16, target bit of this cell; free: bool, this cell is free.
        fwd_reward, fwd_cost: float64, the forward move's reward before a target's and its cost
            (inf where blocked), set by `diagonal.forward_steps8`; None in the 4-move model, whose
            forward reward is ``step + collision * blocked``.
    """

    n_cell_headings: int
    fwd_base: np.ndarray
    fwd_bit: np.ndarray
    blocked: np.ndarray
    left_base: np.ndarray
    right_base: np.ndarray
    cell_bit: np.ndarray
    free: np.ndarray
    fwd_reward: np.ndarray | None = None
    fwd_cost: np.ndarray | None = None


def _forward_steps(grid_map: GridMap, drow=HEADING_DROW, dcol=HEADING_DCOL) -> _ForwardSteps:
    """`_ForwardSteps` for the headings whose cell steps are ``drow``, ``dcol`` (the 4-move model's
    by default; `qlmujoco.diagonal` passes its eight): a heading with both steps non-zero is a
    diagonal, blocked also when either cell it cuts past is an obstacle (no corner cutting)."""
    rows, cols, n_masks, n_headings = grid_map.rows, grid_map.cols, 1 << grid_map.n_targets, len(drow)
    obstacles = grid_map.obstacles
    r, c, h = (a.reshape(-1) for a in np.meshgrid(np.arange(rows), np.arange(cols), np.arange(n_headings), indexing="ij"))
    target_bit = np.zeros((rows, cols), dtype=np.uint16)
    for i, cell in enumerate(grid_map.targets):
        target_bit[cell] = 1 << i
    dr, dc = np.asarray(drow)[h], np.asarray(dcol)[h]
    r2, c2 = r + dr, c + dc
    inside = (r2 >= 0) & (r2 < rows) & (c2 >= 0) & (c2 < cols)
    rc, cc = np.clip(r2, 0, rows - 1), np.clip(c2, 0, cols - 1)
    cut = (dr != 0) & (dc != 0) & (obstacles[rc, c] | obstacles[r, cc])
    blocked = ~inside | obstacles[rc, cc] | cut
    r_fwd, c_fwd = np.where(blocked, r, r2), np.where(blocked, c, c2)

    def base(r_, c_, h_):
        return (((r_ * cols + c_) * n_headings + h_) * n_masks).astype(np.int32)

    return _ForwardSteps(
        n_cell_headings=r.size,
        fwd_base=base(r_fwd, c_fwd, h),
        fwd_bit=np.where(blocked, 0, target_bit[r_fwd, c_fwd]).astype(np.uint16),
        blocked=blocked,
        left_base=base(r, c, (h + 1) % n_headings),
        right_base=base(r, c, (h - 1) % n_headings),
        cell_bit=target_bit[r, c],
        free=~obstacles[r, c],
    )
