"""Many robots in the two-floor library (dissertation chapter 3): layout, tasks, learning, execution.

Data flows one way: library file (`layout`) -> book streams and the queue rule (`tasks`) ->
shared Q-table trained with curriculum and transfer (`train`) -> fleet execution (`executor`)
-> metrics. `rules` states the state, actions, reward and every rule the text leaves open;
`kernels` implements them once, compiled, for the trainer, the executor and the PettingZoo
environment (`env`); `codes` holds the numbers they share, `table` saves and loads a trained
table, `certificate` is the arrival check. `centralized` serves the same tasks with the
multi-agent path finding algorithms of `qlmujoco.mapf` (prioritized planning, CBS),
`lifelong` with its lifelong planners (PIBT, LaCAM), `bound` gives the lower bound on every
method's steps, `sim` drives the runs in MuJoCo.
"""

from .layout import Library, load_library, parse_library

__all__ = ["Library", "load_library", "parse_library"]
