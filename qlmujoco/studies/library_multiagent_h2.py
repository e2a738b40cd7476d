"""H2 at equal budgets: fleet success against every training episode, curriculum + transfer against plain Q-learning.

The dissertation's H2 says curriculum and transfer learning give "quicker convergence" than plain
Q-learning. Table 6 compares them at 13,950 episodes, but the configuration that reaches Table 8
trains far longer (stage 4 ten times Table 5's budget, and the arrival check's repairs). This
study trains, for each seed (``--seeds``, default 0 to 4), a ladder of budgets of each method and
serves the same fresh book streams (``--eval-seed``, default 1000: one set of streams for every
seed and method, drawn apart from the training seeds') with 1, 5 and 9 robots (``--robots``):

* curriculum + transfer (`train.train_curriculum`): Tables 4 and 5's budgets; stage 4 x3 and
  x10; stage 4 x10 with the arrival check (the study's default);
* plain Q-learning (`train.train_plain`, Table 6's baseline: single-robot episodes only);
* plain Q-learning with fleet episodes (`train.train_plain_fleet`: half single-robot, half
  stage 4's multi-robot episodes, no curriculum and no transfer), the stronger baseline at 5
  and 9 robots.

Every episode counts (curriculum levels, stage 4, repairs). Writes ``--out`` (default
``results/library_h2/``): ``summary.json`` (one record per method, budget, seed and fleet size,
with success, its 95 % Wilson interval, steps, livelocks, training episodes and seconds; one
aggregate per method, budget and size with the mean over seeds and its 95 % t interval),
``summary.csv``, ``h2.png`` (success against training episodes, one panel per fleet size, 95 %
bands over the seeds) and ``runs.jsonl`` (the store ``--resume`` continues). Prints, per method,
the smallest budget measured whose mean success at the largest fleet size reaches 94 % (Table 8's
nine-robot rate), and the one whose interval lies above it.

Run: ``python -m experiments.library_h2 [--seeds 0 1 2 3 4] [--runs 100] [--jobs 1]``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import time
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .common import (OneLineParser, add_run_options, check_run_options, count, describe_load, pyplot, save_figure,
                     study_run)
from .library_multiagent_jobs import ProgressBar, job, job_key
from .library_multiagent_methods import method_label
from .library_multiagent_records import fleet_record
from qlmujoco.cli import RunFiles, say
from qlmujoco.files import write_text
from qlmujoco.fleet import train
from qlmujoco.fleet.layout import load_library
from qlmujoco.grid import MapError
from qlmujoco.intervals import clipped, t_interval, wilson_interval
from qlmujoco.store import compute, keep_only

STORE = "runs.jsonl"
TARGET = 0.94
"""Table 8's success with nine robots: the rate each method's budget is measured against."""
FAMILIES = {
    "ql_cl_tl": "curriculum + transfer",
    "ql_plain": "plain QL (single-robot episodes, Table 6)",
    "ql_plain_fleet": "plain QL with fleet episodes",
}
POINTS = (  # (family, budget or None, TrainConfig overrides)
    ("ql_cl_tl", None, {"fleet_scale": 1.0, "certify": False}),
    ("ql_cl_tl", None, {"fleet_scale": 3.0, "certify": False}),
    ("ql_cl_tl", None, {"fleet_scale": 10.0, "certify": False}),
    ("ql_cl_tl", None, {"fleet_scale": 10.0, "certify": True}),
    ("ql_plain", 27_900, {}),
    ("ql_plain_fleet", 27_900, {}),
    ("ql_plain_fleet", 139_500, {}),
)
"""The budget ladder: curriculum + transfer at Tables 4 and 5's budgets, stage 4 x3 and x10,
and the default (x10 with the arrival check: about 240,000 episodes); plain Q-learning at Table
6's second budget (its one-robot curve up to 139,500 episodes is the chapter 3 study's,
``library_multiagent``); plain with fleet episodes at that budget and at 139,500 (where plain
Q-learning reaches 100 % with one robot). `EXTRA_POINTS` reach the default's total; they are
left out of the default ladder for its run time (``--extra`` adds them)."""
EXTRA_POINTS = (
    ("ql_plain", 139_500, {}),
    ("ql_plain_fleet", 250_000, {}),
)


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("library_h2"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=count("--seeds", 0), nargs="+", default=[0, 1, 2, 3, 4],
                    help="training seeds (default 0 1 2 3 4)")
    ap.add_argument("--robots", type=count("--robots"), nargs="+", default=[1, 5, 9], help="fleet sizes (default 1 5 9)")
    ap.add_argument("--runs", type=count("--runs"), default=100, help="book streams per fleet size (default 100)")
    ap.add_argument("--books", type=count("--books"), default=10, help="books per stream (default 10)")
    ap.add_argument("--eval-seed", type=count("--eval-seed", 0), default=1000,
                    help="seed of the evaluation streams, the same for every training seed (default 1000)")
    ap.add_argument("--episode-scale", type=float, default=1.0,
                    help="multiply every budget (default 1; smaller for quick checks)")
    ap.add_argument("--extra", action="store_true",
                    help="add plain QL at 139,500 and plain QL with fleet episodes at 250,000 episodes (EXTRA_POINTS)")
    ap.add_argument("--library", default="library_2floor", help="library map file or shipped name")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / "library_h2", help="output folder")
    add_run_options(ap, f"keep the records in OUT/{STORE}, compute only the others")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.episode_scale) and args.episode_scale > 0):
        ap.error(f"--episode-scale must be a positive number, got {args.episode_scale}")
    args.seeds = list(dict.fromkeys(args.seeds))
    args.robots = sorted(set(args.robots))
    check_run_options(ap, args)
    try:
        args.library_map = load_library(args.library)
    except (MapError, OSError, ValueError) as exc:
        ap.error(f"--library: {exc}")
    if args.robots[-1] > args.library_map.n_nodes:
        ap.error(f"--robots {args.robots[-1]}: {args.library_map.name} has {args.library_map.n_nodes} free cells")
    return args


def point_tasks(args) -> list[dict]:
    """One `library_multiagent_jobs.job` task per budget point and seed, the longest first."""
    lib = args.library_map
    base = {"library_text": lib.to_text(), "library_name": lib.name, "books": args.books, "handover": "ours",
            "eval_seed": args.eval_seed, "kind": "learned", "robots": args.robots, "runs": args.runs}
    out = []
    for family, budget, overrides in POINTS + (EXTRA_POINTS if args.extra else ()):
        config = train.TrainConfig(episode_scale=args.episode_scale, **overrides).to_dict()
        for s in args.seeds:
            method = "ql_cl_tl" if budget is None else f"{family}_{budget}"
            out.append({**base, "method": method, "seed": s, "config": config,
                        **({"budget": budget} if budget is not None else {})})
    return out


def family_of(method: str) -> str:
    return "ql_cl_tl" if method == "ql_cl_tl" else ("ql_plain_fleet" if method.startswith("ql_plain_fleet") else "ql_plain")


def build_records(results: list[dict]) -> list[dict]:
    """Per point, seed and fleet size (`library_multiagent_records.fleet_record` plus the
    point's label, family, training episodes and seconds), then one aggregate per point and size."""
    per = []
    for r in results:
        tr = r["training"]
        label = method_label(r["method"], tr["config"], tr["episodes"])
        for n, runs in r["fleet"].items():
            rec = fleet_record(r["method"], int(n), r["seed"], runs)
            rec.update({"label": label, "family": family_of(r["method"]), "training_episodes": int(tr["episodes"]),
                        "training_seconds": float(tr["total_seconds"])})
            per.append(rec)
    out = list(per)
    for label in dict.fromkeys(r["label"] for r in per):
        for n in sorted({r["robots"] for r in per}):
            rows = [r for r in per if r["label"] == label and r["robots"] == n]
            rates = [r["success_rate"] for r in rows]
            low, high = clipped(t_interval(rates))
            pooled = wilson_interval(sum(r["successful_runs"] for r in rows), sum(r["runs"] for r in rows))
            eps = [r["training_episodes"] for r in rows]
            out.append({"label": label, "family": rows[0]["family"], "method": rows[0]["method"], "robots": n,
                        "seeds": [r["seed"] for r in rows], "runs": sum(r["runs"] for r in rows),
                        "success_rate_mean": float(np.mean(rates)), "success_rate_mean_ci_low": low,
                        "success_rate_mean_ci_high": high, "success_rate_min": float(min(rates)),
                        "success_rate_max": float(max(rates)), "success_pooled_ci_low": pooled[0],
                        "success_pooled_ci_high": pooled[1],
                        "steps_per_robot_all_runs_mean": float(np.mean([r["steps_per_robot_all_runs"] for r in rows])),
                        "livelocks": int(sum(r["livelocks"] or 0 for r in rows)),
                        "training_episodes_mean": float(np.mean(eps)), "training_episodes_min": int(min(eps)),
                        "training_episodes_max": int(max(eps)),
                        "training_seconds_mean": float(np.mean([r["training_seconds"] for r in rows]))})
    return out


def reaching(records: list[dict], n: int, target: float = TARGET) -> dict[str, dict]:
    """Per family, the smallest budget point (by mean training episodes) whose mean success with
    ``n`` robots reaches ``target`` (``mean``) and whose 95 % interval lies above it (``sure``):
    the point's label, mean episodes and seconds; None where no point measured does."""
    out = {}
    for family in FAMILIES:
        rows = sorted((r for r in records if "seeds" in r and r["family"] == family and r["robots"] == n),
                      key=lambda r: r["training_episodes_mean"])
        pick = lambda ok: next(({"label": r["label"], "episodes": r["training_episodes_mean"],  # noqa: E731
                                 "seconds": r["training_seconds_mean"]} for r in rows if ok(r)), None)
        out[family] = {"mean": pick(lambda r: r["success_rate_mean"] >= target),
                       "sure": pick(lambda r: r["success_rate_mean_ci_low"] >= target)}
    return out


def table(records: list[dict], robots: list[int]) -> str:
    agg = [r for r in records if "seeds" in r]
    labels = list(dict.fromkeys(r["label"] for r in agg))
    width = max(len(x) for x in labels)
    head = f"{'method':{width}s} {'episodes (mean, min-max)':>26} {'s':>6}" + "".join(
        f" | {f'{n} robots: success, 95 % CI':>26}" for n in robots)
    lines = [head]
    for label in labels:
        rows = {r["robots"]: r for r in agg if r["label"] == label}
        first = rows[robots[0]]
        eps = (f"{first['training_episodes_mean']:,.0f} ({first['training_episodes_min']:,}-"
               f"{first['training_episodes_max']:,})")
        cells = "".join(f" | {100 * rows[n]['success_rate_mean']:8.1f}% ({100 * rows[n]['success_rate_mean_ci_low']:5.1f}-"
                        f"{100 * rows[n]['success_rate_mean_ci_high']:5.1f})" + " " * 2 for n in robots if n in rows)
        lines.append(f"{label:{width}s} {eps:>26} {first['training_seconds_mean']:6.0f}{cells}")
    return "\n".join(lines)


def figure(out: FilePath, records: list[dict], robots: list[int], seeds: list[int], files: RunFiles) -> None:
    """Success against training episodes, one panel per fleet size: each family's mean over the
    seeds with its 95 % t band, each seed's point faint, Table 8's rate dashed."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(robots), figsize=(5.2 * len(robots), 4.4), squeeze=False)
    for ax, n in zip(axes[0], robots):
        for k, (family, name) in enumerate(FAMILIES.items()):
            agg = sorted((r for r in records if "seeds" in r and r["family"] == family and r["robots"] == n),
                         key=lambda r: r["training_episodes_mean"])
            if not agg:
                continue
            xs = [r["training_episodes_mean"] for r in agg]
            ax.plot(xs, [100 * r["success_rate_mean"] for r in agg], "o-", color=f"C{k}", ms=4, label=name)
            ax.fill_between(xs, [100 * r["success_rate_mean_ci_low"] for r in agg],
                            [100 * r["success_rate_mean_ci_high"] for r in agg], color=f"C{k}", alpha=0.2)
            per = [r for r in records if "seed" in r and r["family"] == family and r["robots"] == n]
            ax.plot([r["training_episodes"] for r in per], [100 * r["success_rate"] for r in per], ".",
                    color=f"C{k}", alpha=0.35, ms=3)
        ax.axhline(100 * TARGET, color="k", ls="--", lw=0.8, label="Table 8, 9 robots: 94 %")
        ax.set(xscale="log", xlabel="training episodes, all counted (curriculum, stage 4, repairs)",
               ylabel="streams finished (%)", ylim=(-3, 103),
               title=f"{n} robot{'s' if n > 1 else ''}: mean over {len(seeds)} seeds, 95 % band (t)")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=7, loc="center left")
    save_figure(fig, out / "h2.png", files, dpi=120)


SUMMARY_FIELDS = ["label", "family", "method", "robots", "seed", "runs", "training_episodes", "training_seconds",
                  "success_rate", "success_ci_low", "success_ci_high", "steps_per_robot", "steps_per_robot_all_runs",
                  "livelocks", "success_rate_mean", "success_rate_mean_ci_low", "success_rate_mean_ci_high",
                  "training_episodes_mean", "training_seconds_mean"]


def write_outputs(out: FilePath, records: list[dict], meta: dict, files: RunFiles) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_FIELDS, extrasaction="ignore")
    w.writeheader()
    for r in records:
        w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in SUMMARY_FIELDS})
    files.add(write_text(out / "summary.csv", buf.getvalue()))
    files.add(write_text(out / "summary.json", json.dumps({"meta": meta, "records": records}, indent=1,
                                                          allow_nan=True) + "\n"))


def main(argv=None) -> dict:
    """The study; exits 2 on a bad option, 130 on Ctrl-C (finished jobs stay for --resume)."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    load_start = describe_load()
    with study_run(args, [STORE]) as files:
        library = args.library_map
        say(f"H2 at equal budgets: {len(POINTS) + (len(EXTRA_POINTS) if args.extra else 0)} budget points x seeds {args.seeds}, {args.runs} fresh streams"
            f" (eval seed {args.eval_seed}) at {args.robots} robots ({load_start})")
        say("preparing the fleet's compiled kernels ...")
        train.warm_up(library)
        job_tasks = point_tasks(args)
        keys = [job_key(t, library) for t in job_tasks]
        results = compute(keys, job_tasks, job, args.out / STORE, resume=args.resume, required=("kind",),
                          backend=args.backend, jobs=args.jobs, address=args.address, progress=ProgressBar(),
                          what="jobs")
        keep_only(args.out / STORE, keys)
        files.add(args.out / STORE)
        records = build_records(results)
        reach = reaching(records, args.robots[-1])
        meta = {"study": "library_h2", "library": library.name, "seeds": args.seeds, "robots": args.robots,
                "runs": args.runs, "books": args.books, "eval_seed": args.eval_seed,
                "episode_scale": args.episode_scale, "target": TARGET, "reaching": reach, "load_at_start": load_start,
                "jobs": args.jobs, "resumed": args.resume, "run_time_s": time.perf_counter() - t_start}
        write_outputs(args.out, records, meta, files)
        figure(args.out, records, args.robots, args.seeds, files)
        print("\nSuccess over the seeds (mean, 95 % t interval over the seeds), every training episode counted:")
        print(table(records, args.robots))
        print(f"\nThe smallest budget measured that reaches {100 * TARGET:.0f} % with {args.robots[-1]} robots:")
        for family, v in reach.items():
            say_mean = (f"{v['mean']['label']}: {v['mean']['episodes']:,.0f} episodes, {v['mean']['seconds']:.0f} s"
                        if v["mean"] else "none of the budgets measured")
            say_sure = (f"{v['sure']['label']}: {v['sure']['episodes']:,.0f} episodes, {v['sure']['seconds']:.0f} s"
                        if v["sure"] else "none of the budgets measured")
            print(f"  {FAMILIES[family]}: mean {say_mean}; whole interval above: {say_sure}")
        files.finish()
        print(f"\nwrote {args.out}/ (summary.json, summary.csv, h2.png); total time "
              f"{time.perf_counter() - t_start:.0f} s ({load_start}, at the end {describe_load()})")
        return {"records": records, "reaching": reach}


if __name__ == "__main__":
    main()
