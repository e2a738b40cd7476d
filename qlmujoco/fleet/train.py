"""Curriculum and transfer learning of the shared fleet Q-table (section 3.3), and plain Q-learning.

Stages (Tables 4 and 5): 1 delivery, 2 pick-up, 3 return, each with a Recognition phase (one
goal) and an Augmentation phase (the goals the knowledge was transferred to), six levels each,
ordered by distance to the goal; 4 the fleet: 2, 3 and 4 robots with 3, 4 and 5 books for
5,000, 3,000 and 2,000 episodes. Level k (1..6) runs Table 4's epochs (Recognition 50 k,
Augmentation 100 (k + 1)) with epsilon falling by eq. 3.6 from epsilon_max = 1.1 - 0.1 k to
0.1; alpha 0.2, gamma 0.9. Stage 1 runs both phases once per floor (7,500 episodes), stage 2
once (3,750), stage 3 only Augmentation (2,700): 13,950 episodes, Table 6's count, in 42 levels;
with stage 4's three, the 45 levels of section 3.4.1.

Transfer (section 3.3.4.1, `transfer`): the target state gets 80 % of the source state's
Q-values; in stage 4 (`transfer_to_neighbours`) an action onto an adjacent robot gets -100.

The numbers (central bay, Recognition goals, levels, epochs, epsilon_max, stage 4's levels) are a
`curriculum.Curriculum`: Tables 4 and 5 by default (`curriculum.table_curriculum`), or one
generated from the layout (`curriculum.generated_curriculum`, its own GENERATION RULES); the
order of stages, phases and transfers below is the same for both.

RULES (what the text leaves open, chosen here):

1. Levels: for each goal, the navigable nodes other than the goal, sorted by shortest-path
   distance to it (ties by node id), split into six near-equal parts, nearest first; a level
   trains from its own part only ("only cells not utilized in previous levels"). An episode
   draws a row (start node, bay, delivery point, stage) uniformly from the level's pool.
2. Recognition goals: the central bay (the middle one) for stages 2 and 3; in stage 1, on each
   floor the delivery point nearest the central bay (in the library: 'd' on floor 0, 'i' on
   floor 1; the authors' code used 'd' and 'o'). Floor 0 is trained first (the text's order).
   Stage 2 fixes the delivery point to index 0 (as the authors' code), stage 3 the same.
3. Episodes end on the stage's event (delivery, pick-up, return) or after 200 steps; stage 4
   episodes run the whole task (books from uniform bays to uniform delivery points, distinct
   uniform start nodes) and end when every robot is back or after 500 steps.
4. Transfers, all with factor 0.8: T1 / T2 after each floor's stage-1 Recognition to that
   floor's other delivery points; T3 after stage 1 from the central bay to the other bays;
   T4 after stage-2 Recognition from the central bay's goal to the other bays' (the pick-up
   prior the text describes); T5 after stage-2 Augmentation from delivery point 0 to all
   delivery points; T6 from stage 2's central-bay states to stage 3's; T7 after stage 3 to all
   bays and delivery points; T8 before stage 4 to every neighbour pattern with -100 onto
   robots. (The authors' code makes nine transfers, factors 0.5 to 0.9.)
5. Stage 4 explores with a constant epsilon 0.2 (the authors' code).
6. Plain Q-learning (Table 6): the same state space, alpha, gamma and step rules; each episode
   starts from a uniform (node, bay, delivery point, stage) and runs until the robot is back
   at a bay (one book), at most 500 steps; epsilon by eq. 3.6 from 1.0 to 0.1 over the whole budget.
7. - 9. (`rules` RULES 7 to 9.)
10. The arrival check (`certificate`, formerly called the convergence certificate; ``TrainConfig.certify``, a departure: training
    beyond Tables 4 and 5, its time in ``training.json``). After stages 1, 2 and 3: the greedy
    rollout from every single-robot state of the task stages trained so far (carrying after 1,
    also to-bay after 2, also returning after 3); each state that never arrives is a forced
    start of `REPAIR_EPISODES_PER_STATE` single-robot episodes (at least `MIN_REPAIR_EPISODES`
    a round, epsilon by eq. 3.6 from 0.5 to 0.1, ending on the stage's event), in rounds until
    none is left or `SINGLE_REPAIR_ROUNDS` rounds are spent. After stage 4 the same for all
    three task stages; then T8 again for the neighbour states stage 4 never visited (they copy
    the repaired values, as T8 copied the unrepaired ones); then every two-robot head-on
    encounter (`certificate.encounters`): each that fails is a forced start of
    `ENCOUNTER_EPISODES_PER_STATE` two-robot episodes (epsilon 0.2, stage 4's; each robot
    finishes its book and returns; only states with a robot around learn, so the checked
    single-robot part stays as it is), `ENCOUNTER_SUBSET_ROUNDS` rounds on the failing ones
    between checks of all of them, at most `ENCOUNTER_FULL_CHECKS` such checks. The counts
    before and after each stage's repair go to ``TrainedFleet.certificate`` (``not_arriving``
    per stage, ``not_arriving_final``).
11. Stage 4 runs Table 5's levels with `FLEET_SCALE` (10) times its epochs: 50,000, 30,000 and
    20,000 episodes (a departure, ``TrainConfig.fleet_scale``; 1 is Table 5's budget). With
    Table 5's budget and the arrival check, stage 4 leaves more encounters to repair (README).
12. A delivery in a stage-4 episode bootstraps from the robot's next state, that of its next
    book (TO_BAY), as the queue rule has it; the authors' ``multi_agent.step_agents`` learns
    from the returning state (their ``env.step`` returns flag 2) before it swaps in the next
    book (``TrainConfig.delivery_bootstrap = "return"``).

All random numbers come from one splitmix64 stream seeded by ``seed``: the same seed gives a
bit-identical table.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from . import certificate, checks, kernels
from .curriculum import (TABLE_AUGMENTATION_EPOCHS, TABLE_EPSILON_MAX, TABLE_FLEET_LEVELS, TABLE_LEVELS,
                         TABLE_RECOGNITION_EPOCHS, Curriculum, PhasePlan, distance_levels, level_pool, phase_goals,
                         table_curriculum)
from .executor import _arrays
from .layout import N_ACTIONS, Library
from .rules import MAX_FLEET_STEPS, MAX_TRAIN_STEPS, Rewards, n_states, stacked_manhattan
from .tasks import CARRY, RETURN, STAGE_NAMES, TO_BAY

N_LEVELS = TABLE_LEVELS
RECOGNITION_EPOCHS = TABLE_RECOGNITION_EPOCHS
AUGMENTATION_EPOCHS = TABLE_AUGMENTATION_EPOCHS
EPSILON_MAX = TABLE_EPSILON_MAX
EPSILON_MIN = 0.1
FLEET_LEVELS = TABLE_FLEET_LEVELS
"""Table 5: (robots, books, epochs)."""
FLEET_EPSILON = 0.2
TRANSFER_FACTOR = 0.8
BLOCKED_VALUE = -100.0
PLAIN_BUDGETS = (13_950, 27_900)
FLEET_SCALE = 10.0
"""Stage 4 runs Table 5's levels with ten times its epochs by default (RULES 11)."""
REPAIR_EPISODES_PER_STATE = 20
ENCOUNTER_EPISODES_PER_STATE = 10
MIN_REPAIR_EPISODES = 200
REPAIR_EPSILON = (0.5, 0.1)
"""Single-robot repair episodes: epsilon by eq. 3.6 from Table 4's last epsilon_max to 0.1."""
SINGLE_REPAIR_ROUNDS = 10
ENCOUNTER_FULL_CHECKS = 4
ENCOUNTER_SUBSET_ROUNDS = 4


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters (Table 4) and the reward (eq. 3.5).

    Attributes:
        episode_scale: multiplies every level's epochs (1.0 is the dissertation's; for tests).
        fleet_levels: stage 4's (robots, books, epochs), Table 5.
        fleet_scale: multiplies stage 4's epochs on top of ``episode_scale`` (RULES 11; 1.0 is
            Table 5's budget).
        certify: run the arrival check after every stage and train from its failing
            states (RULES 10); False gives the dissertation's budgets alone.
        encounter_sample: check and repair a seeded sample of this many two-robot encounters
            instead of all of them (None: all; for tests and quick runs).
        delivery_bootstrap: ``"next_book"`` (ours) or ``"return"`` (the authors'): RULES 12.
        distance: eq. 3.3's D_M, ``"channel"`` (ours, `rules` RULES 2) or ``"stacked"`` (the
            authors' stacked grid, `rules.stacked_manhattan`).
    """

    alpha: float = 0.2
    gamma: float = 0.9
    rewards: Rewards = field(default_factory=Rewards)
    episode_scale: float = 1.0
    fleet_levels: tuple[tuple[int, int, int], ...] = FLEET_LEVELS
    fleet_scale: float = FLEET_SCALE
    certify: bool = True
    encounter_sample: int | None = None
    delivery_bootstrap: str = "next_book"
    distance: str = "channel"

    def __post_init__(self) -> None:
        if (not 0 < self.alpha <= 1 or not 0 <= self.gamma <= 1 or not self.episode_scale > 0
                or not self.fleet_scale > 0 or (self.encounter_sample is not None and self.encounter_sample < 1)
                or self.delivery_bootstrap not in ("next_book", "return") or self.distance not in ("channel", "stacked")):
            raise ValueError(f"TrainConfig out of range: {self}")

    @property
    def learn(self) -> int:
        """`kernels.fleet_episode`'s ``learn`` for training episodes (RULES 12)."""
        return kernels.LEARN_ALL | (kernels.BOOTSTRAP_RETURN if self.delivery_bootstrap == "return" else 0)

    def episodes(self, epochs: int) -> int:
        return max(1, int(round(epochs * self.episode_scale)))

    def to_dict(self) -> dict:
        out = asdict(self)
        out["fleet_levels"] = [list(v) for v in self.fleet_levels]
        return out


@dataclass(frozen=True, eq=False)
class LevelRecord:
    """What one curriculum level did (Table 7, Figure 18)."""

    stage: int
    phase: str
    level: int
    goal: str
    episodes: int
    seconds: float
    states_visited: int
    returns: np.ndarray

    def summary(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "returns"}
        n = max(1, len(self.returns) // 10)
        out["mean_return_first_10pct"] = float(self.returns[:n].mean()) if len(self.returns) else float("nan")
        out["mean_return_last_10pct"] = float(self.returns[-n:].mean()) if len(self.returns) else float("nan")
        return out


@dataclass(frozen=True, eq=False)
class TrainedFleet:
    """A shared Q-table and how it was made.

    Attributes:
        levels: the curriculum's levels (45 for stages 1 to 4).
        phase_visited: (phase name, distinct states visited in all its levels), Table 7's columns.
        repairs: the arrival check's forced-start training runs (RULES 10), in order.
        certificate: the arrival check's counts (`certificate`) after every stage (``not_arriving``), at the end
            (``not_arriving_final``) and each check (``checks``); empty without ``certify``.
        check_seconds: wall time of the arrival check's checks, s.
        curriculum: the `curriculum.Curriculum` that ran (None: no curriculum, plain Q-learning).
    """

    q: np.ndarray
    levels: tuple[LevelRecord, ...]
    transfers: tuple[tuple[str, int], ...]
    visited: np.ndarray
    config: TrainConfig
    method: str
    seed: int
    library_hash: str
    phase_visited: tuple[tuple[str, int], ...] = ()
    repairs: tuple[LevelRecord, ...] = ()
    certificate: dict = field(default_factory=dict)
    check_seconds: float = 0.0
    curriculum: Curriculum | None = None

    @property
    def curriculum_seconds(self) -> float:
        """Wall time of the curriculum's levels (Tables 4 and 5 budgets, RULES 11), s."""
        return float(sum(r.seconds for r in self.levels))

    @property
    def repair_seconds(self) -> float:
        """Wall time of the arrival check: its checks and its forced-start episodes, s."""
        return float(sum(r.seconds for r in self.repairs)) + self.check_seconds

    @property
    def total_seconds(self) -> float:
        return self.curriculum_seconds + self.repair_seconds

    @property
    def episodes(self) -> int:
        return int(sum(r.episodes for r in self.levels) + sum(r.episodes for r in self.repairs))


# ----------------------------------------------------------------------------------------------
# State sets and transfers


def states(library: Library, nodes, p, d, stage, bits=0) -> np.ndarray:
    """Dense indices of all combinations (broadcast) of the given components."""
    nodes, p, d, stage, bits = np.broadcast_arrays(*(np.asarray(x, dtype=np.int64) for x in (nodes, p, d, stage, bits)))
    nb, nd = len(library.bays), len(library.delivery)
    return ((((nodes * nb + p) * nd + d) * 3 + stage) * kernels.N_BITS + bits).reshape(-1)


def transfer(q: np.ndarray, source: np.ndarray, target: np.ndarray, factor: float = TRANSFER_FACTOR) -> int:
    """Section 3.3.4.1: ``Q(target) = factor * Q(source)``, row by row; returns the rows written."""
    source, target = np.asarray(source), np.asarray(target)
    if source.shape != target.shape:
        raise ValueError(f"transfer: {source.shape} sources for {target.shape} targets")
    keep = source != target
    q[target[keep]] = factor * q[source[keep]]
    return int(keep.sum())


def transfer_to_neighbours(q: np.ndarray, factor: float = TRANSFER_FACTOR, blocked: float = BLOCKED_VALUE,
                           keep: np.ndarray | None = None) -> int:
    """Stage 4's transfer: from each state with no robot around to the same state with each of the
    15 neighbour patterns, 80 % of the values, ``blocked`` (-100) for actions onto a robot.

    ``keep`` (bool, one per state) marks target states not to overwrite (RULES 10: the states
    stage 4 has learned). Returns the states written."""
    q4 = q.reshape(-1, kernels.N_BITS, N_ACTIONS)
    kept = None if keep is None else np.asarray(keep, dtype=bool).reshape(-1, kernels.N_BITS)
    written = 0
    for bits in range(1, kernels.N_BITS):
        new = factor * q4[:, 0, :]
        for a in range(4):
            if bits >> a & 1:
                new[:, a] = blocked
        rows = slice(None) if kept is None else ~kept[:, bits]
        q4[rows, bits, :] = new[rows]
        written += q4.shape[0] if kept is None else int(rows.sum())
    return written


# ----------------------------------------------------------------------------------------------
# The curriculum


class _Trainer:
    """Runs levels, transfers and the arrival check on one table, one random stream and one visited set."""

    def __init__(self, library: Library, config: TrainConfig, seed: int):
        self.library = library
        self.config = config
        self.q = np.zeros((n_states(library), N_ACTIONS), dtype=np.float64)
        self.rng = np.array([seed], dtype=np.uint64)
        self.visited = np.zeros(self.q.shape[0], dtype=np.bool_)
        self.fleet_visited = np.zeros(self.q.shape[0], dtype=np.bool_)
        self.arrays = _arrays(library)
        if config.distance == "stacked":
            self.arrays = (self.arrays[0], stacked_manhattan(library)) + self.arrays[2:]
        self.weights = config.rewards.as_array()
        self.levels: list[LevelRecord] = []
        self.repairs: list[LevelRecord] = []
        self.transfers: list[tuple[str, int]] = []
        self.phase_visited: dict[str, np.ndarray] = {}
        self.checks: list[dict] = []
        self.not_arriving: dict[str, dict] = {}
        self.check_seconds = 0.0
        self._encounters: np.ndarray | None = None

    def run(self, stage, phase, level, goal, episodes, pool, eps_max, eps_min, terminal,
            n_robots=1, n_books=0, max_steps=MAX_TRAIN_STEPS, repair=False) -> None:
        if pool is not None and pool.shape[0] == 0:
            episodes = 0
        returns = np.zeros(episodes, dtype=np.float64)
        seen = np.zeros_like(self.visited)
        t0 = time.perf_counter()
        if episodes:
            kernels.run_episodes(
                self.q, *self.arrays, self.weights,
                pool if pool is not None else np.zeros((1, 4), dtype=np.int64), n_robots, n_books,
                terminal, max_steps, eps_max, eps_min, self.config.alpha, self.config.gamma,
                self.rng, seen, returns, self.config.learn,
            )
        self._record(stage, phase, level, goal, episodes, time.perf_counter() - t0, seen, returns, repair)

    def _record(self, stage, phase, level, goal, episodes, seconds, seen, returns, repair) -> None:
        self.visited |= seen
        if stage == 4:
            self.fleet_visited |= seen
        key = f"stage {stage} {phase}"
        self.phase_visited[key] = self.phase_visited.get(key, np.zeros_like(seen)) | seen
        (self.repairs if repair else self.levels).append(
            LevelRecord(stage, phase, level, goal, episodes, seconds, int(seen.sum()), returns))

    def phase(self, plan: PhasePlan, goal: str, goals, terminal) -> None:
        """The levels of one phase of ``plan`` (`curriculum`): pools by distance to ``goals``."""
        n = len(plan.epochs)
        for k in range(n):
            self.run(plan.stage, plan.phase, k + 1, goal, self.config.episodes(plan.epochs[k]),
                     level_pool(self.library, goals, k, n), plan.eps_max[k], EPSILON_MIN, terminal)

    def transfer(self, name: str, source: np.ndarray, target: np.ndarray) -> None:
        self.transfers.append((name, transfer(self.q, source, target)))

    # -- the arrival check (RULES 10) -----------------------------------------------------------
    def encounter_rows(self) -> np.ndarray:
        if self._encounters is None:
            self._encounters = certificate.encounters(self.library, self.config.encounter_sample)
        return self._encounters

    def _single(self) -> certificate.SingleCheck:
        t0 = time.perf_counter()
        out = certificate.single_robot_check(self.library, self.q)
        self.check_seconds += time.perf_counter() - t0
        return out

    def _pair(self) -> certificate.EncounterCheck:
        t0 = time.perf_counter()
        out = certificate.encounter_check(self.library, self.q, self.encounter_rows())
        self.check_seconds += time.perf_counter() - t0
        return out

    def repair_single(self, stage: int, task_stages) -> certificate.SingleCheck:
        """Forced starts from the single-robot states of ``task_stages`` that never arrive, until
        none is left or `SINGLE_REPAIR_ROUNDS` rounds are spent; returns the last check."""
        for rnd in range(SINGLE_REPAIR_ROUNDS + 1):
            check = self._single()
            failing = check.failing
            failing = failing[np.isin(failing[:, 3], task_stages)]
            self.checks.append({"after": f"stage {stage}", "round": rnd, "single": check.not_arriving()})
            if failing.shape[0] == 0 or rnd == SINGLE_REPAIR_ROUNDS:
                return check
            for st in task_stages:
                pool = failing[failing[:, 3] == st]
                if pool.shape[0]:
                    episodes = max(MIN_REPAIR_EPISODES, REPAIR_EPISODES_PER_STATE * pool.shape[0])
                    self.run(stage, "repair", rnd + 1, f"{STAGE_NAMES[st]}: {pool.shape[0]} states", episodes, pool,
                             *REPAIR_EPSILON, _TERMINAL[st], repair=True)
        return check

    def repair_encounters(self, failing: np.ndarray, rnd: int) -> None:
        """Two-robot episodes from the failing encounters, learning the states with a robot around
        (the checked single-robot part of the table stays as it is)."""
        episodes = max(MIN_REPAIR_EPISODES, ENCOUNTER_EPISODES_PER_STATE * failing.shape[0])
        returns = np.zeros(episodes, dtype=np.float64)
        seen = np.zeros_like(self.visited)
        t0 = time.perf_counter()
        certificate.encounter_episodes(self.q, *self.arrays, self.weights, failing, MAX_TRAIN_STEPS,
                                       FLEET_EPSILON, FLEET_EPSILON, self.config.alpha, self.config.gamma,
                                       kernels.LEARN_NEIGHBOURS | (self.config.learn & kernels.BOOTSTRAP_RETURN),
                                       self.rng, seen, returns)
        self._record(4, "repair", rnd, f"encounters: {failing.shape[0]}", episodes, time.perf_counter() - t0,
                     seen, returns, True)

    def repair_pairs(self) -> int:
        """Forced starts from the failing encounters: rounds on the failing subset, each set of
        rounds followed by a check of every encounter, at most `ENCOUNTER_FULL_CHECKS` of those;
        returns the failing count of the last full check."""
        check = self._pair()
        rnd = 0
        for full in range(1, ENCOUNTER_FULL_CHECKS + 1):
            self.checks.append({"after": "stage 4", "round": rnd, "encounters": check.not_arriving()})
            if check.not_arriving() == 0 or full == ENCOUNTER_FULL_CHECKS:
                break
            subset = check.failing
            for _ in range(ENCOUNTER_SUBSET_ROUNDS):
                rnd += 1
                self.repair_encounters(subset, rnd)
                t0 = time.perf_counter()
                sub = certificate.encounter_check(self.library, self.q, subset)
                self.check_seconds += time.perf_counter() - t0
                self.checks.append({"after": "stage 4", "round": rnd, "encounters_subset": sub.not_arriving(),
                                    "subset": int(subset.shape[0])})
                subset = sub.failing
                if subset.shape[0] == 0:
                    break
            check = self._pair()
        return check.not_arriving()

    def certify(self, stage: int) -> None:
        """The arrival check after ``stage`` (module doc, RULES 10); records ``not_arriving``."""
        task_stages = {1: (CARRY,), 2: (CARRY, TO_BAY), 3: (CARRY, TO_BAY, RETURN)}.get(stage, (CARRY, TO_BAY, RETURN))
        t_check, n_rep = self.check_seconds, len(self.repairs)
        before = self._single().not_arriving()
        pairs_before = self._pair().not_arriving() if stage == 4 else None
        after = self.repair_single(stage, task_stages).not_arriving()
        pairs = None
        if stage == 4:
            # neighbour states stage 4 never learned take T8's copy of the repaired values
            transfer_to_neighbours(self.q, keep=self.fleet_visited)
            pairs = self.repair_pairs()
        new = self.repairs[n_rep:]
        self.not_arriving[str(stage)] = {
            "before_repair": {**before, "encounters": pairs_before}, "after_repair": {**after, "encounters": pairs},
            "repair_episodes": int(sum(r.episodes for r in new)),
            "seconds": float(sum(r.seconds for r in new)) + self.check_seconds - t_check}

    def certificate_record(self) -> dict:
        if not self.not_arriving:
            return {}
        last = self.not_arriving[max(self.not_arriving)]["after_repair"]
        return {"not_arriving": self.not_arriving, "not_arriving_final": dict(last),
                "single_robot_states": int(certificate.single_robot_rows(self.library).shape[0]),
                "encounters": int(self.encounter_rows().shape[0]) if self._encounters is not None else None,
                "checks": self.checks}

    def result(self, method: str, seed: int, curriculum: Curriculum | None = None) -> "TrainedFleet":
        counts = tuple((k, int(v.sum())) for k, v in self.phase_visited.items())
        return TrainedFleet(self.q, tuple(self.levels), tuple(self.transfers), self.visited, self.config,
                            method, seed, self.library.content_hash, counts, tuple(self.repairs),
                            self.certificate_record(), self.check_seconds, curriculum)


_TERMINAL = {TO_BAY: kernels.PICKUP, CARRY: kernels.DELIVERY, RETURN: kernels.FINISH}
"""The event that ends a single-robot episode of each task stage."""


def train_curriculum(library: Library, config: TrainConfig = TrainConfig(), seed: int = 0,
                     stages: tuple[int, ...] = (1, 2, 3, 4), curriculum: Curriculum | None = None) -> TrainedFleet:
    """Stages 1 to 4 of section 3.3 (module doc and RULES) on one shared table, each followed by
    the arrival check and its forced-start training with ``config.certify`` (RULES 10).

    ``curriculum`` (`qlmujoco.fleet.curriculum`) gives the central bay, the Recognition goals,
    each phase's levels and epochs and stage 4's levels; None is Tables 4 and 5 with
    ``config.fleet_levels`` (`curriculum.table_curriculum`). Stage 4's epochs are multiplied by
    ``config.fleet_scale`` for every curriculum."""
    where = "config.fleet_levels" if curriculum is None else "curriculum.fleet_levels"
    _check_training(library, config, seed)
    if curriculum is None:
        _check_fleet_levels(library, config.fleet_levels if 4 in stages else (), where)
        curriculum = table_curriculum(library, config.fleet_levels)
    _check_curriculum(library, curriculum)
    _check_fleet_levels(library, curriculum.fleet_levels if 4 in stages else (), where)
    if not set(stages) <= {1, 2, 3, 4}:
        raise ValueError(f"stages must be drawn from 1, 2, 3, 4, got {tuple(stages)}")
    tr = _Trainer(library, config, seed)
    if 1 in stages:
        _stage_1(tr, curriculum)
    if 2 in stages:
        _stage_2(tr, curriculum)
    if 3 in stages:
        _stage_3(tr, curriculum)
    if 4 in stages:
        tr.transfers.append(("T: no robot around -> every neighbour pattern, -100 onto robots",
                             transfer_to_neighbours(tr.q)))
        for k, (robots, books, epochs) in enumerate(curriculum.fleet_levels):
            tr.run(4, "fleet", k + 1, f"{robots} robots, {books} books", config.episodes(epochs * config.fleet_scale),
                   None, FLEET_EPSILON, FLEET_EPSILON, kernels.FINISH, robots, books, MAX_FLEET_STEPS)
        if config.certify:
            tr.certify(4)
    return tr.result("ql_cl_tl", seed, curriculum)


def _stage_1(tr: "_Trainer", cur: Curriculum) -> None:
    """Delivery: per floor Recognition, T1 / T2, Augmentation; then T3 (RULES 2 and 4)."""
    lib, nodes = tr.library, np.arange(tr.library.n_nodes)
    pc, nb, nd = cur.central_bay, len(lib.bays), len(lib.delivery)
    for f, d0 in cur.recognition_delivery:
        on_floor = [i for i, c in enumerate(lib.delivery) if c[0] == f]
        tr.phase(cur.plan(1, "recognition", f), f"delivery {d0} (floor {f})",
                 phase_goals(lib, cur, 1, "recognition", f), kernels.DELIVERY)
        others = [i for i in on_floor if i != d0]
        src = states(lib, nodes[:, None], pc, d0, CARRY)
        dst = states(lib, nodes[:, None], pc, np.array(others)[None, :], CARRY) if others else src[:0]
        tr.transfer(f"T: delivery {d0} -> floor {f}'s delivery points", np.repeat(src, len(others)), dst)
        tr.phase(cur.plan(1, "augmentation", f), f"floor {f} delivery points",
                 phase_goals(lib, cur, 1, "augmentation", f), kernels.DELIVERY)
    others = np.array([b for b in range(nb) if b != pc])
    n_, d_, p_ = np.meshgrid(nodes, np.arange(nd), others, indexing="ij")
    tr.transfer("T: central bay -> other bays (carrying)",
                states(lib, n_, pc, d_, CARRY), states(lib, n_, p_, d_, CARRY))
    if tr.config.certify:
        tr.certify(1)


def _stage_2(tr: "_Trainer", cur: Curriculum) -> None:
    """Pick-up: Recognition at the central bay, T4, Augmentation at every bay, T5 (RULES 2 and 4)."""
    lib, nodes = tr.library, np.arange(tr.library.n_nodes)
    pc, d_fix, nb, nd = cur.central_bay, cur.fixed_delivery, len(lib.bays), len(lib.delivery)
    tr.phase(cur.plan(2, "recognition"), "central bay", phase_goals(lib, cur, 2, "recognition"), kernels.PICKUP)
    others = np.array([b for b in range(nb) if b != pc])
    n_, p_ = np.meshgrid(nodes, others, indexing="ij")
    tr.transfer("T: central bay -> other bays (pick-up)",
                states(lib, n_, pc, d_fix, TO_BAY), states(lib, n_, p_, d_fix, TO_BAY))
    tr.phase(cur.plan(2, "augmentation"), "all bays", phase_goals(lib, cur, 2, "augmentation"), kernels.PICKUP)
    n_, p_, d_ = np.meshgrid(nodes, np.arange(nb), np.arange(nd), indexing="ij")
    tr.transfer(f"T: delivery point {d_fix} -> all (pick-up)",
                states(lib, n_, p_, d_fix, TO_BAY), states(lib, n_, p_, d_, TO_BAY))
    if tr.config.certify:
        tr.certify(2)


def _stage_3(tr: "_Trainer", cur: Curriculum) -> None:
    """Return: T6, Augmentation to any bay, T7 (RULES 4)."""
    lib, nodes = tr.library, np.arange(tr.library.n_nodes)
    pc, d_fix, nb, nd = cur.central_bay, cur.fixed_delivery, len(lib.bays), len(lib.delivery)
    tr.transfer("T: pick-up at the central bay -> return",
                states(lib, nodes, pc, d_fix, TO_BAY), states(lib, nodes, pc, d_fix, RETURN))
    tr.phase(cur.plan(3, "augmentation"), "any bay", phase_goals(lib, cur, 3, "augmentation"), kernels.FINISH)
    n_, p_, d_ = np.meshgrid(nodes, np.arange(nb), np.arange(nd), indexing="ij")
    tr.transfer("T: return -> all bays and delivery points",
                states(lib, n_, pc, d_fix, RETURN), states(lib, n_, p_, d_, RETURN))
    if tr.config.certify:
        tr.certify(3)


def train_plain(library: Library, episodes: int, config: TrainConfig = TrainConfig(), seed: int = 0) -> TrainedFleet:
    """Plain Q-learning on the same state space (RULES 6), Table 6's baseline."""
    _check_training(library, config, seed)
    checks.integer(episodes, "episodes", low=1)
    tr = _Trainer(library, config, seed)
    n_, p_, d_, a_ = np.meshgrid(np.arange(library.n_nodes), np.arange(len(library.bays)),
                                 np.arange(len(library.delivery)), np.arange(3), indexing="ij")
    pool = np.stack([x.reshape(-1) for x in (n_, p_, d_, a_)], axis=1).astype(np.int64)
    tr.run(0, "plain", 1, "whole task", episodes, pool, 1.0, EPSILON_MIN, kernels.FINISH, max_steps=MAX_FLEET_STEPS)
    return tr.result(f"ql_plain_{episodes}", seed)


PLAIN_FLEET_SHARE = 0.5
"""`train_plain_fleet`: the share of its episodes that are single-robot whole-task episodes."""


def train_plain_fleet(library: Library, episodes: int, config: TrainConfig = TrainConfig(), seed: int = 0) -> TrainedFleet:
    """Plain Q-learning that also meets other robots: no curriculum, no transfer, no arrival
    check, a baseline for H2 that, unlike `train_plain`, learns the states with a robot around.

    The first `PLAIN_FLEET_SHARE` of the ``episodes`` are `train_plain`'s (RULES 6: one robot, a
    uniform start state, the whole task); the rest are stage 4's fleet episodes (RULES 3: the
    whole task with ``config.fleet_levels``' robots and books, the episodes split between the
    levels in their epochs' proportions, 5 : 3 : 2), all from a zero table. Epsilon falls by eq.
    3.6 from 1.0 to 0.1 over all the episodes, piece by piece (a design of this package: the
    dissertation's plain baseline is single-robot only, and at 5 or 9 robots its table has never
    seen a neighbour).
    """
    _check_training(library, config, seed, fleet_levels=True)
    checks.integer(episodes, "episodes", low=2)
    tr = _Trainer(library, config, seed)
    n_, p_, d_, a_ = np.meshgrid(np.arange(library.n_nodes), np.arange(len(library.bays)),
                                 np.arange(len(library.delivery)), np.arange(3), indexing="ij")
    pool = np.stack([x.reshape(-1) for x in (n_, p_, d_, a_)], axis=1).astype(np.int64)
    single = max(1, int(round(episodes * PLAIN_FLEET_SHARE)))
    weights = np.array([lv[2] for lv in config.fleet_levels], dtype=float)
    counts = np.floor((episodes - single) * weights / weights.sum()).astype(int)
    counts[-1] += episodes - single - int(counts.sum())
    eps = lambda k: 1.0 + (EPSILON_MIN - 1.0) * k / episodes  # noqa: E731 (eq. 3.6 after k episodes)
    done = 0
    tr.run(0, "plain", 1, "whole task", single, pool, eps(0), eps(single), kernels.FINISH, max_steps=MAX_FLEET_STEPS)
    done += single
    for k, ((robots, books, _), count) in enumerate(zip(config.fleet_levels, counts)):
        tr.run(4, "plain fleet", k + 1, f"{robots} robots, {books} books", int(count), None, eps(done),
               eps(done + int(count)), kernels.FINISH, robots, books, MAX_FLEET_STEPS)
        done += int(count)
    return tr.result(f"ql_plain_fleet_{episodes}", seed)


def _check_training(library: Library, config: TrainConfig, seed: int, fleet_levels: bool = False) -> None:
    """The inputs the training kernels take, checked before any is called (`checks`); the fleet
    levels of ``config`` too when they will run."""
    checks.library(library)
    checks.seed(seed)
    if not isinstance(config, TrainConfig):
        raise TypeError(f"config must be a TrainConfig, got {type(config).__name__}")
    checks.rewards(config.rewards, "config.rewards")
    if fleet_levels:
        _check_fleet_levels(library, config.fleet_levels, "config.fleet_levels")


def _check_curriculum(library: Library, cur: Curriculum) -> None:
    """A curriculum that fits ``library``: its bays, delivery points and floors exist and it has
    every phase stages 1 to 3 run (checked before any training)."""
    if not isinstance(cur, Curriculum):
        raise TypeError(f"curriculum must be a Curriculum, got {type(cur).__name__}")
    nb, nd = len(library.bays), len(library.delivery)
    if not 0 <= cur.central_bay < nb or not 0 <= cur.fixed_delivery < nd:
        raise ValueError(f"curriculum {cur.name!r}: central bay {cur.central_bay} or fixed delivery point "
                         f"{cur.fixed_delivery} is not in {library.name} ({nb} bays, {nd} delivery points)")
    floors = sorted({c[0] for c in library.delivery})
    if sorted(f for f, _ in cur.recognition_delivery) != floors or not all(
            0 <= d < nd and library.delivery[d][0] == f for f, d in cur.recognition_delivery):
        raise ValueError(f"curriculum {cur.name!r}: recognition delivery points {cur.recognition_delivery} are not "
                         f"one delivery point of {library.name} on each of its floors {floors}")
    keys = [(1, ph, f) for f in floors for ph in ("recognition", "augmentation")]
    keys += [(2, "recognition", None), (2, "augmentation", None), (3, "augmentation", None)]
    for key in keys:
        cur.plan(*key)


def _check_fleet_levels(library: Library, levels, name: str) -> None:
    """Stage 4's (robots, books, epochs), ``name`` in the message."""
    for k, level in enumerate(levels):
        where = f"{name}[{k}]"
        if len(level) != 3:
            raise ValueError(f"{where} must be (robots, books, epochs), got {level!r}")
        # distinct start nodes are drawn for the robots: more robots than cells would never end
        checks.integer(level[0], f"{where} robots", low=1, high=library.n_nodes)
        checks.integer(level[1], f"{where} books", low=1)
        checks.integer(level[2], f"{where} epochs", low=0)


def warm_up(library: Library) -> float:
    """Compile (or load from numba's cache) the training kernels; returns the seconds it took."""
    t0 = time.perf_counter()
    tr = _Trainer(library, TrainConfig(), 0)
    tr.run(0, "warm-up", 1, "", 1, np.zeros((1, 4), dtype=np.int64), 1.0, 0.1, kernels.FINISH, max_steps=2)
    tr.run(0, "warm-up", 1, "", 1, None, 0.2, 0.2, kernels.FINISH, 2, 1, 2)
    rows = certificate.encounters(library, sample=1)
    certificate.single_robot_check(library, tr.q, certificate.single_robot_rows(library)[:1])
    certificate.encounter_check(library, tr.q, rows)
    certificate.encounter_episodes(tr.q, *tr.arrays, tr.weights, rows, 2, 0.2, 0.2, 0.2, 0.9, kernels.LEARN_NEIGHBOURS,
                                   tr.rng, tr.visited, np.zeros(1))
    return time.perf_counter() - t0
