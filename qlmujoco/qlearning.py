"""Tabular Q-learning for the multi-goal MDP (dissertation Algorithms 1 and 2).

Update (eq. 2.4 / 2.5)::

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * max_a' Q(s', a') - Q(s, a))

with epsilon-greedy action choice, epsilon falling linearly from 1.0 to 0.1 over the episode
budget (eq. 2.3 / 2.7), and exploring starts. Two schedules:

* ``lars2023`` (Algorithm 2): 50,000 episodes; every 5,000 episodes the set of start states
  that have not converged is recomputed (a state has converged when the greedy rollout from it
  visits every target without collision within the step cap) and the following episodes start
  from that set, uniformly, until the next check; from a random state when the set is empty.
* ``cba2022`` (Algorithm 1): 80,000 episodes, a random start every episode.

Two options serve the scaling study (both off in the schedules): ``stop_when_converged`` ends
training at the first check that finds every state converged (Algorithm 2 runs on to its budget),
and ``epsilon_decay_episodes`` lets epsilon reach its final value after that many episodes and stay
there, so that the exploration schedule does not depend on the budget.

A convergence check classifies every state at once (`greedy_outcomes`): the greedy policy is a
function from state to state, so following it from each state and memoising where it ends costs
one visit per state, instead of one rollout per state. It finds exactly the states a rollout from
each would find failing.

"Random state" means uniform over the MDP's valid, non-terminal states (any free cell, heading and
visited set consistent with the cell). The training loop is compiled with numba; its random numbers
come from a seeded splitmix64 generator inside the loop, so the same seed gives a bit-identical
Q-table on every machine.

Reference: Watkins and Dayan (1992), "Q-learning", Machine Learning 8, 279-292.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path as FilePath

import numba
import numpy as np

from .files import atomic_output
from .mdp import MDP, N_ACTIONS, RewardWeights

ROLLOUT_OK, ROLLOUT_COLLISION, ROLLOUT_CYCLE, ROLLOUT_STEP_CAP = 0, 1, 2, 3
ROLLOUT_REASONS = {
    ROLLOUT_COLLISION: "the greedy policy collides",
    ROLLOUT_CYCLE: "the greedy policy cycles",
    ROLLOUT_STEP_CAP: "step cap reached before every target was visited",
}


@dataclass(frozen=True)
class QLearningConfig:
    """Hyper-parameters of one training run.

    Attributes:
        episodes: episode budget.
        alpha: learning rate.
        gamma: discount factor.
        epsilon_start, epsilon_end: epsilon at the first episode and (linearly) after the last.
        check_every: episodes between convergence checks (``lars2023`` exploring starts), or
            None for a random start every episode (``cba2022``).
        max_steps: step cap of a training episode and of a greedy rollout.
        epsilon_decay_episodes: episodes over which epsilon falls from ``epsilon_start`` to
            ``epsilon_end`` (held there after); None: the whole budget, as eq. 2.7.
        stop_when_converged: end training after the first convergence check that finds every
            state converged (needs ``check_every``); a final check then also follows the last block.
        check_growth: None for a check every ``check_every`` episodes; a fraction g for checks
            ``max(check_every, g * episodes done)`` apart (rounded down to whole ``check_every``),
            so that long runs are checked at a constant relative resolution.
    """

    episodes: int = 50_000
    alpha: float = 0.1
    gamma: float = 0.99
    epsilon_start: float = 1.0
    epsilon_end: float = 0.1
    check_every: int | None = 5_000
    max_steps: int = 200
    epsilon_decay_episodes: int | None = None
    stop_when_converged: bool = False
    check_growth: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.stop_when_converged, bool):
            raise ValueError(f"QLearningConfig.stop_when_converged must be True or False, got {self.stop_when_converged!r}")
        for name in ("episodes", "check_every", "max_steps", "epsilon_decay_episodes"):
            value = getattr(self, name)
            if not (value is None and name in ("check_every", "epsilon_decay_episodes")) and (
                isinstance(value, bool) or not isinstance(value, (int, np.integer))
            ):
                raise ValueError(f"QLearningConfig.{name} must be an integer, got {value!r}")
        checks = {
            "episodes": self.episodes >= 1,
            "alpha": 0 < self.alpha <= 1,
            "gamma": 0 <= self.gamma <= 1,
            "epsilon_start": 0 <= self.epsilon_start <= 1,
            "epsilon_end": 0 <= self.epsilon_end <= 1,
            "check_every": self.check_every is None or self.check_every >= 1,
            "max_steps": self.max_steps >= 1,
            "epsilon_decay_episodes": self.epsilon_decay_episodes is None or self.epsilon_decay_episodes >= 1,
            "stop_when_converged": not self.stop_when_converged or self.check_every is not None,
            "check_growth": self.check_growth is None or (self.check_every is not None and 0 < self.check_growth <= 1),
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"QLearningConfig.{name} out of range: {getattr(self, name)!r}")

    @classmethod
    def preset(cls, name: str, **overrides) -> "QLearningConfig":
        """``"lars2023"`` or ``"cba2022"``, with any field overridden by keyword."""
        try:
            return replace(SCHEDULES[name], **overrides)
        except KeyError:
            raise ValueError(f"unknown schedule {name!r}; choose from {sorted(SCHEDULES)}") from None


SCHEDULES = {
    "lars2023": QLearningConfig(episodes=50_000, check_every=5_000),
    "cba2022": QLearningConfig(episodes=80_000, check_every=None),
}


@dataclass(frozen=True, eq=False)
class TrainingResult:
    """A trained Q-table with how it was made.

    Attributes:
        q: float64 (S, 3), the Q-table over the MDP's dense state index.
        returns: float64 (episodes,), undiscounted return of each training episode.
        starts: int64 (episodes,), the start state of each episode (-1 where none could start);
            None for a table read by `load_table`.
        checks: (episode, not-converged start states) at each convergence check.
        config: the hyper-parameters.
        weights: the reward weights.
        map_hash: `GridMap.content_hash` of the map it was trained on.
        map_name: the map's name.
        seed: the seed.
        version: qlmujoco version that trained it.
        lengths: int32 (episodes,), the actions of each training episode; None for a table read
            by `load_table`.
        check_seconds: wall time spent in the convergence checks, s (0 for a loaded table).
        moves: the MDP's action model, 4 or 8 (`qlmujoco.diagonal`); in the metadata only when 8.
    """

    q: np.ndarray
    returns: np.ndarray
    checks: tuple[tuple[int, int], ...]
    config: QLearningConfig
    weights: RewardWeights
    map_hash: str
    map_name: str
    seed: int
    version: str = field(default="")
    starts: np.ndarray | None = field(default=None)
    lengths: np.ndarray | None = field(default=None)
    check_seconds: float = 0.0
    moves: int = 4

    @property
    def episodes_run(self) -> int:
        """Episodes trained (fewer than the budget when ``stop_when_converged`` stopped early)."""
        return int(self.returns.shape[0])

    @property
    def converged_at(self) -> int | None:
        """Episodes trained when a check first found every state converged; None if none did."""
        return next((episode for episode, count in self.checks if count == 0), None)

    def metadata(self) -> dict:
        return {
            "map_hash": self.map_hash,
            "map_name": self.map_name,
            "weights": self.weights.to_dict(),
            "config": asdict(self.config),
            "seed": self.seed,
            "version": self.version,
            "checks": [list(c) for c in self.checks],
        } | ({} if self.moves == 4 else {"moves": self.moves})


# ----------------------------------------------------------------------------------------------
# Compiled kernels


@numba.njit(cache=True, inline="always")
def _next_random(rng: np.ndarray) -> float:
    """Uniform float in [0, 1) from a splitmix64 stream whose state is ``rng[0]``."""
    rng[0] += np.uint64(0x9E3779B97F4A7C15)
    z = rng[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, inline="always")
def _greedy_action(q: np.ndarray, s: int) -> int:
    best = 0
    for a in range(1, q.shape[1]):
        if q[s, a] > q[s, best]:
            best = a
    return best


@numba.njit(cache=True)
def greedy_rollout(next_state, collision, terminal, q, s0, max_steps, states, actions):
    """Follow the greedy policy of ``q`` from state ``s0``.

    Writes the visited states into ``states`` (``states[0] = s0``) and the actions into
    ``actions``; both need room for ``max_steps + 1`` and ``max_steps`` entries.

    Returns:
        (number of actions taken, status): ROLLOUT_OK when a terminal state is reached,
        ROLLOUT_COLLISION, ROLLOUT_CYCLE (a state repeats: a deterministic policy would loop
        forever) or ROLLOUT_STEP_CAP.

    Raises:
        ValueError: ``s0`` is not a state of the tables, the tables and ``q`` disagree in size,
            or the buffers are too short (checked here because compiled code does not check).
    """
    if not 0 <= s0 < next_state.shape[0]:
        raise ValueError("greedy_rollout: start state outside the MDP's tables")
    if q.shape[0] != next_state.shape[0] or q.shape[1] != next_state.shape[1]:
        raise ValueError("greedy_rollout: Q-table shape differs from the MDP's tables")
    if max_steps < 0 or states.shape[0] < max_steps + 1 or actions.shape[0] < max_steps:
        raise ValueError("greedy_rollout: buffers need max_steps + 1 states and max_steps actions")
    s = s0
    states[0] = s
    for n in range(max_steps):
        if terminal[s]:
            return n, ROLLOUT_OK
        a = _greedy_action(q, s)
        actions[n] = a
        if collision[s, a]:
            states[n + 1] = s
            return n + 1, ROLLOUT_COLLISION
        s = next_state[s, a]
        states[n + 1] = s
        for i in range(n + 1):
            if states[i] == s:
                return n + 1, ROLLOUT_CYCLE
    if terminal[s]:
        return max_steps, ROLLOUT_OK
    return max_steps, ROLLOUT_STEP_CAP


@numba.njit(cache=True)
def _greedy_outcomes(next_state, collision, terminal, q, forward_cost, turn_cost, with_cost):
    """Follow the greedy policy of ``q`` from every state at once, memoising where each ends.

    Returns (steps int32 (S,), cost float64 (S,) or (1,) when not ``with_cost``): the actions
    the greedy rollout from each state takes to reach a terminal state and their cost, or -1 (cost
    inf) where it never does: it collides, or enters a cycle. Each state is walked once.
    """
    n = next_state.shape[0]
    unknown, on_path = -2, -3
    steps = np.full(n, unknown, dtype=np.int32)
    cost = np.full(n if with_cost else 1, np.inf)
    path = np.empty(n, dtype=np.int64)
    path_cost = np.empty(n, dtype=np.float64)
    for s0 in range(n):
        if steps[s0] != unknown:
            continue
        top = 0
        s = s0
        while steps[s] == unknown:
            if terminal[s]:
                steps[s] = 0
                if with_cost:
                    cost[s] = 0.0
                break
            a = _greedy_action(q, s)
            if collision[s, a]:
                steps[s] = -1
                break
            steps[s] = on_path
            path[top] = s
            path_cost[top] = forward_cost if a == 0 else turn_cost
            top += 1
            s = next_state[s, a]
        tail = steps[s]  # on_path: the walk closed a cycle, so nothing on it ever terminates
        tail_cost = cost[s] if with_cost and tail >= 0 else np.inf
        for i in range(top - 1, -1, -1):
            if tail < 0:
                steps[path[i]] = -1
            else:
                tail += 1
                steps[path[i]] = tail
                if with_cost:
                    tail_cost += path_cost[i]
                    cost[path[i]] = tail_cost
    return steps, cost


@numba.njit(cache=True)
def _run_episodes(
    next_state, reward, terminal, q, first, last, episodes, alpha, gamma,
    eps_start, eps_end, max_steps, random_starts, forced_starts, rng, returns, starts, lengths,
):
    """Episodes ``first`` .. ``last - 1``, updating ``q`` in place; epsilon falls linearly from
    ``eps_start`` to ``eps_end`` over ``episodes`` episodes and stays at ``eps_end`` after.

    Each episode starts from a uniformly drawn entry of ``forced_starts`` when it is non-empty,
    else of ``random_starts``; when both are empty no episode can start (every valid state is
    terminal) and each return is 0. The start state of each episode goes into ``starts`` (-1 when
    none), its number of actions into ``lengths``.

    Raises:
        ValueError: ``q`` and the tables disagree in size, the episode range does not fit
            ``returns``, or a start state lies outside the tables.
    """
    n_states, n_actions = q.shape
    if next_state.shape[0] != n_states or reward.shape[0] != n_states or terminal.shape[0] != n_states:
        raise ValueError("_run_episodes: Q-table and MDP tables differ in size")
    if first < 0 or last > returns.shape[0] or last > starts.shape[0] or last > lengths.shape[0] or rng.shape[0] < 1:
        raise ValueError("_run_episodes: episode range outside the returns buffer")
    for episode in range(first, last):
        epsilon = eps_start - (eps_start - eps_end) * episode / episodes if episode < episodes else eps_end
        pool = forced_starts if forced_starts.shape[0] > 0 else random_starts
        if pool.shape[0] == 0:
            returns[episode] = 0.0
            starts[episode] = -1
            lengths[episode] = 0
            continue
        s = pool[int(_next_random(rng) * pool.shape[0])]
        if not 0 <= s < n_states:
            raise ValueError("_run_episodes: start state outside the MDP's tables")
        starts[episode] = s
        total = 0.0
        taken = 0
        for _ in range(max_steps):
            if _next_random(rng) < epsilon:
                a = int(_next_random(rng) * n_actions)
            else:
                a = _greedy_action(q, s)
            s2 = next_state[s, a]
            r = reward[s, a]
            future = 0.0
            if not terminal[s2]:
                future = q[s2, 0]
                for b in range(1, n_actions):
                    if q[s2, b] > future:
                        future = q[s2, b]
            q[s, a] += alpha * (r + gamma * future - q[s, a])
            total += r
            taken += 1
            s = s2
            if terminal[s]:
                break
        returns[episode] = total
        lengths[episode] = taken


# ----------------------------------------------------------------------------------------------


def training_starts(mdp: MDP) -> np.ndarray:
    """The exploring-starts set: every valid, non-terminal state, int64."""
    return np.flatnonzero(mdp.valid & ~mdp.terminal).astype(np.int64)


def check_q_shape(mdp: MDP, q: np.ndarray) -> None:
    """Raise ValueError unless ``q`` is a float (S, 3) table for ``mdp``."""
    if getattr(q, "shape", None) != (mdp.n_states, N_ACTIONS):
        raise ValueError(
            f"Q-table shape {getattr(q, 'shape', None)} does not match the MDP of "
            f"{mdp.grid_map.name!r}: {(mdp.n_states, N_ACTIONS)}"
        )


def greedy_outcomes(mdp: MDP, q: np.ndarray, with_cost: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Where the greedy policy of ``q`` leads from every state of ``mdp``.

    Returns:
        (steps, cost): int32 (S,), the actions the greedy rollout from each state takes to reach a
        terminal state, -1 where it collides or cycles (never terminates); and, with
        ``with_cost``, float64 (S,) the cost of those actions (forward and turn costs of the
        MDP's weights; inf where steps is -1), else None. A rollout from ``s`` with step cap ``m``
        succeeds exactly when ``0 <= steps[s] <= m``.
    """
    check_q_shape(mdp, q)
    if with_cost and mdp.action_cost is not None:
        raise ValueError("greedy_outcomes(with_cost=True) prices the 4-move model's actions; for an 8-move MDP "
                         "price paths with metrics.path_metrics")
    steps, cost = _greedy_outcomes(mdp.next_state, mdp.collision, mdp.terminal, q, mdp.weights.forward_cost,
                                   mdp.weights.turn_cost, with_cost)
    return steps, (cost if with_cost else None)


def not_converged(mdp: MDP, q: np.ndarray, candidates: np.ndarray, max_steps: int) -> np.ndarray:
    """The states of ``candidates`` from which the greedy policy of ``q`` fails within ``max_steps``
    (collides, cycles or needs more steps), in the order given."""
    check_q_shape(mdp, q)
    if max_steps < 1:
        raise ValueError(f"max_steps must be at least 1, got {max_steps}")
    candidates = np.asarray(candidates, dtype=np.int64)
    if candidates.size and (candidates.min() < 0 or candidates.max() >= mdp.n_states):
        raise ValueError("not_converged: a candidate state lies outside the MDP's tables")
    steps, _ = greedy_outcomes(mdp, q)
    reached = steps[candidates]
    return candidates[(reached < 0) | (reached > max_steps)]


def train(mdp: MDP, config: QLearningConfig | str = "lars2023", seed: int = 0, progress=None,
          on_check=None) -> TrainingResult:
    """Train a Q-table on ``mdp`` with ``config`` (a `QLearningConfig` or a schedule name).

    Args:
        progress: optional callable ``progress(episodes_done)`` called after each block of
            episodes (between convergence checks, or every 5,000 episodes).
        on_check: optional callable ``on_check(episodes_done, not_converged_count, q)`` called
            after each convergence check (then a check also follows the last block); training
            stops when it returns True. ``q`` is the table being trained: read it, do not keep it.

    Returns:
        A `TrainingResult`; the same ``mdp``, ``config`` and ``seed`` give a bit-identical table.
        On a map with no valid non-terminal state (its one free cell is its one target) no
        episode can start: the table stays zero, every return is 0 and every check counts 0.
        With ``config.stop_when_converged`` its returns end at the check that found every state
        converged (`TrainingResult.converged_at`).
    """
    from . import __version__

    if isinstance(config, str):
        config = QLearningConfig.preset(config)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64), got {seed!r}")
    q = np.zeros((mdp.n_states, N_ACTIONS), dtype=np.float64)
    returns = np.zeros(config.episodes, dtype=np.float64)
    starts = np.full(config.episodes, -1, dtype=np.int64)
    lengths = np.zeros(config.episodes, dtype=np.int32)
    rng = np.array([seed], dtype=np.uint64)
    random_starts = training_starts(mdp)
    forced = np.empty(0, dtype=np.int64)
    block = config.check_every or 5_000
    decay = config.epsilon_decay_episodes or config.episodes
    checks: list[tuple[int, int]] = []
    check_seconds = 0.0
    first = 0
    while first < config.episodes:
        if config.check_growth and config.check_every:
            block = max(1, int(config.check_growth * first) // config.check_every) * config.check_every
        last = min(first + block, config.episodes)
        _run_episodes(
            mdp.next_state, mdp.reward, mdp.terminal, q, first, last, decay,
            config.alpha, config.gamma, config.epsilon_start, config.epsilon_end,
            config.max_steps, random_starts, forced if config.check_every else random_starts[:0],
            rng, returns, starts, lengths,
        )
        first = last
        if config.check_every and (first < config.episodes or config.stop_when_converged or on_check is not None):
            t0 = time.perf_counter()
            forced = not_converged(mdp, q, random_starts, config.max_steps)
            check_seconds += time.perf_counter() - t0
            checks.append((first, int(forced.shape[0])))
        if progress is not None:
            progress(first)
        stop = on_check is not None and config.check_every and bool(on_check(first, checks[-1][1], q))
        if stop or (config.stop_when_converged and checks[-1][1] == 0):
            break
    return TrainingResult(
        q=q,
        returns=returns[:first].copy() if first < config.episodes else returns,
        starts=starts[:first].copy() if first < config.episodes else starts,
        lengths=lengths[:first].copy() if first < config.episodes else lengths,
        check_seconds=check_seconds,
        checks=tuple(checks),
        config=config,
        weights=mdp.weights,
        map_hash=mdp.grid_map.content_hash,
        map_name=mdp.grid_map.name,
        seed=seed,
        version=__version__,
        moves=mdp.moves,
    )


# ----------------------------------------------------------------------------------------------
# Saving and loading


TABLE_FORMAT = 1
"""Layout version of the files `save_table` writes (members ``q``, ``returns``, ``metadata``; the
metadata holds ``format`` and ``q_sha256``). Files without a ``format`` key are format 0: the
same layout without the checksum."""

_NPZ_MAGIC = b"PK\x03\x04"
_NPY_MAGIC = b"\x93NUMPY"
_METADATA_KEYS = ("map_hash", "map_name", "weights", "config", "seed", "version", "checks")


class TableMismatchError(ValueError):
    """A saved Q-table was loaded against a map or weights it was not trained for."""


class TableFileError(ValueError):
    """A Q-table file that cannot be used: missing, unreadable, corrupt, not written by
    `save_table`, written by a later version, or holding NaN or infinite values. The message
    names the file and says what is wrong."""


def _table_checksum(q: np.ndarray) -> str:
    """SHA-256 (hex) of the table's float64 bytes in C order."""
    return hashlib.sha256(np.ascontiguousarray(q, dtype=np.float64).tobytes()).hexdigest()


def save_table(result: TrainingResult, path: str | os.PathLike) -> FilePath:
    """Write ``result`` to ``path`` (``.npz``: the table, the returns and JSON metadata with the
    table's checksum and `TABLE_FORMAT`).

    The file is written under a temporary name in the same folder and renamed into place.
    Give ``path`` the suffix ``.npz``.
    """
    path = FilePath(path)
    meta = result.metadata() | {"format": TABLE_FORMAT, "q_sha256": _table_checksum(result.q)}
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, q=result.q, returns=result.returns, metadata=np.array(json.dumps(meta)))
    return path


def _read_archive(path: FilePath) -> dict[str, np.ndarray]:
    """Every member of the ``.npz`` at ``path``; TableFileError if it is not a readable one."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(_NPY_MAGIC))
    except FileNotFoundError:
        raise TableFileError(f"{path}: no such Q-table file") from None
    except OSError as exc:
        raise TableFileError(f"{path}: cannot read the Q-table file ({exc.strerror or exc})") from None
    if not head:
        raise TableFileError(f"{path}: empty file, not a Q-table (save_table writes an .npz archive)")
    if head.startswith(_NPY_MAGIC):
        raise TableFileError(f"{path}: a single .npy array, not a Q-table file (save_table writes an .npz archive)")
    if not head.startswith(_NPZ_MAGIC):
        raise TableFileError(f"{path}: not a Q-table file: not an .npz archive (it starts with {head!r})")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except Exception as exc:  # any failure to decode the archive means the file is damaged
        raise TableFileError(
            f"{path}: corrupt Q-table file, truncated or damaged ({type(exc).__name__}: {exc})"
        ) from None


def _version_tuple(version: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", version)[:3])


def _check_metadata(path: FilePath, arrays: dict[str, np.ndarray]) -> dict:
    """The file's metadata, checked for completeness and for a version this package reads."""
    from . import __version__

    try:
        meta = json.loads(str(arrays["metadata"]))
    except (ValueError, TypeError) as exc:
        raise TableFileError(f"{path}: corrupt Q-table metadata ({exc})") from None
    if not isinstance(meta, dict) or any(k not in meta for k in _METADATA_KEYS):
        missing = [k for k in _METADATA_KEYS if not isinstance(meta, dict) or k not in meta]
        raise TableFileError(f"{path}: Q-table metadata lacks {missing}")
    fmt = meta.get("format", 0)
    if not isinstance(fmt, int) or fmt > TABLE_FORMAT or _version_tuple(str(meta["version"])) > _version_tuple(__version__):
        raise TableFileError(
            f"{path}: written by a later version (qlmujoco {meta['version']}, table format {fmt}); this is "
            f"qlmujoco {__version__}, which reads table formats up to {TABLE_FORMAT}: upgrade or retrain"
        )
    return meta


def _check_contents(path: FilePath, arrays: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict]:
    """(q, returns, metadata) of an archive, each checked: members present, shapes, finite
    values, the table's checksum."""
    missing = [k for k in ("q", "returns", "metadata") if k not in arrays]
    if missing:
        raise TableFileError(
            f"{path}: an .npz archive without the Q-table: members {sorted(arrays)}, missing {missing}"
        )
    q, returns = arrays["q"], arrays["returns"]
    meta = _check_metadata(path, arrays)
    if q.ndim != 2 or q.shape[1] != N_ACTIONS or q.dtype.kind != "f" or returns.ndim != 1 or returns.dtype.kind != "f":
        raise TableFileError(f"{path}: not a Q-table: q {q.dtype} {q.shape}, returns {returns.dtype} {returns.shape}")
    for name, a in (("Q-table", q), ("training returns", returns)):
        if not np.isfinite(a).all():
            raise TableFileError(f"{path}: the {name} holds {int(np.count_nonzero(~np.isfinite(a)))} NaN or infinite values")
    if "q_sha256" in meta and meta["q_sha256"] != _table_checksum(q):
        raise TableFileError(f"{path}: corrupt Q-table: its checksum does not match the table")
    return q, returns, meta


def _mismatches(meta: dict, q: np.ndarray, mdp: MDP) -> list[str]:
    """What differs between a saved table's metadata and shape and ``mdp``."""
    problems = []
    if meta["map_hash"] != mdp.grid_map.content_hash:
        problems.append(
            f"map: table trained on {meta['map_name']!r} (hash {str(meta['map_hash'])[:12]}), "
            f"loading for {mdp.grid_map.name!r} (hash {mdp.grid_map.content_hash[:12]})"
        )
    if meta["weights"] != mdp.weights.to_dict():
        problems.append(f"reward weights: table {meta['weights']}, MDP {mdp.weights.to_dict()}")
    if meta.get("moves", 4) != mdp.moves:
        problems.append(f"moves: table trained on the {meta.get('moves', 4)}-move model, MDP {mdp.moves}")
    if q.shape != (mdp.n_states, N_ACTIONS):
        problems.append(f"shape: table {q.shape}, MDP {(mdp.n_states, N_ACTIONS)}")
    return problems


def load_table(path: str | os.PathLike, mdp: MDP) -> TrainingResult:
    """Load a table saved by `save_table` for use on ``mdp``.

    Raises:
        TableFileError: the file is missing, unreadable, empty, truncated or damaged, not a file
            `save_table` wrote (a text file, a .npy, an .npz without the table), from a later
            version of the package, or holds NaN or infinite values.
        TableMismatchError: the table was trained on another map, with other reward weights,
            or has another shape; the message says what differs.
    """
    path = FilePath(path)
    q, returns, meta = _check_contents(path, _read_archive(path))
    problems = _mismatches(meta, q, mdp)
    if problems:
        raise TableMismatchError(f"{path}: " + "; ".join(problems))
    try:
        return TrainingResult(
            q=q,
            returns=returns,
            checks=tuple(tuple(c) for c in meta["checks"]),
            config=QLearningConfig(**meta["config"]),
            weights=RewardWeights(**meta["weights"]),
            map_hash=meta["map_hash"],
            map_name=meta["map_name"],
            seed=meta["seed"],
            version=meta["version"],
            moves=meta.get("moves", 4),
        )
    except (TypeError, ValueError) as exc:
        raise TableFileError(f"{path}: Q-table metadata does not describe a training run ({exc})") from None
