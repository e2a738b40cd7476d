"""Helpers of the fleet certificate tests, written from `qlmujoco.fleet.rules` and not from the
kernels: a stage's goal nodes, the kernels' greedy choice written out, and a greedy rollout."""

from qlmujoco.fleet import kernels
from qlmujoco.fleet.layout import N_ACTIONS, WAIT
from qlmujoco.fleet.tasks import CARRY, TO_BAY


def goal_nodes(lib, p, d, stage) -> list[int]:
    """The nodes that end ``stage`` (sorted): the book's bay, its delivery point, or any bay (return)."""
    if stage == TO_BAY:
        return [int(lib.bay_nodes[p])]
    if stage == CARRY:
        return [int(lib.delivery_nodes[d])]
    return sorted(int(b) for b in lib.bay_nodes)


def greedy(lib, q, s, node) -> int:
    """The kernels' greedy choice, written out: the first strict maximum, from waiting, then up to right."""
    best = WAIT
    for a in range(N_ACTIONS):
        if lib.next_node[node, a] >= 0 and q[s, a] > q[s, best]:
            best = a
    return best


def python_rollout(lib, q, node, p, d, stage) -> int:
    """Moves to the goal by the greedy policy (neighbour bits 0), -1 if it never arrives (a node visited twice)."""
    nb, nd = len(lib.bays), len(lib.delivery)
    goals, seen, n = goal_nodes(lib, p, d, stage), set(), 0
    while node not in goals:
        if node in seen:
            return -1
        seen.add(node)
        node = int(lib.next_node[node, greedy(lib, q, kernels.encode(node, p, d, stage, 0, nb, nd), node)])
        n += 1
    return n
