"""The fleet curriculum as data (section 3.3): the hand-made one of Tables 4 and 5, and one
generated from the layout (the dissertation's future work: "developing automated curriculum
generation methods could facilitate scalability to more extensive and diverse environments").

A `Curriculum` says what `train.train_curriculum` runs; the order of stages, phases and transfers
(train RULES 1 to 4) is the same for every curriculum:

- stage 1 (delivery), per floor in ``recognition_delivery``'s order: Recognition towards that
  floor's recognition delivery point, then Augmentation towards all of the floor's delivery points,
  all carrying a book of ``central_bay``;
- stage 2 (pick-up): Recognition towards ``central_bay``, Augmentation towards every bay, the
  delivery point fixed to ``fixed_delivery``;
- stage 3 (return): Augmentation towards any bay;
- stage 4 (the fleet): ``fleet_levels``' (robots, books, epochs), each run for ``epochs`` x
  ``TrainConfig.fleet_scale`` x ``TrainConfig.episode_scale`` episodes.

A phase's level k trains from the k-th of ``len(plan.epochs)`` near-equal parts of the nodes
sorted by distance to the goal (`distance_levels`, train RULES 1), for ``plan.epochs[k]`` x
``episode_scale`` episodes with epsilon by eq. 3.6 from ``plan.eps_max[k]`` to 0.1.

`table_curriculum` is Tables 4 and 5: six levels in every phase, Recognition 50 k and
Augmentation 100 (k + 1) epochs, epsilon_max 1.1 - 0.1 k, the middle bay as the central bay,
delivery point 0 fixed in stage 2, Table 5's fleet levels; 13,950 episodes in stages 1 to 3, 42
levels there and 45 with stage 4.

`generated_curriculum` derives every number from the layout (GENERATION RULES; each constant
below is a choice of this package, not the dissertation's):

G1. Central bay: the bay with the least sum of shortest-path distances to the other bays (ties:
    the least sum to every node, then the lower index); the hub the bay transfers T3 and T4 copy
    from. In the library it is the middle bay, as the hand-made curriculum's.
G2. Recognition delivery points: per floor, the delivery point nearest the central bay (ties by
    index), floor 0 first (train RULES 2). The delivery point fixed in stage 2 is the first
    floor's recognition point (the hand-made one fixes 'a').
G3. Levels: a phase has ceil(E / `LEVEL_SPAN`) levels (at least 1), E the largest eccentricity
    (the farthest node's distance, in moves) of the phase's goals; `LEVEL_SPAN` = 4 moves a level.
G4. Episodes: level k's budget is c x the sum, over the level's pool (every start node of every
    goal of the phase, `phase_goals`), of the start's distance to its goal, rounded up: c =
    `RECOGNITION_EPISODES_PER_MOVE` (1.0) in a Recognition phase (a blank table), c =
    `AUGMENTATION_EPISODES_PER_MOVE` (0.25) in an Augmentation phase (it starts from a transferred
    prior). Far levels get more episodes, as Table 4's do.
G5. Epsilon: epsilon_max falls linearly from `EPSILON_FIRST` (1.0) at the first level to
    `EPSILON_LAST` (0.5) at the last (Table 4's endpoints; 1.0 with one level).
G6. Fleet levels: one per fleet size from 2 to R = max(2, min(n_bays - 1, n_nodes //
    `NODES_PER_ROBOT`)) robots (a level's robots all fit at the bays with one bay free; at most
    one robot per `NODES_PER_ROBOT` = 20 free nodes), each with robots + 1 books (Table 5's
    pattern: one robot takes a second book by the queue rule). Their epochs sum to
    `FLEET_EPOCHS_PER_TASK_STATE` (1.25) x n_nodes x n_bays x n_delivery (the single-robot states
    of one task stage, whose 15 neighbour patterns stage 4 learns), shared in proportion to
    1 / robots and rounded up (Table 5 gives 5 : 3 : 2, 1 / robots 6 : 4 : 3).

In the library G1 and G2 give the hand-made choices (bay 2; 'd' and 'i'; 'd' fixed instead of
'a'); G3 to G5 39 levels in stages 1 to 3 (5 or 6 a phase) and 8,302 episodes there (Tables 4
and 5: 42 and 13,950); G6 fleet levels of 2, 3, 4 robots with 3, 4, 5 books for 4,587, 3,058 and
2,294 epochs (Table 5: 5,000, 3,000, 2,000); ``python -m qlmujoco.fleet.curriculum`` prints both.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from .layout import Library
from .tasks import CARRY, RETURN, TO_BAY

TABLE_LEVELS = 6
TABLE_RECOGNITION_EPOCHS = (50, 100, 150, 200, 250, 300)
TABLE_AUGMENTATION_EPOCHS = (200, 300, 400, 500, 600, 700)
TABLE_EPSILON_MAX = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)
TABLE_FLEET_LEVELS = ((2, 3, 5000), (3, 4, 3000), (4, 5, 2000))
"""Tables 4 and 5: epochs per level (Recognition, Augmentation), epsilon_max, (robots, books, epochs)."""

LEVEL_SPAN = 4
"""G3: moves of eccentricity per level (a choice)."""
RECOGNITION_EPISODES_PER_MOVE = 1.0
AUGMENTATION_EPISODES_PER_MOVE = 0.25
"""G4: episodes per move of start-to-goal distance in a level's pool (choices)."""
EPSILON_FIRST, EPSILON_LAST = 1.0, 0.5
"""G5: epsilon_max at the first and the last level (Table 4's endpoints)."""
NODES_PER_ROBOT = 20
"""G6: free nodes per robot of the largest fleet level (a choice)."""
FLEET_EPOCHS_PER_TASK_STATE = 1.25
"""G6: stage 4's epochs per single-robot state of one task stage (a choice)."""

PHASES = ("recognition", "augmentation")


@dataclass(frozen=True)
class PhasePlan:
    """One phase of stages 1 to 3.

    Attributes:
        stage: 1 (delivery), 2 (pick-up) or 3 (return).
        phase: ``"recognition"`` or ``"augmentation"``.
        floor: the floor of a stage-1 phase, None otherwise.
        epochs: episodes of each level (before ``TrainConfig.episode_scale``), nearest level first;
            its length is the phase's number of levels.
        eps_max: eq. 3.6's epsilon_max of each level.
    """

    stage: int
    phase: str
    floor: int | None
    epochs: tuple[int, ...]
    eps_max: tuple[float, ...]

    def __post_init__(self) -> None:
        if (self.stage not in (1, 2, 3) or self.phase not in PHASES or len(self.epochs) < 1
                or len(self.eps_max) != len(self.epochs) or min(self.epochs) < 0
                or not all(0 <= e <= 1 for e in self.eps_max)):
            raise ValueError(f"PhasePlan out of range: {self}")


@dataclass(frozen=True)
class Curriculum:
    """What `train.train_curriculum` runs (module doc).

    Attributes:
        name: ``"table"`` (Tables 4 and 5) or ``"generated"`` (from the layout).
        central_bay: index into ``Library.bays`` of the Recognition bay (stages 1 to 3).
        recognition_delivery: (floor, delivery index) of each floor's stage-1 Recognition point,
            in training order.
        fixed_delivery: the delivery index fixed in stages 2 and 3 before transfer T5 / T7.
        phases: the phases of stages 1 to 3, in training order.
        fleet_levels: stage 4's (robots, books, epochs); epochs before ``fleet_scale``.
    """

    name: str
    central_bay: int
    recognition_delivery: tuple[tuple[int, int], ...]
    fixed_delivery: int
    phases: tuple[PhasePlan, ...]
    fleet_levels: tuple[tuple[int, int, int], ...]

    def plan(self, stage: int, phase: str, floor: int | None = None) -> PhasePlan:
        """The phase ``(stage, phase, floor)`` (KeyError if the curriculum has none)."""
        for p in self.phases:
            if (p.stage, p.phase, p.floor) == (stage, phase, floor):
                return p
        raise KeyError(f"curriculum {self.name!r} has no stage {stage} {phase} phase (floor {floor})")

    @property
    def n_levels(self) -> int:
        """Levels of stages 1 to 4 (section 3.4.1's 45 for Tables 4 and 5)."""
        return sum(len(p.epochs) for p in self.phases) + len(self.fleet_levels)

    @property
    def single_robot_epochs(self) -> int:
        """Episodes of stages 1 to 3 at ``episode_scale`` 1 (Table 6's 13,950 for Tables 4 and 5)."""
        return int(sum(sum(p.epochs) for p in self.phases))

    def summary(self) -> dict:
        """JSON-ready description (``training.json``)."""
        return {"name": self.name, "central_bay": self.central_bay,
                "recognition_delivery": [list(v) for v in self.recognition_delivery],
                "fixed_delivery": self.fixed_delivery, "n_levels": self.n_levels,
                "single_robot_epochs": self.single_robot_epochs,
                "phases": [{"stage": p.stage, "phase": p.phase, "floor": p.floor, "epochs": list(p.epochs),
                            "eps_max": list(p.eps_max)} for p in self.phases],
                "fleet_levels": [list(v) for v in self.fleet_levels]}


# ----------------------------------------------------------------------------------------------
# Levels and goals, shared by the curricula and the trainer


def distance_levels(library: Library, goal_nodes, n_levels: int = TABLE_LEVELS) -> list[np.ndarray]:
    """train RULES 1: nodes other than the goal(s), by distance to the nearest goal (ties by node
    id), in ``n_levels`` near-equal parts, nearest first."""
    goal_nodes = np.atleast_1d(np.asarray(goal_nodes, dtype=np.int64))
    dist = library.dist[goal_nodes].min(axis=0)
    nodes = np.flatnonzero(dist > 0)
    order = np.lexsort((nodes, dist[nodes]))
    return np.array_split(nodes[order], n_levels)


def phase_goals(library: Library, curriculum_or_bay, stage: int, phase: str, floor: int | None = None,
                recognition: int | None = None, fixed: int | None = None) -> list[tuple]:
    """The goals (goal nodes, bay, delivery point, task stage) of a phase (module doc).

    ``curriculum_or_bay`` is a `Curriculum`, or the central bay's index with ``recognition`` (the
    floor's Recognition delivery point, stage 1) and ``fixed`` (the fixed delivery point, stages 2
    and 3) given."""
    if isinstance(curriculum_or_bay, Curriculum):
        c = curriculum_or_bay
        pc, fixed = c.central_bay, c.fixed_delivery
        recognition = dict(c.recognition_delivery).get(floor)
    else:
        pc = int(curriculum_or_bay)
    if stage == 1:
        if phase == "recognition":
            return [(library.delivery_nodes[recognition], pc, recognition, CARRY)]
        on_floor = [i for i, cell in enumerate(library.delivery) if cell[0] == floor]
        return [(library.delivery_nodes[i], pc, i, CARRY) for i in on_floor]
    if stage == 2:
        bays = [pc] if phase == "recognition" else range(len(library.bays))
        return [(library.bay_nodes[b], b, fixed, TO_BAY) for b in bays]
    return [(library.bay_nodes, pc, fixed, RETURN)]


def level_pool(library: Library, goals: list[tuple], level: int, n_levels: int) -> np.ndarray:
    """int64 (rows, 4): (node, bay, delivery point, task stage) of level ``level`` for each goal."""
    rows = []
    for goal_nodes, p, d, stage in goals:
        part = distance_levels(library, goal_nodes, n_levels)[level]
        rows.append(np.stack([part, np.full_like(part, p), np.full_like(part, d), np.full_like(part, stage)], axis=1))
    return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 4), dtype=np.int64)


def _floor_recognition(library: Library, central: int) -> tuple[tuple[int, int], ...]:
    """train RULES 2 / G2: per floor, the delivery point nearest the central bay (ties by index)."""
    bay = library.bay_nodes[central]
    out = []
    for f in range(library.n_floors):
        idx = [i for i, c in enumerate(library.delivery) if c[0] == f]
        if idx:
            out.append((f, min(idx, key=lambda i: (library.dist[bay, library.delivery_nodes[i]], i))))
    return tuple(out)


def _phase_keys(library: Library, recognition: tuple[tuple[int, int], ...]) -> list[tuple[int, str, int | None]]:
    keys = []
    for f, _ in recognition:
        keys += [(1, "recognition", f), (1, "augmentation", f)]
    return keys + [(2, "recognition", None), (2, "augmentation", None), (3, "augmentation", None)]


# ----------------------------------------------------------------------------------------------
# The two curricula


def table_curriculum(library: Library, fleet_levels=TABLE_FLEET_LEVELS) -> Curriculum:
    """Tables 4 and 5 (module doc); ``fleet_levels`` (robots, books, epochs) replace Table 5's
    (the study's ``--stage4-books authors``)."""
    central = library.central_bay
    recognition = _floor_recognition(library, central)
    phases = tuple(PhasePlan(s, ph, f, TABLE_RECOGNITION_EPOCHS if ph == "recognition" else TABLE_AUGMENTATION_EPOCHS,
                             TABLE_EPSILON_MAX) for s, ph, f in _phase_keys(library, recognition))
    return Curriculum("table", central, recognition, 0, phases, tuple(tuple(v) for v in fleet_levels))


def generated_central_bay(library: Library) -> int:
    """G1: the bay with the least sum of distances to the other bays (ties: to every node, index)."""
    d = library.dist[library.bay_nodes]
    to_bays = d[:, library.bay_nodes].sum(axis=1)
    to_all = d.sum(axis=1)
    return int(min(range(len(library.bays)), key=lambda b: (to_bays[b], to_all[b], b)))


def _eccentricity(library: Library, goal_nodes) -> int:
    """Largest distance (moves) from any node to the nearest of ``goal_nodes``."""
    return int(library.dist[np.atleast_1d(goal_nodes)].min(axis=0).max())


def _pool_distance(library: Library, goals: list[tuple], level: int, n_levels: int) -> int:
    """Sum over the level's pool of each start's distance to its goal, moves."""
    total = 0
    for goal_nodes, _, _, _ in goals:
        part = distance_levels(library, goal_nodes, n_levels)[level]
        total += int(library.dist[np.atleast_1d(goal_nodes)][:, part].min(axis=0).sum())
    return total


def generated_plan(library: Library, goals: list[tuple], stage: int, phase: str, floor: int | None) -> PhasePlan:
    """G3 to G5 for one phase with ``goals`` (`phase_goals`)."""
    spread = max(_eccentricity(library, g[0]) for g in goals)
    n = max(1, math.ceil(spread / LEVEL_SPAN))
    c = RECOGNITION_EPISODES_PER_MOVE if phase == "recognition" else AUGMENTATION_EPISODES_PER_MOVE
    epochs = tuple(int(math.ceil(c * _pool_distance(library, goals, k, n))) for k in range(n))
    eps = tuple(EPSILON_FIRST + (EPSILON_LAST - EPSILON_FIRST) * k / (n - 1) if n > 1 else EPSILON_FIRST
                for k in range(n))
    return PhasePlan(stage, phase, floor, epochs, eps)


def generated_fleet_levels(library: Library) -> tuple[tuple[int, int, int], ...]:
    """G6: (robots, books, epochs) of stage 4 from the bays, the delivery points and the free nodes."""
    nb, nd = len(library.bays), len(library.delivery)
    top = max(2, min(nb - 1, library.n_nodes // NODES_PER_ROBOT))
    sizes = range(2, top + 1)
    total = FLEET_EPOCHS_PER_TASK_STATE * library.n_nodes * nb * nd
    weight = sum(1.0 / r for r in sizes)
    return tuple((r, r + 1, int(math.ceil(total * (1.0 / r) / weight))) for r in sizes)


def generated_curriculum(library: Library) -> Curriculum:
    """A curriculum derived from the layout alone (module doc, G1 to G6)."""
    central = generated_central_bay(library)
    recognition = _floor_recognition(library, central)
    fixed = recognition[0][1]
    phases = []
    for s, ph, f in _phase_keys(library, recognition):
        goals = phase_goals(library, central, s, ph, f, recognition=dict(recognition).get(f), fixed=fixed)
        phases.append(generated_plan(library, goals, s, ph, f))
    return Curriculum("generated", central, recognition, fixed, tuple(phases), generated_fleet_levels(library))


CURRICULA = ("table", "generated")


def make_curriculum(name: str, library: Library, fleet_levels=TABLE_FLEET_LEVELS) -> Curriculum:
    """``"table"`` (`table_curriculum` with ``fleet_levels``) or ``"generated"`` (`generated_curriculum`)."""
    if name == "table":
        return table_curriculum(library, fleet_levels)
    if name == "generated":
        return generated_curriculum(library)
    raise ValueError(f"curriculum must be one of {', '.join(CURRICULA)}, got {name!r}")


def route_report(library: Library, q: np.ndarray) -> dict[str, dict]:
    """Per task stage of the single-robot states (`certificate.single_robot_check`, no robot
    around): ``states``, ``arriving``, ``shortest`` (arriving by a shortest route) and
    ``mean_excess`` (moves beyond the shortest route, over the arriving states)."""
    from .certificate import NO_ARRIVAL, single_robot_check
    from .tasks import STAGE_NAMES

    check = single_robot_check(library, q)
    out = {}
    for st in np.unique(check.rows[:, 3]):
        sel = check.rows[:, 3] == st
        arrive = sel & (check.steps != NO_ARRIVAL)
        out[STAGE_NAMES[int(st)]] = {"states": int(sel.sum()), "arriving": int(arrive.sum()),
                                     "shortest": int((arrive & (check.excess == 0)).sum()),
                                     "mean_excess": float(check.excess[arrive].mean()) if arrive.any() else float("nan")}
    return out


def main(argv=None) -> int:
    """Print both curricula of a library; with ``--tables``, each saved table's single-robot routes
    (`route_report`). ``python -m qlmujoco.fleet.curriculum [--library MAP] [--tables T.npz ...]``."""
    from ..cli import OneLineParser
    from .layout import MapError, load_library
    from .table import load_fleet_q

    ap = OneLineParser(prog="python -m qlmujoco.fleet.curriculum", description=main.__doc__.splitlines()[0])
    ap.add_argument("--library", default="library_2floor", help="library file or shipped name")
    ap.add_argument("--tables", nargs="+", default=[], help="tables saved by the study (tables/seed_NN.npz)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        lib = load_library(args.library)
        tables = [(t, load_fleet_q(t, lib)[0]) for t in args.tables]
    except (MapError, OSError, ValueError) as exc:
        ap.error(str(exc))
    for c in (table_curriculum(lib), generated_curriculum(lib)):
        print(f"{c.name}: central bay {c.central_bay}, recognition {c.recognition_delivery}, fixed delivery "
              f"{c.fixed_delivery}; {c.n_levels} levels, {c.single_robot_epochs:,} episodes in stages 1-3")
        for p in c.phases:
            print(f"  stage {p.stage} {p.phase:12s} floor {p.floor}: epochs {list(p.epochs)}, "
                  f"eps_max {[round(e, 3) for e in p.eps_max]}")
        print(f"  stage 4 (robots, books, epochs before --fleet-scale): {list(c.fleet_levels)}")
    for path, q in tables:
        print(f"{path}: single-robot states arriving / by a shortest route / mean excess moves")
        for stage, r in route_report(lib, q).items():
            print(f"  {stage:7s} {r['arriving']:5d} / {r['shortest']:5d} of {r['states']:5d}  {r['mean_excess']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
