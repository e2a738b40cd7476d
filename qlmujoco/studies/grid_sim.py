"""Physical execution for the grid experiments' ``--simulate``: every planner's path from a seeded
sample of start poses, driven in MuJoCo through `qlmujoco.runs` (resumable with ``--resume``).

The runs are stored in ``sim_runs.jsonl`` in the experiment's output folder as they finish; an
interrupted ``--simulate`` started again with ``--resume`` drives only the runs not yet there.
"""

from __future__ import annotations

import sys
from pathlib import Path as FilePath

import numpy as np
from tqdm import tqdm

from qlmujoco.planners import PLANNER_NAMES
from qlmujoco.runs import Planning, make_spec, run_specs
from qlmujoco.store import keep_only

SIM_SUMMARY_FIELDS = ("sim_runs", "sim_runs_ok", "sim_success_rate", "sim_time_s", "effort_rad",
                      "mechanical_energy_j", "battery_energy_j", "tracking_rms_m")
SIM_STORE = "sim_runs.jsonl"


def sample_starts(starts: list, n: int | str, seed: int, what: str = "--starts") -> list:
    """A seeded sample of ``n`` of ``starts`` (all of them for ``"all"``), in their original order.
    Asking for more than there are takes all of them and says so on stderr."""
    if n == "all":
        return list(starts)
    if n > len(starts):
        print(f"{what} {n} is more than the {len(starts)} start poses there are: using all {len(starts)}",
              file=sys.stderr)
        return list(starts)
    rng = np.random.default_rng(seed)
    return [starts[i] for i in sorted(rng.choice(len(starts), size=n, replace=False))]


class TqdmProgress:
    """A `run_specs` progress callback drawing a tqdm bar on stderr."""

    def __init__(self, desc: str, what: str = "simulations"):
        self.desc, self.what, self.bar, self.total = desc, what, None, 0

    def __call__(self, done: int, total: int) -> None:
        self.total = total
        if self.bar is None:
            self.bar = tqdm(total=total, desc=f"{self.desc}: {total} {self.what}", file=sys.stderr)
        self.bar.n = done
        self.bar.refresh()
        if done == total:
            self.bar.close()


class SimulationProgress:
    """One tqdm bar over every simulation of a study that runs `run_specs` in phases whose sizes
    are known only when each starts (the paths of a later phase depend on the earlier ones'
    results): ``phase()`` gives each its callback; until a phase starts, its simulations count as
    ``later`` (a bound given up front). tqdm shows the rate in simulations per second and the time
    left at that rate."""

    def __init__(self, later: int = 0, desc: str = "simulations"):
        self.later, self.desc = int(later), desc
        self.totals: list[int] = []
        self.done: list[int] = []
        self.bar = None

    def phase(self):
        k = len(self.totals)
        self.totals.append(-1)
        self.done.append(0)

        def progress(done: int, total: int) -> None:
            if self.totals[k] < 0:  # the phase starts: its size replaces the bound
                self.totals[k] = total
                if k > 0:
                    self.later = 0
            self.done[k] = done
            self._draw()

        return progress

    @property
    def simulations(self) -> int:
        """The simulations driven so far."""
        return sum(self.done)

    def _draw(self) -> None:
        total = sum(max(t, 0) for t in self.totals) + self.later
        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.desc, unit="sim", file=sys.stderr, dynamic_ncols=True)
        self.bar.total = total
        self.bar.n = self.simulations
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def simulate_sample(grid_map, mdp, table, starts, args, schedule: str, planners=PLANNER_NAMES,
                    weights=None) -> list[dict]:
    """Plan from a seeded sample of ``args.starts`` start poses with each of ``planners`` (QL: the
    trained ``table``, a `TrainingResult`; None where QL is not among them) and drive each path;
    one record per (planner, start). ``weights``: the reward weights when there is no ``mdp``."""
    sample = sample_starts(starts, args.starts, args.sim_seed)
    planning = Planning([grid_map])
    weights = weights or mdp.weights
    trained = {} if table is None else {"episodes": table.config.episodes, "seed": table.seed}
    specs = [make_spec(grid_map, name, args.controller, start, weights, schedule=schedule,
                       moves=getattr(args, "moves", 4), **trained)
             for name in planners for start in sample]
    if table is not None:
        planning.add_table(specs[0], table.q)
    store = FilePath(args.out) / SIM_STORE
    records = run_specs(specs, store, planning=planning, resume=args.resume, jobs=args.jobs,
                        progress=TqdmProgress("simulating"))
    keep_only(store, [r["key"] for r in records])  # this run's records, none of an earlier run's
    return records


def mean_sd(values) -> tuple[float, float]:
    """(mean, population sd) of ``values``; NaN for none."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std())


def summarize_sim(rows: list[dict], planner: str) -> dict:
    """The physical columns of ``planner``'s summary record: the success rate over every run and
    means over the successful runs only (``sim_runs_ok`` of ``sim_runs``); NaN when none succeeded."""
    mine = [r for r in rows if r["planner"] == planner]
    ok = [r for r in mine if r["success"]]
    out = {"sim_runs": len(mine), "sim_runs_ok": len(ok),
           "sim_success_rate": len(ok) / len(mine) if mine else float("nan")}
    for key, field in (("sim_time_s", "time_s"), ("effort_rad", "effort_rad"),
                       ("mechanical_energy_j", "mechanical_energy_j"), ("battery_energy_j", "battery_energy_j"),
                       ("tracking_rms_m", "tracking_rms_m")):
        out[key] = mean_sd(r[field] for r in ok)[0]
    return out


def format_sim_table(summary: list[dict], display: dict[str, str]) -> str:
    head = (f"{'Path':<9} {'Runs ok':>9} {'Success %':>9} {'Time (s)':>9} {'Effort (rad)':>12} "
            f"{'Battery (J)':>11} {'Tracking RMS (cm)':>17}")
    lines = [head, "-" * len(head)]
    for r in summary:
        lines.append(f"{display[r['planner']]:<9} {r['sim_runs_ok']:>4}/{r['sim_runs']:<4} "
                     f"{100 * r['sim_success_rate']:>9.1f} {r['sim_time_s']:>9.1f} {r['effort_rad']:>12.0f} "
                     f"{r['battery_energy_j']:>11.1f} {100 * r['tracking_rms_m']:>17.2f}")
    lines.append("Means over the successful runs only (Runs ok of all); success rate over all runs.")
    return "\n".join(lines)
