"""The fleet study's files: ``summary.csv``, ``summary.json``, ``training.json``,
``training_returns.npz`` and its figures (`library_multiagent`)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path as FilePath

import numpy as np

from qlmujoco.cli import RunFiles
from qlmujoco.files import atomic_output, write_text
from qlmujoco.fleet.rules import MAX_FLEET_STEPS

from .common import pyplot, save_figure
from .library_multiagent_methods import DISPLAY, METHODS, MIN_SUCCESSFUL_RUNS, PLAIN_CURVE, TABLE_8
from .library_multiagent_records import AGGREGATED, published_efficiency


SUMMARY_FIELDS = ["method", "robots", "seed", "runs", "success_rate", "successful_runs", "steps_per_robot",
                  "steps_per_robot_all_runs", "total_steps", "total_steps_all_runs", "efficiency",
                  "efficiency_normalized", "makespan", "total_steps_common", "common_runs", "seconds"]


def write_summary(out: FilePath, records: list[dict], meta: dict, files: RunFiles) -> None:
    """``summary.csv`` (6 significant digits) and ``summary.json``: ``{"meta": ..., "records": [...]}``."""
    buf = io.StringIO()
    fields = SUMMARY_FIELDS + [f"{f}_{s}" for f in AGGREGATED for s in ("mean", "min", "max")]
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    for r in records:
        w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in fields})
    files.add(write_text(out / "summary.csv", buf.getvalue()))
    files.add(write_text(out / "summary.json", json.dumps({"meta": meta, "records": records}, indent=1,
                                                          allow_nan=True) + "\n"))


def write_training(out: FilePath, training: dict, meta: dict, files: RunFiles) -> None:
    curves = {}
    slim = {}
    for s, per in training.items():
        slim[str(s)] = {}
        for m, tr in per.items():
            for k, v in tr["returns"].items():
                curves[f"seed{s}/{m}/{k}"] = np.asarray(v)
            slim[str(s)][m] = {k: v for k, v in tr.items() if k != "returns"}
    files.add(write_text(out / "training.json", json.dumps({"meta": meta, "seeds": slim}, indent=1, allow_nan=True) + "\n"))
    with atomic_output(out / "training_returns.npz") as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **curves)
    files.add(out / "training_returns.npz")


def figure_steps(out: FilePath, records: list[dict], seeds: list[int], files: RunFiles) -> None:
    """Success, steps per robot and eq. 3.7's efficiency against the fleet size, every method by
    its label (the mean over the seeds, ours with its min-max band), the published rows dashed;
    success with its 95 % interval as error bars (Wilson's over the runs with one seed, Student's
    t over the seeds with several)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    several = len(seeds) > 1
    present = {r["method"] for r in records}
    methods = list(METHODS) + sorted(present - set(METHODS) - {f"ql_plain_{b}" for b in PLAIN_CURVE})
    for i, method in enumerate(methods):
        if several:
            rows = sorted((r for r in records if "seeds" in r and r["method"] == method), key=lambda r: r["robots"])
            get = lambda r, f: r[f"{f}_mean"]  # noqa: E731
        else:
            rows = sorted((r for r in records if r.get("seed") == seeds[0] and r["method"] == method),
                          key=lambda r: r["robots"])
            get = lambda r, f: r[f]  # noqa: E731
        if not rows:
            continue
        xs = np.array([r["robots"] for r in rows])
        colour, label = f"C{i % 10}", rows[0].get("label", DISPLAY.get(method, method))
        if method != "lower_bound":
            rate = np.array([100 * get(r, "success_rate") for r in rows])
            lo_key, hi_key = (("success_rate_mean_ci_low", "success_rate_mean_ci_high") if several
                              else ("success_ci_low", "success_ci_high"))
            lo = np.array([100 * r.get(lo_key, np.nan) for r in rows], dtype=float)
            hi = np.array([100 * r.get(hi_key, np.nan) for r in rows], dtype=float)
            err = np.vstack([np.clip(rate - lo, 0, None), np.clip(hi - rate, 0, None)])
            axes[0].errorbar(xs, rate, yerr=np.nan_to_num(err), fmt="o-", color=colour, label=label, ms=4, capsize=2)
        if method.startswith("ql_plain"):
            continue  # at the step cap nearly always (left panel): it would flatten the other two
        axes[1].plot(xs, [get(r, "steps_per_robot_all_runs") for r in rows], "o-", color=colour, label=label, ms=4)
        ok = [get(r, "steps_per_robot") for r in rows]
        if method != "lower_bound" and np.isfinite(ok).any():
            axes[1].plot(xs, ok, "x:", color=colour, ms=4)
        axes[2].plot(xs, [get(r, "efficiency_normalized") for r in rows], "o-", color=colour, label=label, ms=4)
        if several and method == "ql_cl_tl":
            for ax, f, k in ((axes[0], "success_rate", 100), (axes[1], "steps_per_robot_all_runs", 1),
                             (axes[2], "efficiency_normalized", 1)):
                ax.fill_between(xs, [k * r[f"{f}_min"] for r in rows], [k * r[f"{f}_max"] for r in rows],
                                color=colour, alpha=0.2, label=f"ours: min to max over {len(seeds)} seeds")
    sizes = list(TABLE_8)
    axes[0].plot(sizes, [v[2] for v in TABLE_8.values()], "k--", label="published (Table 8)")
    axes[1].plot(sizes, [v[0] for v in TABLE_8.values()], "k--", label="published (Table 8)")
    pub = published_efficiency()
    axes[2].plot(list(pub), list(pub.values()), "k--", label="published (eq. 3.7 on Table 8)")
    what = f"mean over {len(seeds)} seeds" if several else f"seed {seeds[0]}"
    band = "t over the seeds" if several else "Wilson"
    axes[0].set(xlabel="robots", ylabel="streams finished (%)",
                title=f"success, 10 books per stream ({what}; bars: 95 % interval, {band})")
    axes[1].set(xlabel="robots", ylabel="steps per robot",
                title=f"steps per robot: o all runs (unfinished robots at the {MAX_FLEET_STEPS}-step cap),\n"
                      f"x successful runs (where at least {MIN_SUCCESSFUL_RUNS} succeeded); plain QL left out")
    axes[2].set(xlabel="robots", ylabel="E_i / max over 1-9 robots",
                title="efficiency, eq. 3.7: success x speed-up / total steps\n(each method against its own one-robot steps)")
    for ax in axes:
        ax.legend(fontsize=6.5)
        ax.grid(alpha=0.3)
    save_figure(fig, out / "steps_and_efficiency.png", files, dpi=120)


STAGE_LABELS = {1: "stage 1: delivery", 2: "stage 2: pick-up", 3: "stage 3: return", 4: "stage 4: fleet"}


def figure_training(out: FilePath, tr: dict, files: RunFiles) -> None:
    """Figure 18 (time per curriculum level) and the training return of every episode, one seed."""
    plt = pyplot()
    levels = sorted(tr["levels"] + tr["repairs"], key=lambda r: (r["stage"], r["phase"] == "repair"))  # as they ran
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.6))
    colours = {s: f"C{s - 1}" for s in STAGE_LABELS}
    for k, lv in enumerate(levels):
        repair = lv["phase"] == "repair"
        ax1.bar(k, lv["seconds"] * 1000, color="0.5" if repair else colours[lv["stage"]],
                label="arrival check: forced starts" if repair else STAGE_LABELS[lv["stage"]])
    labels = [("X" if lv["phase"] == "repair" else lv["phase"][0].upper()) + str(lv["level"]) for lv in levels]
    ax1.set_xticks(range(len(levels)), labels, rotation=90, fontsize=5)
    ax1.set(ylabel="wall time (ms)", yscale="log",
            title="Figure 18: time per curriculum level", xlabel="level: R = Recognition, A = Augmentation, F = fleet "
            "(Table 5), X = arrival-check round;\nnumber = curriculum level, 1 nearest the goal to 6 farthest")
    handles, names = ax1.get_legend_handles_labels()
    uniq = dict(zip(names, handles))
    order = [n for n in list(STAGE_LABELS.values()) + ["arrival check: forced starts"] if n in uniq]
    ax1.legend([uniq[n] for n in order], order, fontsize=7)
    offset = 0
    returns = tr["returns"]
    seen = set()
    for r, lv in zip(returns.values(), levels):
        r = np.asarray(r)
        if r.size:
            k = max(1, r.size // 20)
            smooth = np.convolve(r, np.ones(k) / k, mode="valid")
            repair = lv["phase"] == "repair"
            label = "arrival check: forced starts" if repair else STAGE_LABELS[lv["stage"]]
            ax2.plot(np.arange(offset, offset + smooth.size), smooth, color="0.5" if repair else colours[lv["stage"]],
                     lw=0.7, label=None if label in seen else label)
            seen.add(label)
        offset += r.size
    ax2.set(xlabel="episode (curriculum order)", ylabel="return per robot (moving mean over 5 % of a level)",
            title=f"training return, seed {tr['seed']}")
    handles, names = ax2.get_legend_handles_labels()
    uniq = dict(zip(names, handles))
    ax2.legend([uniq[n] for n in order if n in uniq], [n for n in order if n in uniq], fontsize=7)
    save_figure(fig, out / "training.png", files, dpi=120)


def figure_plain(out: FilePath, training: dict, records: list[dict], files: RunFiles) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for s in sorted(training):
        xs, ys = [], []
        for b in PLAIN_CURVE:
            rec = next((r for r in records if r.get("seed") == s and r["method"] == f"ql_plain_{b}" and r["robots"] == 1),
                       None)
            xs.append(training[s].get(f"ql_plain_{b}", {}).get("episodes", np.nan))
            ys.append(100 * rec["success_rate"] if rec else np.nan)
        ax.plot(xs, ys, "o-", ms=4, label=f"plain Q-learning, seed {s}")
    ax.plot([13_950, 27_900], [85, 93], "ks", label="published (Table 6)")
    ax.set(xlabel="training episodes", ylabel="one-robot streams finished (%)",
           title="plain Q-learning: Table 6's budgets do not reproduce its success here")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "plain_ql.png", files, dpi=120)
