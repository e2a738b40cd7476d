"""Chapter 3's shared Q-table on any floor: a state whose size grows with the floor, not the task list.

Eq. 3.1's state (node, pick-up bay, delivery point, stage, four neighbour bits) names the task
list in the state: 381,600 entries for the library's 106 nodes, 5 bays and 15 delivery points,
billions on a warehouse with hundreds of endpoints. Here the goal enters the state only as a *goal
key* (issue 22, item 1):

* The floor is cut into blocks: b x b squares of cells on a grid (`BLOCK_SIZE` b = 4 by default);
  a non-grid graph (the two-floor library) is one block. The *region* R(B) of block B is the free
  cells of B and of the (up to) 8 blocks around it (Chebyshev distance 1 between block indices).
* A robot on node n (block B) with goal G has the goal key "G exactly" when G lies in R(B) (its
  own block or one of the 8 around), else "the block of G".
* State = (n, goal key, s_e, s_s, s_w, s_n); the four neighbour bits are eq. 3.1's.

Count (``n_states``): sum over the free nodes n of ``|R(block(n))| + n_blocks`` (local goal slots
are the free cells of the node's region; one far slot per block, those of the region's own blocks
kept unused so that a key is an index without a search), times 16 neighbour patterns.

Storage (``table_bytes``): only the neighbour-free part is stored, float32 (n_stored, 5).
After chapter 3's T8 transfer (`qlmujoco.fleet.train.transfer_to_neighbours`: 80 % of the values,
-100 onto robots) the greedy action of a state with neighbour bits equals the greedy action of its
bits-0 state with the moves onto robots removed, provided waiting (never onto a robot) keeps
0.8 x its value above -100; `masked_claim_holds` checks that on every trained table (recorded as
``masked_claim``). We exploit it: the planner masks the moves onto robots instead of storing 15 more
copies, so the stored table is 1/16 of the state count. There is no fleet-learning stage (chapter
3's stage 4 would need the neighbour part stored): with the mask and decisions in index order a
move onto a robot cannot be chosen at all, so what stage 4 taught (do not collide) holds by
construction; what it could not teach (to leave a standing jam) is the livelock-breaking rule's job
(`fleet_step`, ``escape``). `qlmujoco.warehouse.ql_fleet` (methods ``ql_fleet``, ``ql_fleet_escape``)
is the same encoding with the neighbour part stored and a stage 4 that learns it.

Two learned parts, both Markov and both trained by tabular Q-learning (Watkins), with chapter 3's
reward (eq. 3.5: -1 a step, -6 a wait, the distance penalty -D / (2 N) with D the breadth-first
distance to the part's target instead of eq. 3.3's Manhattan distance (walls), +100 on arrival):

* the *far* part for block B: states (n, block B) for n outside R(B); an episode ends on entering
  R(B) (+100). There the key becomes exact.
* the *exact* part for goal G: states (n, G) for n in R(block(G)) (exactly the nodes whose key for G
  is exact); an episode ends on G (+100) or, with -150 (the collision penalty), on leaving R(block(G)).
  So the exact policy never hands the robot back to the far part.

The curriculum is generated from the layout (`curriculum`): for every target (each block, each free
goal cell), the nodes of its domain that can reach it, sorted by breadth-first distance within the
domain and cut into up to six levels nearest first (as `qlmujoco.fleet.train.distance_levels`), each
level ``episode_scale`` episodes per node of its pool (budgets from pool sizes), epsilon from Table 4's
eps_max of the level down to 0.1 (eq. 3.6), alpha 0.2, gamma 0.9. Then chapter 3's arrival check
(`arrival_check`): the greedy rollout of every part from every start of its domain that can reach
its target, exact (deterministic over a finite set: it arrives within the domain's size or never);
each that fails is a forced start of ``repair_episodes`` episodes, in rounds (at most
``repair_rounds``). The composed check (every pair of free start node and free goal, the two parts
chained) is recorded too: a failure there with both parts passing is a goal whose region is cut by
shelves (no path inside R(block(G)) from where the far part delivers the robot).

Moves: grid4 only (graph slots 0 east, 1 south, 2 west, 3 north, action 4 wait), on any graph;
the rotation model is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import numba
import numpy as np

from ..fleet.kernels import neighbour_bits
from ..qlearning import _next_random

BLOCK_SIZE = 4
N_ACTIONS = 5
WAIT = 4
N_BITS = 16
N_LEVELS = 6
EPS_MAX = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)
"""Table 4's eps_max per level."""
EPS_MIN = 0.1
ALPHA = 0.2
GAMMA = 0.9
R_STEP, R_WAIT, R_ARRIVE, R_LEAVE = -1.0, -6.0, 100.0, -150.0
"""Eq. 3.5's step, wait and delivery rewards; leaving an exact part's region costs the collision penalty."""
Q_INIT = 0.0
"""Initial value of every entry: optimistic for these mostly negative values, so the greedy choice
tries every move of a state before it settles (a start of -20, below any greedy path's value, was
tried: 2.2 times the moves beyond the shortest path on warehouse_small)."""
DEFAULT_MEMORY_MB = 2048.0
"""Memory budget of the stored table and the encoding's index arrays (MB); a larger state is refused."""
TABLE_DIR = FilePath("results") / "ql_shared"
COMPOSED_SAMPLE = 256
"""Goals (a seeded sample of the free cells) of the composed arrival check recorded with a table."""
FORMAT = "ql_shared/1"


class TableError(ValueError):
    """A table that cannot be used for this layout (one line)."""


# ----------------------------------------------------------------------------------------------
# The encoding


@dataclass(frozen=True, eq=False)
class Encoding:
    """Blocks, regions and the dense state index of a graph (module docstring).

    Attributes:
        block_size: b (0 for a non-grid graph: one block).
        node_block: int32 (n_nodes,), each free node's block, -1 for a blocked cell.
        n_blocks: blocks (on a grid: ceil(H / b) * ceil(W / b)).
        near: bool (n_blocks, n_blocks), Chebyshev distance <= 1 between blocks.
        local: int32 (n_blocks, n_nodes), index of goal node G among the free nodes of R(B), -1 outside.
        region_size: int32 (n_blocks,), |R(B)| (free nodes).
        offset: int64 (n_nodes + 1,), first state of each node (blocked nodes hold none).
    """

    block_size: int
    node_block: np.ndarray
    n_blocks: int
    near: np.ndarray
    local: np.ndarray
    region_size: np.ndarray
    offset: np.ndarray

    @property
    def n_stored(self) -> int:
        """States without the neighbour bits: the rows of the stored table."""
        return int(self.offset[-1])

    @property
    def n_states(self) -> int:
        """States with eq. 3.1's neighbour bits (16 patterns): the nominal state count."""
        return self.n_stored * N_BITS

    @property
    def table_bytes(self) -> int:
        """Bytes of the stored table: float32 (n_stored, 5)."""
        return self.n_stored * N_ACTIONS * 4

    @property
    def index_bytes(self) -> int:
        return int(self.node_block.nbytes + self.near.nbytes + self.local.nbytes + self.offset.nbytes)


def block_layout(graph, block_size: int = BLOCK_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """(node_block, near) of ``graph``: b x b squares on a grid, one block for a non-grid graph."""
    free = np.asarray(graph.free, dtype=bool)
    n = free.shape[0]
    if graph.height == 0:
        return np.where(free, 0, -1).astype(np.int32), np.ones((1, 1), dtype=bool)
    if block_size < 1:
        raise ValueError(f"block size must be >= 1, got {block_size}")
    rows, cols = np.divmod(np.arange(n), graph.width)
    bw = -(-graph.width // block_size)
    bh = -(-graph.height // block_size)
    block = (rows // block_size) * bw + cols // block_size
    br, bc = np.divmod(np.arange(bh * bw), bw)
    near = (np.abs(br[:, None] - br[None, :]) <= 1) & (np.abs(bc[:, None] - bc[None, :]) <= 1)
    return np.where(free, block, -1).astype(np.int32), near


def count_states(graph, block_size: int = BLOCK_SIZE) -> int:
    """The stored state count (without neighbour bits) from the block layout alone, without
    building the index (for the memory check before any work)."""
    node_block, near = block_layout(graph, block_size)
    per_block = np.bincount(node_block[node_block >= 0], minlength=near.shape[0])
    region = near.astype(np.int64) @ per_block
    return int((region[node_block[node_block >= 0]] + near.shape[0]).sum())


def memory_bytes(graph, block_size: int = BLOCK_SIZE) -> int:
    """Bytes the encoding and its table need (training keeps a float64 copy: 12 bytes a value)."""
    nb = block_layout(graph, block_size)[1].shape[0]
    return count_states(graph, block_size) * N_ACTIONS * 12 + nb * graph.free.shape[0] * 4 + nb * nb


def build_encoding(graph, block_size: int = BLOCK_SIZE) -> Encoding:
    """The `Encoding` of ``graph``."""
    node_block, near = block_layout(graph, block_size)
    nb, n = near.shape[0], node_block.shape[0]
    local = np.full((nb, n), -1, dtype=np.int32)
    region_size = np.zeros(nb, dtype=np.int32)
    free_nodes = np.flatnonzero(node_block >= 0)
    for b in range(nb):
        members = free_nodes[near[b, node_block[free_nodes]]]
        local[b, members] = np.arange(members.size, dtype=np.int32)
        region_size[b] = members.size
    keys = np.zeros(n, dtype=np.int64)
    keys[free_nodes] = region_size[node_block[free_nodes]].astype(np.int64) + nb
    offset = np.concatenate([[0], np.cumsum(keys)]).astype(np.int64)
    return Encoding(block_size=0 if graph.height == 0 else block_size, node_block=node_block, n_blocks=nb,
                    near=near, local=local, region_size=region_size, offset=offset)


@numba.njit(cache=True, inline="always")
def state_of(offset, node_block, near, local, region_size, node, goal):
    """Stored state index of (node, goal key(node, goal))."""
    b, g = node_block[node], node_block[goal]
    if near[b, g]:
        return offset[node] + local[b, goal]
    return offset[node] + region_size[b] + g


def layout_digest(graph) -> str:
    """SHA-256 (16 hex digits) of the graph: shape, free cells and moves."""
    h = hashlib.sha256()
    h.update(np.array([graph.height, graph.width], dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(graph.free, dtype=np.bool_).tobytes())
    h.update(np.ascontiguousarray(graph.neighbors, dtype=np.int32).tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------------------------
# Compiled kernels: restricted BFS, episodes, greedy rollouts, the fleet step


@numba.njit(cache=True)
def domain_distances(nbr, allowed, target):
    """Fewest moves from every node to the target set through ``allowed`` nodes (-1: none)."""
    n = nbr.shape[0]
    dist = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    head = tail = 0
    for v in range(n):
        if target[v]:
            dist[v] = 0
            queue[tail] = v
            tail += 1
    while head < tail:
        v = queue[head]
        head += 1
        for a in range(4):
            u = nbr[v, a]
            if u >= 0 and dist[u] < 0 and allowed[u]:
                dist[u] = dist[v] + 1
                queue[tail] = u
                tail += 1
    return dist


@numba.njit(cache=True, inline="always")
def _greedy(q, s, nbr, node):
    best = WAIT
    for a in range(4):
        if nbr[node, a] >= 0 and q[s, a] > q[s, best]:
            best = a
    return best


@numba.njit(cache=True, inline="always")
def random_action(nbr, node, rng):
    """A uniform action among waiting and the moves that exist from ``node`` (other robots ignored)."""
    k = 1
    for a in range(4):
        if nbr[node, a] >= 0:
            k += 1
    pick = int(_next_random(rng) * k)
    for a in range(4):
        if nbr[node, a] >= 0:
            if pick == 0:
                return a
            pick -= 1
    return WAIT


@numba.njit(cache=True)
def part_episodes(q, nbr, states, target, dist, n_cells, starts, eps_max, eps_min, max_steps, alpha, gamma, rng):
    """Q-learning episodes of one part (module docstring), one per entry of ``starts``, each with an
    exploring start (its first action uniform among the available ones, Sutton and Barto 5.3: near
    the target the values are positive and a zero start is pessimistic, so the greedy choice alone
    would rarely try a better move).

    ``states[v]``: the stored state of node v for this part, -1 outside its domain; ``target``:
    arriving there ends the episode with `R_ARRIVE`; any other node outside the domain ends it with
    `R_LEAVE`. ``dist``: distances to the target (the distance penalty). Returns the updates made."""
    updates = 0
    m = starts.shape[0]
    for e in range(m):
        eps = eps_max + (eps_min - eps_max) / m * e
        v = starts[e]
        for step in range(max_steps):
            s = states[v]
            if step == 0 or _next_random(rng) < eps:
                a = random_action(nbr, v, rng)
            else:
                a = _greedy(q, s, nbr, v)
            u = v if a == WAIT else nbr[v, a]
            r = R_STEP + (R_WAIT if a == WAIT else 0.0)
            done = False
            if target[u]:
                r += R_ARRIVE
                done = True
            elif states[u] < 0:
                r += R_LEAVE
                done = True
            else:
                r -= dist[u] / (2.0 * n_cells)
            future = 0.0 if done else q[states[u], _greedy(q, states[u], nbr, u)]
            q[s, a] += alpha * (r + gamma * future - q[s, a])
            updates += 1
            if done:
                break
            v = u
    return updates


@numba.njit(cache=True)
def part_failures(q, nbr, states, target, dist):
    """Per start node of one part's domain that can reach its target (``dist`` > 0): 1 when the
    greedy rollout never arrives (it waits, leaves the domain elsewhere, or runs past the domain's
    size, so it repeats a node: exact), 2 when it arrives by more moves than ``dist``, else 0."""
    n = nbr.shape[0]
    out = np.zeros(n, dtype=np.int8)
    for v0 in range(n):
        if states[v0] < 0 or dist[v0] <= 0:
            continue
        v = v0
        moves = -1
        for k in range(n + 1):
            a = _greedy(q, states[v], nbr, v)
            if a == WAIT:
                break
            v = nbr[v, a]
            if target[v]:
                moves = k + 1
                break
            if states[v] < 0:
                break
        out[v0] = 1 if moves < 0 else (2 if moves > dist[v0] else 0)
    return out


@numba.njit(cache=True)
def composed_failures(q, nbr, offset, node_block, near, local, region_size, free, goal):
    """Free start nodes from which the composed greedy policy never reaches ``goal`` (exact:
    with the goal fixed the policy is a map of nodes, so it arrives within n_nodes moves or never);
    also the steps of every start that arrives (-1 for the others and the blocked)."""
    n = nbr.shape[0]
    steps = np.full(n, -1, dtype=np.int64)
    fails = 0
    for v0 in range(n):
        if not free[v0]:
            continue
        v, k = v0, 0
        while v != goal and k <= n:
            a = _greedy(q, state_of(offset, node_block, near, local, region_size, v, goal), nbr, v)
            if a == WAIT:
                k = n + 1
                break
            v = nbr[v, a]
            k += 1
        if v == goal:
            steps[v0] = k
        else:
            fails += 1
    return fails, steps


@numba.njit(cache=True)
def fleet_step(q, nbr, offset, node_block, near, local, region_size, pos, goals, follow_none,
               escape, patience, best_value, stall, last_goal, rng, out, with_bits=False):
    """One step of the greedy shared-table fleet, decisions in index order (chapter 3).

    Robot i sees the robots before it on their new nodes and the others on their old ones; a move
    onto any of them is masked (T8's -100, module docstring), so two robots never share a node and
    never swap; entering a node vacated in this step is following a lower index (allowed unless
    ``follow_none``). A robot on its goal waits.

    Stall detector (always on): a robot whose best value (of its bits-0 state: the progress the
    table itself measures) has not risen for ``patience`` steps since its goal or its key's kind
    (far, exact) was set is stalled: waiting behind a jam or cycling, the local form of a livelock
    (the simulator's own counter sees only a repeated *joint* state). The livelock-breaking rule
    (``escape`` > 0): a stalled robot takes, with probability ``escape``, a uniform action among
    waiting and its unmasked moves (random back-off, as chapter 3's `qlmujoco.fleet.kernels`
    ``policy_episode`` escape). ``out``: next nodes. ``with_bits``: the table stores the neighbour
    part (`qlmujoco.warehouse.ql_fleet`: row ``state * 16 + bits``); the robot then chooses on its
    state with the neighbour bits, and the stall detector still reads its bits-0 state. Returns
    (escapes taken, stalls begun)."""
    n_nodes = nbr.shape[0]
    occ = np.full(n_nodes, -1, dtype=np.int64)
    vacated = np.zeros(n_nodes, dtype=np.bool_)
    for i in range(pos.shape[0]):
        occ[pos[i]] = i
    taken = stalls = 0
    for i in range(pos.shape[0]):
        v, g = pos[i], goals[i]
        out[i] = v
        if v == g:
            continue
        row = state_of(offset, node_block, near, local, region_size, v, g)  # its bits-0 state
        if with_bits:
            row *= N_BITS
        s = row + neighbour_bits(nbr, occ, v, i) if with_bits else row
        best = WAIT
        top = q[row, WAIT]
        for a in range(4):
            if nbr[v, a] >= 0 and q[row, a] > top:
                top = q[row, a]
        key = g if near[node_block[v], node_block[g]] else -2 - g  # a new goal or key kind: afresh
        if key != last_goal[i] or top > best_value[i] + 1e-6:
            best_value[i] = top
            stall[i] = 0
            last_goal[i] = key
        else:
            stall[i] += 1
            if stall[i] == patience:
                stalls += 1
        allowed = 1
        for a in range(4):
            u = nbr[v, a]
            if u >= 0 and occ[u] < 0 and not (follow_none and vacated[u]):
                allowed += 1
                if q[s, a] > q[s, best]:
                    best = a
        if escape > 0.0 and stall[i] >= patience and _next_random(rng) < escape:
            pick = int(_next_random(rng) * allowed)
            best = WAIT
            for a in range(4):
                u = nbr[v, a]
                if u >= 0 and occ[u] < 0 and not (follow_none and vacated[u]):
                    if pick == 0:
                        best = a
                        break
                    pick -= 1
            taken += 1
        if best != WAIT:
            u = nbr[v, best]
            occ[v] = -1
            vacated[v] = True
            occ[u] = i
            out[i] = u
    return taken, stalls


# ----------------------------------------------------------------------------------------------
# Training


@dataclass(frozen=True)
class QLConfig:
    """Training parameters (module docstring); ``episode_scale`` episodes per pool node and level."""

    block_size: int = BLOCK_SIZE
    episode_scale: float = 3.0
    repair_episodes: int = 20
    repair_rounds: int = 10
    alpha: float = ALPHA
    gamma: float = GAMMA
    q_init: float = Q_INIT

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class TrainedTable:
    """A trained table and its provenance (``meta``: digest, seed, config, counts, seconds)."""

    q: np.ndarray
    encoding: Encoding
    meta: dict = field(default_factory=dict)


def _parts(graph, enc: Encoding):
    """Every part (kind, key, states, target): the far part of each block, the exact part of each
    free node."""
    free = np.flatnonzero(enc.node_block >= 0)
    fb = enc.node_block[free]
    for b in range(enc.n_blocks):
        st = np.full(enc.node_block.shape[0], -1, dtype=np.int64)
        outside = ~enc.near[fb, b]
        st[free[outside]] = enc.offset[free[outside]] + enc.region_size[fb[outside]] + b
        target = np.zeros(enc.node_block.shape[0], dtype=np.bool_)
        target[free[~outside]] = True
        yield "far", b, st, target
    for g in free:
        st = np.full(enc.node_block.shape[0], -1, dtype=np.int64)
        inside = enc.near[fb, enc.node_block[g]]
        st[free[inside]] = enc.offset[free[inside]] + enc.local[fb[inside], g]
        st[g] = -1
        target = np.zeros(enc.node_block.shape[0], dtype=np.bool_)
        target[g] = True
        yield "exact", int(g), st, target


def curriculum(dist: np.ndarray, states: np.ndarray, scale: float) -> list[tuple[np.ndarray, int, float]]:
    """Levels of one part: (start nodes, max steps, eps_max), nearest first (module docstring)."""
    nodes = np.flatnonzero((states >= 0) & (dist > 0))
    if nodes.size == 0:
        return []
    order = np.lexsort((nodes, dist[nodes]))
    out = []
    for k, part in enumerate(np.array_split(nodes[order], min(N_LEVELS, nodes.size))):
        reps = max(1, int(round(scale)))
        out.append((np.tile(part, reps).astype(np.int64), int(2 * dist[part].max() + 10), EPS_MAX[k]))
    return out


def train_table(graph, seed: int = 0, config: QLConfig = QLConfig()) -> TrainedTable:
    """The curriculum, then the arrival check and its repair (module docstring), on ``graph``."""
    t0 = time.perf_counter()
    enc = build_encoding(graph, config.block_size)
    nbr = np.asarray(graph.neighbors, dtype=np.int64)
    q = np.full((enc.n_stored, N_ACTIONS), config.q_init, dtype=np.float32)
    rng = np.array([(int(seed) * 0x9E3779B97F4A7C15 + 1) % 2**64], dtype=np.uint64)
    n_cells = float(enc.node_block.shape[0])
    episodes = updates = 0
    parts = []
    for kind, key, st, target in _parts(graph, enc):
        dist = domain_distances(nbr, st >= 0, target)
        parts.append((kind, key, st, target, dist))
        # the order of pools within a part is the curriculum; parts are trained one after the other
        for starts, max_steps, eps in curriculum(dist, st, config.episode_scale):
            perm = starts[np.argsort(_uniforms(rng, starts.size), kind="stable")]
            updates += part_episodes(q, nbr, st, target, dist, n_cells, perm, eps, EPS_MIN, max_steps,
                                     config.alpha, config.gamma, rng)
            episodes += starts.size
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    rounds, first, repair_eps = [], None, 0
    for rnd in range(config.repair_rounds + 1):
        failing, counts = [], np.zeros(3, dtype=np.int64)
        for kind, key, st, target, dist in parts:
            res = part_failures(q, nbr, st, target, dist)
            counts += np.bincount(res, minlength=3)
            f = np.flatnonzero(res)
            if f.size:
                failing.append((st, target, dist, f))
        rounds.append([int(counts[1]), int(counts[2])])
        if first is None:
            first = rounds[-1]
        if not failing or rnd == config.repair_rounds:
            break
        for st, target, dist, f in failing:
            starts = np.repeat(f, config.repair_episodes).astype(np.int64)
            starts = starts[np.argsort(_uniforms(rng, starts.size), kind="stable")]
            updates += part_episodes(q, nbr, st, target, dist, n_cells, starts, 0.3, EPS_MIN,
                                     int(2 * dist[f].max() + 10), config.alpha, config.gamma, rng)
            repair_eps += starts.size
    q32 = q
    final = rounds[-1]
    free = np.flatnonzero(graph.free)
    sample = free[np.argsort(_uniforms(rng, free.size), kind="stable")[:COMPOSED_SAMPLE]]
    composed = composed_check(TrainedTable(q=q32, encoding=enc), graph, np.sort(sample))
    check_s = time.perf_counter() - t1
    meta = {"format": FORMAT, "digest": layout_digest(graph), "seed": int(seed), "config": config.to_dict(),
            "n_stored_states": enc.n_stored, "n_states": enc.n_states, "table_bytes": enc.table_bytes,
            "n_free": int(np.sum(enc.node_block >= 0)), "n_blocks": enc.n_blocks,
            "training_episodes": int(episodes + repair_eps), "curriculum_episodes": int(episodes),
            "repair_episodes": int(repair_eps), "updates": int(updates),
            "not_arriving_parts_first": first[0], "longer_parts_first": first[1],
            "check_rounds": rounds, "not_arriving_parts_final": final[0], "longer_parts_final": final[1],
            "curriculum_seconds": train_s, "check_seconds": check_s, "training_seconds": train_s + check_s,
            "masked_claim": masked_claim_holds(q32), "composed_check": composed}
    return TrainedTable(q=q32, encoding=enc, meta=meta)


@numba.njit(cache=True)
def _uniforms(rng, k):
    out = np.empty(k)
    for i in range(k):
        out[i] = _next_random(rng)
    return out


_WARM = []


def warm_kernels() -> None:
    """Load (or compile) the training kernels once per process on a 3 x 3 grid, so that a recorded
    training time leaves compiling out."""
    if not _WARM:
        from qlmujoco.mapf.graph import grid_graph

        train_table(grid_graph(np.ones((3, 3), dtype=bool)), 0, QLConfig(block_size=1, repair_rounds=1))
        _WARM.append(True)


def masked_claim_holds(q: np.ndarray, factor: float = 0.8, blocked: float = -100.0) -> bool:
    """Whether T8's transfer keeps the masked argmax (module docstring): every state's wait value
    times ``factor`` is above ``blocked``, so a move onto a robot never wins."""
    return bool((factor * q[:, WAIT] > blocked).all()) if q.size else True


def composed_check(table: TrainedTable, graph, goals=None) -> dict:
    """The composed arrival check over every free start and each goal of ``goals`` (default all free
    nodes): failures, and how many arriving rollouts took more than the shortest path."""
    from qlmujoco.mapf.graph import distances_to

    enc = table.encoding
    nbr = np.asarray(graph.neighbors, dtype=np.int64)
    goals = np.flatnonzero(graph.free) if goals is None else np.asarray(goals)
    fails = longer = pairs = 0
    extra = 0
    for g in goals:
        f, steps = composed_failures(table.q, nbr, enc.offset, enc.node_block, enc.near, enc.local, enc.region_size,
                                     np.asarray(graph.free), int(g))
        fails += int(f)
        ok = steps >= 0
        d = distances_to(graph, int(g))
        longer += int((steps[ok] > d[ok]).sum())
        extra += int((steps[ok] - d[ok]).sum())
        pairs += int(np.asarray(graph.free).sum())
    return {"pairs": pairs, "not_arriving": fails, "longer_than_shortest": longer, "extra_moves": extra}


# ----------------------------------------------------------------------------------------------
# The cache


def table_path(graph, seed: int, config: QLConfig, folder: FilePath = TABLE_DIR) -> FilePath:
    """The cached table's file: the layout's digest, then a hash of (digest, seed, config, this module's
    source: an edit of the trainer trains afresh)."""
    code = hashlib.sha256(FilePath(__file__).read_bytes()).hexdigest()[:16]
    key = hashlib.sha256(json.dumps([layout_digest(graph), seed, config.to_dict(), code], sort_keys=True).encode())
    return FilePath(folder) / f"{layout_digest(graph)}_{key.hexdigest()[:12]}.npz"


def save_table(table: TrainedTable, path: FilePath) -> FilePath:
    from ..files import atomic_output

    path = FilePath(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, q=table.q, meta=np.array(json.dumps(table.meta)))
    return path


def read_meta(path) -> dict:
    """The metadata of a saved table; TableError (one line) for a file that is not one."""
    path = FilePath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
    except (OSError, ValueError, KeyError) as exc:
        raise TableError(f"{path}: not a ql_shared table ({type(exc).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise TableError(f"{path}: not a ql_shared table (format {meta.get('format') if isinstance(meta, dict) else '?'})")
    return meta


def check_table_for(path, graph) -> dict:
    """The table's metadata when it was trained on ``graph``'s layout, else TableError naming both digests."""
    meta = read_meta(path)
    if meta["digest"] != layout_digest(graph):
        raise TableError(f"{path}: trained on layout {meta['digest']}, this layout is {layout_digest(graph)} "
                         f"(a table serves only the layout it was trained on)")
    return meta


def load_table(path, graph) -> TrainedTable:
    meta = check_table_for(path, graph)
    config = QLConfig(**meta["config"])
    enc = build_encoding(graph, config.block_size)
    with np.load(path, allow_pickle=False) as z:
        q = np.array(z["q"], dtype=np.float32)
    if q.shape != (enc.n_stored, N_ACTIONS):
        raise TableError(f"{path}: table of shape {q.shape}, this layout needs ({enc.n_stored}, {N_ACTIONS})")
    return TrainedTable(q=q, encoding=enc, meta=meta)


def cached_table(graph, seed: int, config: QLConfig = QLConfig(), folder: FilePath = TABLE_DIR) -> TrainedTable:
    """The table of (layout, seed, config) from ``folder``, trained and saved when absent."""
    path = table_path(graph, seed, config, folder)
    if path.exists():
        return load_table(path, graph)
    warm_kernels()
    table = train_table(graph, seed, config)
    save_table(table, path)
    return table


# ----------------------------------------------------------------------------------------------
# The lifelong planner


class QLSharedPlanner:
    """The shared table as a lifelong planner (the MAPF helpers' convention; `fleet_step`).

    Args:
        table: a saved table's path (refused unless trained on the run's layout), or None to take
            the cached table of (layout, seed, config), trained when absent.
        escape: probability of the livelock-breaking rule's random action (0: greedy only).
        patience: steps without progress before the rule may act.
        config: training parameters when training.
        follow: the problem's follow rule ("none" forbids entering a node vacated in the step;
            "any" and chapter 3's "lower" allow it: decisions in index order, so a node vacated in
            the step was vacated by a lower index).
        train_seed: the table's training seed; None: each reset's seed (one table per run).
            Given, every reset takes that seed's table, loaded once and kept while the layout is
            the same, and the reset's seed seeds the back-off alone.
    """

    name = "ql_shared"
    with_bits = False
    """The table stores the neighbour part (`fleet_step`'s ``with_bits``; `qlmujoco.warehouse.ql_fleet`)."""

    def __init__(self, table=None, escape: float = 0.0, patience: int = 4, config: QLConfig = QLConfig(),
                 follow: str = "any", folder: FilePath = TABLE_DIR, train_seed: int | None = None):
        self.table_file, self.escape, self.patience = table, float(escape), int(patience)
        self.config, self.follow, self.folder = config, follow, FilePath(folder)
        self.train_seed, self._loaded = train_seed, None
        self.escapes = self.stalls = 0

    def _load(self, graph, seed: int) -> TrainedTable:
        """The table of training seed ``seed`` on ``graph``: the given file, else the cache."""
        if self.table_file is not None:
            return load_table(self.table_file, graph)
        return cached_table(graph, seed, self.config, self.folder)

    def reset(self, graph, action_model, n_robots, seed) -> None:
        if action_model != "grid4":
            raise ValueError(f"{self.name} plans grid4 moves only, not {action_model!r}")
        key = (layout_digest(graph), seed if self.train_seed is None else int(self.train_seed))
        if self._loaded != key:
            self.table, self._loaded = self._load(graph, key[1]), key
        e = self.table.encoding
        self._args = (self.table.q, np.asarray(graph.neighbors, dtype=np.int64), e.offset, e.node_block, e.near,
                      e.local, e.region_size)
        self.best = np.full(n_robots, -np.inf)
        self.stall = np.zeros(n_robots, dtype=np.int64)
        self.last_goal = np.full(n_robots, -1, dtype=np.int64)
        self.rng = np.array([np.uint64(seed) + np.uint64(0x5EED)], dtype=np.uint64)
        self.out = np.zeros(n_robots, dtype=np.int64)
        self.escapes = self.stalls = 0

    def step(self, positions, headings, goals, time_limit_s: float = 1.0):
        taken, stalls = fleet_step(*self._args, np.asarray(positions, dtype=np.int64),
                                   np.asarray(goals, dtype=np.int64), self.follow == "none", self.escape,
                                   self.patience, self.best, self.stall, self.last_goal, self.rng, self.out,
                                   self.with_bits)
        self.escapes += taken
        self.stalls += stalls
        return self.out.astype(np.int32), headings

    def training_record(self) -> dict:
        """The record fields of ql_shared (issue 22): training, table size, the stall counts."""
        m = self.table.meta
        out = {k: m[k] for k in ("training_seconds", "training_episodes", "table_bytes", "n_states",
                                 "n_stored_states", "n_free", "not_arriving_parts_first", "not_arriving_parts_final",
                                 "longer_parts_final", "digest")}
        out.update(stalls=self.stalls, escapes=self.escapes, escape=self.escape, patience=self.patience,
                   handoff_steps=getattr(self, "handoffs", 0))
        return out


class QLSharedEscapePlanner(QLSharedPlanner):
    """`QLSharedPlanner` with the livelock-breaking rule on (escape 0.5, patience 4)."""

    name = "ql_shared_escape"

    def __init__(self, table=None, escape: float = 0.5, **kwargs):
        super().__init__(table, escape=escape, **kwargs)


def describe(graph, config: QLConfig = QLConfig()) -> str:
    enc = count_states(graph, config.block_size)
    return (f"{enc} stored states ({enc * N_BITS} with neighbour bits), {enc * N_ACTIONS * 4 / 1e6:.1f} MB "
            f"float32; {math.ceil(memory_bytes(graph, config.block_size) / 1e6)} MB while training")


class QLSharedPIBTPlanner(QLSharedPlanner):
    """`QLSharedPlanner` with the second livelock-breaking rule: a PIBT hand-off. Each step the
    table's greedy step is computed (its stall detector updated); when some robot is stalled
    (``patience`` steps without progress), the whole step is PIBT's (`qlmujoco.mapf.pibt`, Okumura
    et al. 2022, the same follow rule) instead, until no robot is stalled. PIBT's priorities are
    kept up to date every step. ``handoffs`` counts the steps PIBT made."""

    name = "ql_shared_pibt"

    def reset(self, graph, action_model, n_robots, seed) -> None:
        from qlmujoco.mapf.pibt import PIBTPlanner

        super().reset(graph, action_model, n_robots, seed)
        self.pibt = PIBTPlanner(follow=self.follow)
        self.pibt.reset(graph, action_model, n_robots, seed)
        self.handoffs = 0

    def step(self, positions, headings, goals, time_limit_s: float = 1.0):
        nxt, _ = super().step(positions, headings, goals, time_limit_s)
        if (self.stall >= self.patience).any():
            self.handoffs += 1
            return self.pibt.step(positions, headings, goals, time_limit_s)
        self.pibt.priorities(np.asarray(positions, dtype=np.int32), np.asarray(goals, dtype=np.int32))
        return nxt, headings
