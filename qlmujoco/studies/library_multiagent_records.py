"""The fleet study's summary records: per seed, method and fleet size from the jobs' per-run
lists, eq. 3.7's efficiency, the runs every method finished, and the aggregates over seeds
(`library_multiagent`)."""

from __future__ import annotations

import math

import numpy as np

from qlmujoco.intervals import clipped, t_interval, wilson_interval

from .library_multiagent_methods import (COMMON, ESCAPED, LEARNED, METHODS, MIN_SUCCESSFUL_RUNS, PLAIN_CURVE,
                                         PUBLISHED_SIZES, TABLE_8, method_label)


def _mean(values, ok=None) -> float:
    a = np.asarray(values, dtype=float)
    if ok is not None:
        a = a[np.asarray(ok, dtype=bool)]
    return float(a.mean()) if a.size else float("nan")


def _ci(values, ok=None) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    return t_interval(a if ok is None else a[np.asarray(ok, dtype=bool)])


def fleet_record(method: str, n: int, seed: int, runs: dict, seconds: float = float("nan")) -> dict:
    """One summary record from per-run lists (`_runs_record`): success over every run; steps and
    totals over the successful runs (NaN with fewer than `MIN_SUCCESSFUL_RUNS`) and over every run
    (a robot not finished when its run ended counted at the step cap). 95 % intervals: Wilson's
    on the success rate (``success_ci_low``, ``success_ci_high``), Student's t over the runs on
    the means (``<field>_ci_low``, ``_ci_high``). ``livelocks``: runs in which the greedy fleet
    livelocked (`executor.find_livelock`; None where not measured, the planners)."""
    ok = np.asarray(runs["success"], dtype=bool)
    enough = ok.sum() >= min(MIN_SUCCESSFUL_RUNS, ok.size)
    reasons: dict[str, int] = {}
    for f, s in zip(runs["failure"], ok):
        if not s:
            reasons[f] = reasons.get(f, 0) + 1
    return {"method": method, "robots": int(n), "seed": int(seed), "runs": int(ok.size),
            "success_rate": float(ok.mean()) if ok.size else float("nan"), "successful_runs": int(ok.sum()),
            "steps_per_robot": _mean(runs["steps_per_robot"], ok) if enough else float("nan"),
            "steps_per_robot_all_runs": _mean(runs["steps_per_robot_all"]),
            "total_steps": _mean(runs["total_steps"], ok) if enough else float("nan"),
            "total_steps_all_runs": _mean(runs["total_steps_all"]),
            "makespan": _mean(runs["makespan"], ok) if enough else float("nan"),
            "failures": reasons, "seconds": seconds, **_intervals(runs, ok, enough),
            "livelocks": int(np.sum(runs["livelock"])) if "livelock" in runs else None,
            **({"escapes": int(np.sum(runs["escapes"]))} if "escapes" in runs and np.sum(runs["escapes"]) else {})}


def _intervals(runs: dict, ok: np.ndarray, enough: bool) -> dict:
    """The 95 % intervals of `fleet_record`."""
    nan2 = (float("nan"), float("nan"))
    out = dict(zip(("success_ci_low", "success_ci_high"), wilson_interval(int(ok.sum()), int(ok.size))))
    for field, key, over_ok in (("steps_per_robot", "steps_per_robot", True),
                                ("steps_per_robot_all_runs", "steps_per_robot_all", False),
                                ("total_steps", "total_steps", True), ("total_steps_all_runs", "total_steps_all", False)):
        low, high = (_ci(runs[key], ok) if enough else nan2) if over_ok else _ci(runs[key])
        out[f"{field}_ci_low"], out[f"{field}_ci_high"] = low, high
    return out


def build_records(args, results: list[dict]) -> tuple[list[dict], dict]:
    """Per-seed summary records of every method and fleet size, and the training records by seed."""
    per: dict[tuple, dict] = {}
    training: dict = {}
    bounds: dict[tuple, list] = {}
    planned: dict[tuple, list] = {}
    for r in results:
        if r["kind"] == "learned":
            training.setdefault(r["seed"], {})[r["method"]] = r["training"]
            for n, runs in r["fleet"].items():
                per[(r["seed"], r["method"], int(n))] = runs
            for n, runs in r.get("fleet_escape", {}).items():
                per[(r["seed"], ESCAPED, int(n))] = runs
        elif r["kind"] == "planned":
            planned.setdefault((r["seed"], r["method"], r["robots"]), []).append(r)
        else:
            bounds[(r["seed"], r["robots"])] = r["totals"]
    records = []
    for s in args.seeds:
        for n in args.robots:
            rows = []
            for m in LEARNED + (ESCAPED,) + tuple(f"ql_plain_{b}" for b in PLAIN_CURVE if f"ql_plain_{b}" not in LEARNED):
                if (s, m, n) in per:
                    rows.append((fleet_record(m, n, s, per[(s, m, n)]), per[(s, m, n)]))
            for m in planned_names(planned):
                blocks = sorted(planned.get((s, m, n), []), key=lambda b: b["first_run"])
                if blocks:
                    runs = {k: sum((b[k] for b in blocks), []) for k in blocks[0] if isinstance(blocks[0][k], list)}
                    rec = fleet_record(m, n, s, runs, seconds=sum(b["seconds"] for b in blocks))
                    calls = sum(b["cbs_calls"] for b in blocks)
                    rec["cbs_fallback_share"] = sum(b["cbs_fallbacks"] for b in blocks) / calls if calls else None
                    rec["cbs_budget"] = blocks[0].get("cbs_budget")
                    if "planner_steps" in blocks[0]:
                        steps = sum(b["planner_steps"] for b in blocks)
                        rec["planner_fallback_share"] = sum(b["planner_fallbacks"] for b in blocks) / steps if steps else None
                        rec["planner_timeouts"] = int(sum(b["planner_timeouts"] for b in blocks))
                    if "table" in blocks[0]:  # a learned lifelong planner: its table's provenance
                        rec.update(blocks[0]["table"])
                    rows.append((rec, runs))
            if (s, n) in bounds:
                totals = bounds[(s, n)]
                runs = {"success": [True] * len(totals), "steps_per_robot": [t / n for t in totals],
                        "steps_per_robot_all": [t / n for t in totals], "total_steps": totals,
                        "total_steps_all": totals, "makespan": [float("nan")] * len(totals),
                        "failure": [""] * len(totals)}
                rows.append((fleet_record("lower_bound", n, s, runs), runs))
            add_common(rows)
            records += [rec for rec, _ in rows]
    add_efficiency(records)
    for rec in records:
        add_provenance(rec, training.get(rec["seed"], {}), args)
    if len(args.seeds) > 1:
        records += aggregate(records, args.seeds)
    return records, training


def planned_names(planned: dict) -> list[str]:
    """The centralized methods present (``prioritized``, ``cbs``, ``cbs_<budget>``, ...), in a fixed order."""
    names = {m for _, m, _ in planned}
    return sorted(names, key=lambda m: (m != "prioritized", not m.startswith("cbs"),
                                        int(m.split("_")[1]) if m.startswith("cbs_") else 0, m))


def add_provenance(rec: dict, training: dict, args) -> None:
    """``label`` (what ran, `method_label`), ``training_episodes`` and ``training_seconds`` (every
    episode and second of the table's training: curriculum, stage 4, arrival-check repairs; 0 for
    the planners and the bound), ``eval_seed`` (None: the training seed's streams) and
    ``bay_order`` and ``allocation`` (queue or auction, `qlmujoco.fleet.allocation`), ``curriculum``
    (ours: ``table`` or ``generated``, `qlmujoco.fleet.curriculum`; None for the other methods),
    ``lifts`` (teleport or resource, `qlmujoco.fleet.lifts`; with resource ``lift_call_s``,
    ``lift_door_s``, ``lift_travel_s``, ``lift_capacity`` and ``lift_step_s``)."""
    base = rec["method"] if rec["method"] != ESCAPED else "ql_cl_tl"
    tr = training.get(base)
    rec["label"] = method_label(rec["method"], (tr or {}).get("config"), (tr or {}).get("episodes"),
                                rec.get("cbs_budget"))
    rec["training_episodes"] = int(tr["episodes"]) if tr else int(rec.get("training_episodes", 0))
    rec["training_seconds"] = float(tr["total_seconds"]) if tr else float(rec.get("training_seconds", 0.0))
    rec["eval_seed"] = getattr(args, "eval_seed", None)
    rec["bay_order"] = getattr(args, "bay_order", "uniform")
    rec["allocation"] = getattr(args, "allocation", "queue")
    rec["curriculum"] = ((tr or {}).get("curriculum") or {}).get("name", "table") if base == "ql_cl_tl" else None
    if rec["curriculum"] == "generated":
        rec["label"] = rec["label"].replace("ql_cl_tl", "ql_cl_tl (generated curriculum)", 1)
    rec["lifts"] = getattr(args, "lifts", "teleport")
    times = getattr(args, "lift_times", None)
    if times is not None:  # --lifts resource: the lift's times (s), capacity and the grid step (s)
        rec.update({f"lift_{k}": v for k, v in times.to_dict().items()})


def add_common(rows: list[tuple[dict, dict]]) -> None:
    """``total_steps_common``: mean total steps on the runs ours, prioritized and CBS all finished."""
    by = {rec["method"]: runs for rec, runs in rows}
    common_methods = [m for m in COMMON if m in by]
    if not common_methods:
        return
    common = np.logical_and.reduce([np.asarray(by[m]["success"], bool) for m in common_methods])
    for rec, runs in rows:
        rec["common_runs"] = int(common.sum())
        rec["total_steps_common"] = (float(np.asarray(runs["total_steps"], float)[common].mean())
                                     if common.any() and len(runs["total_steps"]) == common.size else float("nan"))


def efficiency(success_rate: float, steps_one: float, steps: float, total: float) -> float:
    """Eq. 3.7, E_i = S_i R_i / N_i: success rate, R_i = steps per robot alone / with i robots,
    N_i the total steps (1/steps)."""
    if not (total > 0 and steps > 0) or not math.isfinite(steps_one):
        return float("nan")
    return success_rate * (steps_one / steps) / total


def add_efficiency(records: list[dict]) -> None:
    """``efficiency`` (eq. 3.7, each method against its own one-robot row of the same seed) and
    ``efficiency_normalized``: divided by the method's maximum over fleet sizes 1 to 9, as Figure 19
    and the published column are; NaN unless all of 1 to 9 were run and have an efficiency (at
    least `MIN_SUCCESSFUL_RUNS` successful runs each), so that the number never depends on which
    fleet sizes a run included or on a maximum over a few of them."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["method"], r.get("seed")), []).append(r)
    for rows in groups.values():
        one = next((r["steps_per_robot"] for r in rows if r["robots"] == 1), float("nan"))
        for r in rows:
            r["efficiency"] = efficiency(r["success_rate"], one, r["steps_per_robot"], r["total_steps"])
        ref = [r["efficiency"] for r in rows if r["robots"] in PUBLISHED_SIZES]
        complete = {r["robots"] for r in rows} >= set(PUBLISHED_SIZES) and bool(np.isfinite(ref).all())
        best = float(np.nanmax(ref)) if complete else float("nan")
        for r in rows:
            r["efficiency_normalized"] = r["efficiency"] / best if complete and best > 0 else float("nan")


AGGREGATED = ("success_rate", "steps_per_robot", "steps_per_robot_all_runs", "total_steps", "total_steps_all_runs",
              "efficiency_normalized")


def aggregate(records: list[dict], seeds: list[int]) -> list[dict]:
    """One record per method and fleet size over the seeds: ``<field>_mean``, ``_min``, ``_max``
    of `AGGREGATED` (NaN values left out), ``seeds`` and ``runs`` (all seeds together)."""
    out = []
    order = {m: i for i, m in enumerate(METHODS)}
    keys = sorted({(r["method"], r["robots"]) for r in records if "seed" in r},
                  key=lambda k: (order.get(k[0], len(order)), k[0], k[1]))
    for m, n in keys:
        rows = [r for r in records if r["method"] == m and r["robots"] == n and "seed" in r]
        rec = {"method": m, "robots": n, "seeds": [r["seed"] for r in rows], "runs": sum(r["runs"] for r in rows)}
        for f in AGGREGATED:
            v = np.array([r[f] for r in rows], dtype=float)
            v = v[np.isfinite(v)]
            rec[f"{f}_mean"], rec[f"{f}_min"], rec[f"{f}_max"] = ((float(v.mean()), float(v.min()), float(v.max()))
                                                                   if v.size else (float("nan"),) * 3)
        add_seed_intervals(rec, rows)
        out.append(rec)
    return out


def add_seed_intervals(rec: dict, rows: list[dict]) -> None:
    """The aggregate's 95 % intervals: Student's t over the seeds on each `AGGREGATED` mean
    (``<field>_mean_ci_low``, ``_high``; rates cut to [0, 1]), which carries the spread between
    training seeds, and Wilson's on the seeds' runs pooled (``success_pooled_ci_low``, ``_high``),
    which does not; and the rows' label and mean training episodes and seconds."""
    for f in AGGREGATED:
        ci = t_interval([r[f] for r in rows])
        rec[f"{f}_mean_ci_low"], rec[f"{f}_mean_ci_high"] = clipped(ci) if f == "success_rate" else ci
    if all("successful_runs" in r and "runs" in r for r in rows):
        rec["success_pooled_ci_low"], rec["success_pooled_ci_high"] = wilson_interval(
            sum(r["successful_runs"] for r in rows), sum(r["runs"] for r in rows))
    if all("label" in r for r in rows):
        rec["label"] = rows[0]["label"]
        rec["training_episodes_mean"] = float(np.mean([r["training_episodes"] for r in rows]))
        rec["training_seconds_mean"] = float(np.mean([r["training_seconds"] for r in rows]))
    if all(r.get("livelocks") is not None for r in rows):
        rec["livelocks"] = int(sum(r["livelocks"] for r in rows))


def published_efficiency() -> dict[int, float]:
    """Eq. 3.7 on Table 8's "Ours" rows, normalised by its maximum over 1 to 9 robots."""
    e = {n: s / 100 * (TABLE_8[1][0] / spr) / tot for n, (spr, tot, s) in TABLE_8.items()}
    top = max(e.values())
    return {n: v / top for n, v in e.items()}
