"""A Gymnasium environment over the `MDP` tables, for plugging in other learners.

With gymnasium installed (``pip install -e ".[gym]"`` in a checkout), `GridNavEnv` is a ``gymnasium.Env``
with ``Discrete`` spaces and passes ``gymnasium.utils.env_checker.check_env``; without it, the
same class and API work (``reset(seed=...)`` returns ``(obs, info)``, ``step(action)`` returns
``(obs, reward, terminated, truncated, info)``, seeding as ``gymnasium.Env.reset`` does it) and
the spaces are None.

Observation: the dense state index of `qlmujoco.mdp`, an ``np.int64`` (the ``Discrete`` space's
dtype; decode it with ``env.mdp.decode``). Actions: 0 forward, 1 turn left, 2 turn right, as a
Python or numpy integer; anything else (a float, a bool, an integer out of range) is refused with
an error that says what is allowed. An episode ends when every target is visited (terminated) or
after ``max_steps`` steps (truncated); after either, ``step`` is refused until ``reset``.
"""

from __future__ import annotations

import numpy as np

from .mdp import MDP, N_ACTIONS
from .path import Pose
from .qlearning import training_starts

try:  # optional
    import gymnasium as _gym
    from gymnasium import spaces as _spaces

    _Env = _gym.Env
except ImportError:  # pragma: no cover - depends on the environment
    _spaces = None

    class _Env:
        """The part of ``gymnasium.Env`` this module relies on, for when gymnasium is absent:
        ``reset(seed=)`` seeds ``np_random`` the way gymnasium does (``SeedSequence(seed)`` into
        PCG64, which is ``np.random.default_rng(seed)``), so a seed gives the same episodes
        with or without gymnasium."""

        metadata: dict = {}
        render_mode = None
        _np_random: np.random.Generator | None = None

        @property
        def np_random(self) -> np.random.Generator:
            if self._np_random is None:
                self._np_random = np.random.default_rng()
            return self._np_random

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            if seed is not None:
                self._np_random = np.random.default_rng(seed)

        def close(self) -> None:
            pass

        @property
        def unwrapped(self):
            return self


ACTION_NAMES = ("forward", "left", "right")
"""What actions 0, 1 and 2 of `GridNavEnv` do."""


def check_action(action, n_actions: int, names: tuple[str, ...], who: str = "action") -> int:
    """``action`` as a Python int, if it is an integer (Python, numpy, or a 0-d integer array) in
    ``0 .. n_actions - 1``; otherwise a TypeError (not an integer: a float, a bool, None) or a
    ValueError (out of range) whose message lists the allowed actions by ``names``."""
    allowed = ", ".join(f"{k} ({name})" for k, name in enumerate(names))
    if isinstance(action, np.ndarray) and action.ndim == 0:
        action = action[()]
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise TypeError(f"{who} must be an integer, one of {allowed}; got {action!r} ({type(action).__name__})")
    if not 0 <= action < n_actions:
        raise ValueError(f"{who} must be one of {allowed}; got {action!r}")
    return int(action)


class GridNavEnv(_Env):
    """Multi-goal navigation on a grid map: a ``gymnasium.Env`` when gymnasium is installed.

    Args:
        mdp: the tabulated MDP, ``build_mdp(load_map(name_or_file))`` (`qlmujoco.mdp.build_mdp`).
        max_steps: the episode is truncated after this many steps.

    Example::

        from qlmujoco import build_mdp, load_map
        env = GridNavEnv(build_mdp(load_map("lars_map1")), max_steps=200)
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(0)
    """

    metadata = {"render_modes": []}
    render_mode = None

    def __init__(self, mdp: MDP, max_steps: int = 200):
        if not isinstance(mdp, MDP):
            raise TypeError(
                f"GridNavEnv takes an MDP, not a {type(mdp).__name__}: build one from the map with "
                "qlmujoco.build_mdp, e.g. GridNavEnv(build_mdp(load_map('lars_map1'))) "
                "(build_mdp(grid_map, 'cba2022') for the other reward preset)")
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer of at least 1, got {max_steps!r}")
        self.mdp = mdp
        self.max_steps = int(max_steps)
        self._starts = training_starts(mdp)
        self._state: int | None = None
        self._ended: str | None = None
        self._steps = 0
        self.observation_space = _spaces.Discrete(mdp.n_states) if _spaces else None
        self.action_space = _spaces.Discrete(N_ACTIONS) if _spaces else None

    def _info(self, collision: bool = False) -> dict:
        row, col, heading, visited = self.mdp.decode(self._state)
        return {"row": row, "col": col, "heading": heading, "visited": visited, "collision": collision}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.int64, dict]:
        """Start an episode.

        Args:
            seed: seeds the start-state generator (as in Gymnasium, once is enough).
            options: ``{"start": Pose(row, col, heading)}`` for a fixed start pose; otherwise
                the start is drawn uniformly from the valid non-terminal states (exploring starts).
        """
        super().reset(seed=seed)
        start = (options or {}).get("start")
        if start is None:
            if len(self._starts) == 0:
                raise ValueError(
                    f"{self.mdp.grid_map.name}: no valid non-terminal state to start from "
                    "(every free cell is a target already visited); pass options={'start': pose}"
                )
            self._state = int(self._starts[self.np_random.integers(len(self._starts))])
        else:
            start = _start_pose(start)
            self._state = self.mdp.start_state(start.row, start.col, start.heading)
        self._steps = 0
        self._ended = "terminated" if self.mdp.terminal[self._state] else None
        return np.int64(self._state), self._info()

    def step(self, action) -> tuple[np.int64, float, bool, bool, dict]:
        """Take ``action`` (0 forward, 1 left, 2 right): ``(obs, reward, terminated, truncated,
        info)``; ``info`` has the pose, the visited set and whether the move was a collision."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        action = check_action(action, N_ACTIONS, ACTION_NAMES)
        if self._ended == "terminated":
            raise RuntimeError("the episode has terminated (every target visited); call reset()")
        if self._ended == "truncated":
            raise RuntimeError(f"the episode was truncated after max_steps = {self.max_steps} steps; call reset()")
        s = self._state
        reward = float(self.mdp.reward[s, action])
        collision = bool(self.mdp.collision[s, action])
        self._state = int(self.mdp.next_state[s, action])
        self._steps += 1
        terminated = bool(self.mdp.terminal[self._state])
        truncated = not terminated and self._steps >= self.max_steps
        self._ended = "terminated" if terminated else "truncated" if truncated else None
        return np.int64(self._state), reward, terminated, truncated, self._info(collision)


def _start_pose(start) -> Pose:
    """``options["start"]`` as a `Pose`: ValueError, naming it, unless it is three whole numbers
    (a Pose, or a sequence of ints; a bool or a float such as 0.5 is refused, not truncated)."""
    if isinstance(start, Pose):
        values = (start.row, start.col, start.heading)
    else:
        values = tuple(start) if isinstance(start, (tuple, list, np.ndarray)) else None
    if values is None or len(values) != 3 or not all(
            isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in values):
        raise ValueError(f"options['start'] must be (row, col, heading), three whole numbers with heading 0..3, "
                         f"got {start!r}")
    return Pose(*(int(v) for v in values))
