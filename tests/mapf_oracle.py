"""Oracles for the MAPF planner tests, written apart from qlmujoco.mapf (they use only the grid's
free-cell mask and row/col arithmetic): a plan checker and a brute-force optimum."""

from __future__ import annotations

import heapq
import itertools

import numpy as np

STEP = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}  # heading -> (drow, dcol): east, south, west, north


def free_mask(text: str) -> np.ndarray:
    """bool (H, W) from rows of '.' (free) and '#' (blocked)."""
    return np.array([[ch == "." for ch in line.strip()] for line in text.strip().splitlines()])


def check_plan(free: np.ndarray, positions, headings=None, follow: str = "any") -> list[str]:
    """Every rule a plan breaks (empty when valid). positions (T + 1, n) row-major cells;
    headings (T + 1, n) for the rotation model. Rules: stand on free cells; a step moves to a
    4-neighbour or stays (rotation: forward along the heading with the heading kept, or a turn of
    +-1 in place, or a wait); no two robots on one cell; no two robots trading cells; follow
    "lower": entering a cell another robot held the step before only if that robot's index is
    lower; "none": never."""
    h, w = free.shape
    pos = np.asarray(positions)
    found = []
    for t in range(pos.shape[0]):
        for i, c in enumerate(pos[t]):
            if not (0 <= c < h * w) or not free[c // w, c % w]:
                found.append(f"t={t} robot {i} on blocked cell {c}")
        if len(set(pos[t].tolist())) != pos.shape[1]:
            found.append(f"t={t} vertex conflict")
    for t in range(pos.shape[0] - 1):
        a, b = pos[t], pos[t + 1]
        held = {int(c): i for i, c in enumerate(a)}
        for i in range(pos.shape[1]):
            (r0, c0), (r1, c1) = divmod(int(a[i]), w), divmod(int(b[i]), w)
            if abs(r0 - r1) + abs(c0 - c1) > 1:
                found.append(f"t={t} robot {i} jumps {a[i]} -> {b[i]}")
            if headings is not None:
                h0, h1 = int(headings[t][i]), int(headings[t + 1][i])
                if a[i] != b[i] and (h0 != h1 or (r1 - r0, c1 - c0) != STEP[h0]):
                    found.append(f"t={t} robot {i} moves {a[i]} -> {b[i]} but not forward at heading {h0}")
                if a[i] == b[i] and (h1 - h0) % 4 == 2:
                    found.append(f"t={t} robot {i} turns by 180 degrees in one step")
            j = held.get(int(b[i]))
            if j is not None and j != i and a[i] != b[i]:
                if b[j] == a[i]:
                    found.append(f"t={t} robots {i} and {j} swap")
                if follow == "none" or (follow == "lower" and j > i):
                    found.append(f"t={t} robot {i} follows robot {j} (follow={follow})")
    return found


def sum_of_costs(paths: np.ndarray, goals) -> int:
    """Sum over robots of the time of the last arrival at the goal (0 for a robot that never leaves it)."""
    total = 0
    for i, g in enumerate(goals):
        away = np.flatnonzero(paths[:, i] != g)
        total += int(away.max()) + 1 if away.size else 0
    return total


def optimal_sum_of_costs(free: np.ndarray, starts, goals, follow: str = "any") -> int | None:
    """The least sum of costs over every plan (grid4 moves, the rules of `check_plan`), None when
    no plan exists: Dijkstra over (cells of all robots, which robots have finished for good); a
    finished robot stays on its goal; each step costs one per unfinished robot."""
    h, w = free.shape
    n = len(starts)

    def moves(c):
        r, col = divmod(c, w)
        out = [c]
        for dr, dc in STEP.values():
            if 0 <= r + dr < h and 0 <= col + dc < w and free[r + dr, col + dc]:
                out.append((r + dr) * w + col + dc)
        return out

    start = (tuple(int(s) for s in starts), 0)
    best = {start: 0}
    heap = [(0, start)]
    while heap:
        cost, (cfg, done) = heapq.heappop(heap)
        if cost > best[(cfg, done)]:
            continue
        if done == (1 << n) - 1:
            return cost
        for i in range(n):  # finishing a robot on its goal is free
            if not done >> i & 1 and cfg[i] == goals[i]:
                state = (cfg, done | 1 << i)
                if best.get(state, 1 << 60) > cost:
                    best[state] = cost
                    heapq.heappush(heap, (cost, state))
        options = [[cfg[i]] if done >> i & 1 else moves(cfg[i]) for i in range(n)]
        step_cost = n - bin(done).count("1")
        for nxt in itertools.product(*options):
            if not _legal(cfg, nxt, follow):
                continue
            state = (tuple(nxt), done)
            if best.get(state, 1 << 60) > cost + step_cost:
                best[state] = cost + step_cost
                heapq.heappush(heap, (cost + step_cost, state))
    return None


def _legal(cfg, nxt, follow) -> bool:
    """One grid4 step between neighbouring cells (given) breaks no rule of `check_plan`."""
    if len(set(nxt)) != len(nxt):
        return False
    held = {c: i for i, c in enumerate(cfg)}
    for i, c in enumerate(nxt):
        j = held.get(c)
        if j is not None and j != i and cfg[i] != c:
            if nxt[j] == cfg[i] or follow == "none" or (follow == "lower" and j > i):
                return False
    return True
