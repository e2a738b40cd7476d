"""One plan validator for every planner: a joint transition or a whole plan, every violation typed.

Written apart from every planner (it shares no code with them, and on a grid it does not read
the graph's move table either: legality comes from row and column arithmetic on ``graph.free``),
so that a planner's bug cannot hide in code both use. The rules are those of the MAPF helpers'
contract and of the League of Robot Runners 2023 start kit (``ActionModelWithRotate::is_valid``,
MAPF-Competition/Start-Kit, tag ``2023-archive``):

Action models (headings 0 east, 1 south, 2 west, 3 north; node = row * width + col):

* ``"grid4"``: a robot stays or moves to one of its four neighbours; headings are not used.
* ``"rotation"``: per step a robot waits, turns clockwise (heading + 1 mod 4), turns
  counter-clockwise (heading - 1 mod 4), or moves forward one cell along its heading. Turning
  robots stay in their cell; moving and turning at once, or turning by 180 degrees, is illegal.

On a non-grid graph (``height == 0``, e.g. the two-floor library) a move is legal when the next
node is in the current node's row of ``graph.neighbors``; the rotation model is refused there.

Conflicts between robots: two robots never end a step on one node (``vertex``) and never swap
nodes (``swap``). Following (robot i enters the node robot j leaves in the same step) depends on
``follow``: ``"any"`` allows it (the League's rule; so are rotating cycles of three or more
robots), ``"none"`` forbids it, and ``"lower"`` (chapter 3's sequential rule: robots decide in
index order, so a robot may only follow a lower index) allows it only for j < i. Under ``"none"``
and ``"lower"`` a chain of followers that closes on itself is reported once as a ``cycle`` (its
robots), every other forbidden follow as ``follow``.

Violation kinds (`KINDS`): ``size`` (arrays of the wrong shape), ``off_map`` (a node outside the
graph, or a heading outside 0..3), ``blocked`` (a robot on a blocked node), ``illegal_move`` (a
jump that is not one edge, or a rotation-model move not along the heading, or a move and turn at
once), ``illegal_rotation`` (a 180-degree turn in place), ``vertex``, ``swap``, ``follow``, ``cycle``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

KINDS = ("size", "off_map", "blocked", "illegal_move", "illegal_rotation", "vertex", "swap", "follow", "cycle")
FOLLOW_RULES = ("any", "none", "lower")
ACTION_MODELS = ("grid4", "rotation")
_DROW = (0, 1, 0, -1)
_DCOL = (1, 0, -1, 0)


@dataclass(frozen=True)
class Violation:
    """One broken rule.

    Attributes:
        kind: one of `KINDS`.
        step: the step of the transition (positions ``step`` -> ``step + 1``); 0 for a start
            state that is itself invalid (``blocked``, ``off_map`` or ``vertex`` at time 0 have
            step -1).
        robots: the robots involved, ascending.
        detail: the nodes, in words.
    """

    kind: str
    step: int
    robots: tuple[int, ...]
    detail: str = ""


def _grid_adjacent(a: int, b: int, width: int) -> bool:
    ra, ca = divmod(a, width)
    rb, cb = divmod(b, width)
    return abs(ra - rb) + abs(ca - cb) == 1


def _forward(a: int, heading: int, height: int, width: int) -> int:
    """The node one cell ahead of ``a`` along ``heading``, -1 off the grid."""
    r, c = divmod(a, width)
    r2, c2 = r + _DROW[heading], c + _DCOL[heading]
    return r2 * width + c2 if 0 <= r2 < height and 0 <= c2 < width else -1


def _state_errors(graph, pos: np.ndarray, head, step: int, out: list) -> np.ndarray:
    """off_map / blocked / vertex of one joint state; returns which robots are on the map."""
    n_nodes = graph.free.shape[0]
    ok = (pos >= 0) & (pos < n_nodes)
    for i in np.flatnonzero(~ok):
        out.append(Violation("off_map", step, (int(i),), f"node {int(pos[i])} is not in the graph's {n_nodes} nodes"))
    if head is not None:
        for i in np.flatnonzero((head < 0) | (head > 3)):
            out.append(Violation("off_map", step, (int(i),), f"heading {int(head[i])} is not in 0..3"))
    for i in np.flatnonzero(ok):
        if not graph.free[pos[i]]:
            out.append(Violation("blocked", step, (int(i),), f"node {int(pos[i])} is blocked"))
    on = pos[ok]
    values, counts = np.unique(on, return_counts=True)
    for v in values[counts > 1]:
        robots = tuple(int(i) for i in np.flatnonzero(pos == v))
        out.append(Violation("vertex", step, robots, f"robots {list(robots)} on node {int(v)}"))
    return ok


def _move_errors(graph, model, pos, head, nxt, nhead, i: int, step: int) -> Violation | None:
    """The illegal_move / illegal_rotation of robot i, both ends on the map, or None."""
    a, b = int(pos[i]), int(nxt[i])
    grid = graph.height > 0
    if model == "grid4":
        if a == b:
            return None
        legal = _grid_adjacent(a, b, graph.width) if grid else b in graph.neighbors[a]
        return None if legal else Violation("illegal_move", step, (i,), f"{a} -> {b} is not one edge")
    h, h2 = int(head[i]), int(nhead[i])
    if a == b:
        turn = (h2 - h) % 4
        if turn == 2:
            return Violation("illegal_rotation", step, (i,), f"heading {h} -> {h2} in one step")
        return None
    if h2 != h:
        return Violation("illegal_move", step, (i,), f"{a} -> {b} while turning {h} -> {h2}")
    if _forward(a, h, graph.height, graph.width) != b:
        return Violation("illegal_move", step, (i,), f"{a} -> {b} is not one cell along heading {h}")
    return None


def check_transition(graph, action_model: str, positions, headings, next_positions, next_headings,
                     step: int = 0, follow: str = "any") -> list[Violation]:
    """Every violation of one joint step ``positions -> next_positions`` (module docstring).

    Args:
        graph: a `qlmujoco.mapf.graph.Graph` (only ``free``, ``height``, ``width`` and, off the
            grid, ``neighbors`` are read).
        action_model: ``"grid4"`` or ``"rotation"``.
        positions, next_positions: int (n,), nodes before and after the step.
        headings, next_headings: int (n,) for the rotation model, None for grid4.
        step: the step's index, reported in each violation.
        follow: ``"any"``, ``"none"`` or ``"lower"``.

    Returns:
        The violations, in the order of `KINDS` within each robot; empty when the step is legal.
        The start state is assumed checked (`check_plan` checks it); the end state is checked here.
    """
    if action_model not in ACTION_MODELS:
        raise ValueError(f"action_model must be one of {ACTION_MODELS}, got {action_model!r}")
    if follow not in FOLLOW_RULES:
        raise ValueError(f"follow must be one of {FOLLOW_RULES}, got {follow!r}")
    if action_model == "rotation" and graph.height == 0:
        raise ValueError("the rotation model needs a grid graph (height > 0)")
    pos, nxt = np.asarray(positions, dtype=np.int64).ravel(), np.asarray(next_positions, dtype=np.int64).ravel()
    rot = action_model == "rotation"
    head = np.asarray(headings, dtype=np.int64).ravel() if rot and headings is not None else None
    nhead = np.asarray(next_headings, dtype=np.int64).ravel() if rot and next_headings is not None else None
    shapes = [pos.shape, nxt.shape] + ([head.shape if head is not None else None,
                                        nhead.shape if nhead is not None else None] if rot else [])
    if any(s != pos.shape for s in shapes):
        return [Violation("size", step, (), f"array shapes {shapes} differ")]
    out: list[Violation] = []
    ok_now = (pos >= 0) & (pos < graph.free.shape[0])
    ok = _state_errors(graph, nxt, nhead, step, out) & ok_now
    if rot:
        good_head = (head >= 0) & (head <= 3) & (nhead >= 0) & (nhead <= 3)
        ok &= good_head
    for i in np.flatnonzero(ok):
        v = _move_errors(graph, action_model, pos, head, nxt, nhead, int(i), step)
        if v is not None:
            out.append(v)
    out += _pair_errors(pos, nxt, step, follow)
    return out


def _pair_errors(pos: np.ndarray, nxt: np.ndarray, step: int, follow: str) -> list[Violation]:
    """swap, follow and cycle violations of one step."""
    out = []
    start_of = {}
    for j, a in enumerate(pos.tolist()):
        start_of.setdefault(a, j)
    leader = {}  # follower i -> robot j whose start node i enters (j moved away)
    for i, b in enumerate(nxt.tolist()):
        j = start_of.get(b)
        if j is None or j == i or nxt[j] == b:
            continue
        if nxt[j] == pos[i]:
            if i < j:
                out.append(Violation("swap", step, (i, j), f"robots {i} and {j} swap nodes {int(pos[i])} and {b}"))
            continue
        leader[i] = j
    if follow == "any":
        return out
    forbidden = {i: j for i, j in leader.items() if follow == "none" or j > i}
    in_cycle: set[int] = set()
    for i0 in sorted(leader):
        if i0 in in_cycle:
            continue
        seen, i = [], i0
        while i in leader and i not in seen:
            seen.append(i)
            i = leader[i]
        if i == i0 and len(seen) >= 3:
            in_cycle.update(seen)
            robots = tuple(sorted(seen))
            out.append(Violation("cycle", step, robots, f"robots {list(robots)} rotate around a cycle"))
    for i, j in sorted(forbidden.items()):
        if i not in in_cycle:
            out.append(Violation("follow", step, tuple(sorted((i, j))),
                                 f"robot {i} enters node {int(pos[j])} as robot {j} leaves it (follow={follow!r})"))
    return out


def check_plan(graph, action_model: str, positions, headings=None, follow: str = "any") -> list[Violation]:
    """Every violation of a whole plan: its start state (step -1) and each of its steps.

    Args:
        positions: int (T + 1, n), the nodes of each robot at times 0..T.
        headings: int (T + 1, n) for the rotation model, else None.

    Returns:
        Every violation, in step order (`check_transition`).
    """
    pos = np.asarray(positions, dtype=np.int64)
    if pos.ndim != 2:
        return [Violation("size", -1, (), f"positions must be (T + 1, n), got shape {pos.shape}")]
    head = None if headings is None or action_model != "rotation" else np.asarray(headings, dtype=np.int64)
    if action_model == "rotation" and (head is None or head.shape != pos.shape):
        return [Violation("size", -1, (), f"headings must have the positions' shape {pos.shape}")]
    out: list[Violation] = []
    _state_errors(graph, pos[0], None if head is None else head[0], -1, out)
    for t in range(pos.shape[0] - 1):
        out += check_transition(graph, action_model, pos[t], None if head is None else head[t], pos[t + 1],
                                None if head is None else head[t + 1], step=t, follow=follow)
    return out


def kinds_found(violations: Sequence[Violation]) -> set[str]:
    """The set of kinds among ``violations``."""
    return {v.kind for v in violations}
