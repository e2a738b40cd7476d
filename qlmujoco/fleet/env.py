"""A PettingZoo-style parallel environment over the library, for other multi-agent learners.

The same transition and reward rules as the trainer and the executor (`kernels.fleet_step`,
`rules`): actions up, down, left, right, wait; robots move in index order, each onto a free node
or not at all (a collision: -150, it stays); eq. 3.5's reward; the queue rule of `tasks`. The
one difference a parallel API forces: every robot's action is chosen from the observations at
the start of the step, where the trainer lets robot i observe after robots 0..i-1 moved.

Observation of a robot: its dense state index (eq. 3.1; decode with `rules.decode`), an
``np.int64`` (the ``Discrete`` space's dtype). ``step`` takes one action for every robot in
``agents``, each an integer 0..4 (up, down, left, right, wait); a float, a bool, an integer out of
range, a robot that is not in the episode or has left it, or a robot left out is refused with an
error that names it. A move into a shelf or off the map is allowed and becomes a wait, with the
wait's penalty, as in training; ``infos[agent]["action_mask"]`` gives the actions that move. A robot that finishes is terminated
and leaves ``agents``; at ``max_steps`` every remaining robot is truncated; a robot that has left
gets no further observation, reward, termination or truncation. ``step`` before ``reset``, or
after every robot has left, says to call ``reset()``.

With ``pettingzoo`` installed (``pip install -e ".[pettingzoo]"`` in a checkout) the class is a
``pettingzoo.ParallelEnv`` and the spaces are ``gymnasium.spaces.Discrete``; it passes PettingZoo's
``parallel_api_test`` and, through ``pettingzoo.utils.parallel_to_aec``, its AEC ``api_test``.
Without it the same API works with ``observation_space`` / ``action_space`` returning None.
"""

from __future__ import annotations

import numpy as np

from ..env import check_action
from . import checks, kernels
from .executor import _arrays
from .layout import ACTION_NAMES, N_ACTIONS, WAIT, Library, load_library
from .rules import MAX_FLEET_STEPS, Rewards, n_states
from .tasks import Task, book_stream, start_nodes

try:  # optional
    from gymnasium import spaces as _spaces
    from pettingzoo import ParallelEnv as _Base
except ImportError:  # pragma: no cover - depends on the environment
    _spaces, _Base = None, object


class LibraryFleetEnv(_Base):
    """``n_robots`` robots serving ``n_books`` books in the library (parallel API).

    Args:
        library: the map (default: the shipped two-floor library).
        n_robots, n_books: fleet size and books per episode.
        max_steps: episode length before truncation.
        rewards: eq. 3.5's terms.
    """

    metadata = {"name": "qlmujoco_library_fleet_v0", "render_modes": []}

    def __init__(self, library: Library | None = None, n_robots: int = 3, n_books: int = 10,
                 max_steps: int = MAX_FLEET_STEPS, rewards: Rewards = Rewards()):
        for name, value in (("n_robots", n_robots), ("n_books", n_books), ("max_steps", max_steps)):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be a whole number, got {value!r}")
        if n_robots < 1 or n_books < 0 or max_steps < 1:
            raise ValueError(f"need n_robots >= 1, n_books >= 0, max_steps >= 1; got {n_robots}, {n_books}, {max_steps}")
        self.library = library if library is not None else load_library()
        self.n_robots, self.n_books, self.max_steps = n_robots, n_books, max_steps
        self.weights = rewards.as_array()
        self.possible_agents = [f"robot_{i}" for i in range(n_robots)]
        self.agents: list[str] = []
        self.render_mode = None
        self._arrays = _arrays(self.library)
        self._rng = np.random.default_rng()
        n = n_states(self.library)
        self._obs_space = _spaces.Discrete(n) if _spaces else None
        self._act_space = _spaces.Discrete(N_ACTIONS) if _spaces else None

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode: ``options={"task": Task}`` for given books and starts, else drawn
        (books uniform, distinct uniform starts) from ``seed``."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        task = (options or {}).get("task")
        if task is None:
            draw = int(self._rng.integers(2**31))
            task = Task(book_stream(self.library, self.n_books, draw), start_nodes(self.library, self.n_robots, draw))
        if not isinstance(task, Task) or task.n_robots != self.n_robots:
            raise ValueError(f"options['task'] must be a tasks.Task with {self.n_robots} robots")
        task.books.check(self.library)
        checks.start_nodes(task.starts, self.library, "options['task'].starts")
        n = self.n_robots
        self._pos = task.starts.copy()
        self._p, self._d, self._stage, self._active, self._qptr = kernels.queue_state(n)
        self._bb, self._bd = task.books.bay.copy(), task.books.delivery.copy()
        _, _, bay_nodes, dp_nodes, is_bay = self._arrays
        kernels.start_robots(self._pos, self._p, self._d, self._stage, self._active, self._qptr,
                             self._bb, self._bd, bay_nodes, dp_nodes, is_bay)
        self._t = 0
        self.agents = [a for a, on in zip(self.possible_agents, self._active) if on]
        return self._observations(), self._infos()

    def step(self, actions: dict):
        """Move every robot in ``agents`` by ``actions[agent]``; returns the parallel API's
        ``(observations, rewards, terminations, truncations, infos)``, keyed by the robots that
        were in ``agents`` when the step began."""
        acts = self._check_actions(actions)
        n = self.n_robots
        live = list(self.agents)
        for agent in live:
            i = self._index(agent)
            acts[i] = acts[i] if self.library.available[self._pos[i], acts[i]] else WAIT
        rewards, events = np.zeros(n), np.zeros(n, dtype=np.int64)
        collided = kernels.fleet_step(*self._arrays, self.weights, self._pos, self._p, self._d, self._stage,
                                      self._active, acts, self._qptr, self._bb, self._bd, rewards, events)
        self._t += 1
        obs, infos = self._observations(live), self._infos(live, collided, events)
        rew = {a: float(rewards[self._index(a)]) for a in live}
        term = {a: not bool(self._active[self._index(a)]) for a in live}
        trunc = {a: self._t >= self.max_steps and not term[a] for a in live}
        self.agents = [a for a in live if not term[a] and not trunc[a]]
        return obs, rew, term, trunc, infos

    def _check_actions(self, actions) -> np.ndarray:
        """The action of each robot (int64, one per robot; wait for robots not in ``agents``),
        after checking ``actions``: a dict with an integer action 0..4 for every robot in
        ``agents`` and for no other."""
        if not hasattr(self, "_pos"):
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError(f"every robot has left the episode (step {self._t}); call reset()")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}} for the agents {self.agents}, "
                            f"got a {type(actions).__name__}")
        unknown = [a for a in actions if a not in self.possible_agents]
        if unknown:
            raise ValueError(f"actions for unknown agents {unknown}; the agents are {self.possible_agents}")
        gone = [a for a in actions if a not in self.agents]
        if gone:
            raise ValueError(f"actions for agents that have left the episode {gone}; give one for each of "
                             f"env.agents = {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for {missing}: give one for each of env.agents = {self.agents} "
                             f"({WAIT} = wait)")
        acts = np.full(self.n_robots, WAIT, dtype=np.int64)
        for agent, action in actions.items():
            acts[self._index(agent)] = check_action(action, N_ACTIONS, ACTION_NAMES, f"the action of {agent}")
        return acts

    def _index(self, agent: str) -> int:
        return self.possible_agents.index(agent)

    def _observations(self, agents=None) -> dict:
        occ = kernels.occupancy(self._pos, self._active, self.library.n_nodes)
        out = {}
        for agent in self.agents if agents is None else agents:
            i = self._index(agent)
            bits = kernels.neighbour_bits(self.library.next_node, occ, self._pos[i], i) if self._active[i] else 0
            stage = min(int(self._stage[i]), 2)
            out[agent] = np.int64(kernels.encode(self._pos[i], self._p[i], self._d[i], stage, bits,
                                            len(self.library.bays), len(self.library.delivery)))
        return out

    def _infos(self, agents=None, collided=None, events=None) -> dict:
        out = {}
        for agent in self.agents if agents is None else agents:
            i = self._index(agent)
            out[agent] = {
                "node": int(self._pos[i]),
                "cell": self.library.cell(int(self._pos[i])),
                "stage": int(self._stage[i]),
                "action_mask": self.library.available[self._pos[i]].astype(np.int8),
                "collision": bool(collided[i]) if collided is not None else False,
                "event": int(events[i]) if events is not None else kernels.NO_EVENT,
            }
        return out
