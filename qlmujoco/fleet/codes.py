"""The fleet's shared codes: actions, the state's neighbour bits, task stages and node kinds.

The bottom of the fleet package's import graph: `layout` (the map), `tasks` (the queue rule) and
`kernels` (the compiled rules) all read these numbers from here and import nothing of each other
that imports them back. Their meaning is stated where they are used (`rules.RULES`,
`tasks.QUEUE_RULE`); the modules that used to define them still export them under the same names.
"""

UP, DOWN, LEFT, RIGHT, WAIT = 0, 1, 2, 3, 4
"""Actions: a move one cell up (row - 1), down (row + 1), left (column - 1), right (column + 1) on
the robot's floor, or waiting; a channel cell's ride to the other floor is the move into the wall
side of the channel (`layout.Library.neighbours`)."""
N_ACTIONS = 5
ACTION_NAMES = ("up", "down", "left", "right", "wait")
ACTION_DROW = (-1, 1, 0, 0, 0)
ACTION_DCOL = (0, 0, -1, 1, 0)

N_BITS = 16
"""Values of eq. 3.1's four neighbour bits (s_f, s_b, s_l, s_r) together: 2 ** 4."""

TO_BAY, CARRY, RETURN, DONE = 0, 1, 2, 3
"""Task stages of a robot: to its book's bay, carrying it to the delivery point, returning to any
bay once the books are out, done (it has left the floor)."""
N_TASK_STAGES = 3
"""Stages that appear in the state (eq. 3.1's ``a``): TO_BAY, CARRY, RETURN. DONE robots have left."""
STAGE_NAMES = ("to_bay", "carry", "return", "done")

BAY_NODE, HANDOVER_NODE = 1, 2
"""Bits of `tasks.node_kinds`: a service bay; a node where a robot that has delivered takes its next book."""
