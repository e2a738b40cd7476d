"""Table 8 with the hand-made and the generated curriculum side by side, from the folders of
``library_multiagent`` runs (docs/curriculum.md).

``python -m qlmujoco.studies.curriculum_compare DIR [DIR ...]`` reads each ``DIR/summary.json``
and prints, for ours (``ql_cl_tl``), per fleet size: success over every run of every seed with
its Wilson 95 % interval, steps per robot over the successful runs and over all runs (an
unfinished robot at the 500-step cap), against Table 8's published values; then per run folder and
seed the successful runs at each fleet size, the training episodes and seconds, and success pooled
over the fleet sizes 1 to 9.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from qlmujoco.cli import OneLineParser
from qlmujoco.intervals import wilson_interval

from .library_multiagent_methods import TABLE_8


def ours(folder: Path) -> list[dict]:
    """The ``ql_cl_tl`` per-seed records of one run folder (aggregates over seeds left out)."""
    data = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    return [r for r in data["records"] if r.get("method") == "ql_cl_tl" and isinstance(r.get("seed"), int)]


def table(groups: dict[str, list[dict]]) -> str:
    """Per curriculum and fleet size: successes / runs, Wilson 95 %, steps per robot."""
    lines = [f"{'curriculum':10s} {'robots':>6s} {'success':>9s} {'95 % CI':>11s} {'steps/robot':>11s} "
             f"{'all runs':>9s} {'published':>9s} {'steps':>7s}"]
    for name, recs in groups.items():
        for n in sorted({r["robots"] for r in recs}):
            rs = [r for r in recs if r["robots"] == n]
            k, runs = sum(r["successful_runs"] for r in rs), sum(r["runs"] for r in rs)
            lo, hi = wilson_interval(k, runs)
            ok = [r["steps_per_robot"] * r["successful_runs"] for r in rs if r["successful_runs"]]
            steps = sum(ok) / k if k else float("nan")
            all_runs = sum(r["steps_per_robot_all_runs"] * r["runs"] for r in rs) / runs
            pub = TABLE_8.get(n, (float("nan"), float("nan"), float("nan")))
            ci = f"{100 * lo:.1f}-{100 * hi:.1f}"
            lines.append(f"{name:10s} {n:6d} {k:4d}/{runs:<4d} {ci:>11s} {steps:11.2f} "
                         f"{all_runs:9.2f} {pub[2]:8.0f}% {pub[0]:7.2f}")
    return "\n".join(lines)


def training(groups: dict[str, list[dict]]) -> str:
    """Per curriculum and seed: training episodes and seconds; success pooled over 1 to 9 robots."""
    lines = []
    for name, recs in groups.items():
        for s in sorted({r["seed"] for r in recs}):
            rs = [r for r in recs if r["seed"] == s and 1 <= r["robots"] <= 9]
            k, runs = sum(r["successful_runs"] for r in rs), sum(r["runs"] for r in rs)
            lo, hi = wilson_interval(k, runs) if runs else (np.nan, np.nan)
            lines.append(f"{name:10s} seed {s}: {rs[0]['training_episodes']:,} episodes, "
                         f"{rs[0]['training_seconds']:.1f} s; 1-9 robots: {k}/{runs} "
                         f"({100 * lo:.1f}-{100 * hi:.1f} %)")
    return "\n".join(lines)


def per_seed(groups: dict[str, list[dict]]) -> str:
    """Successful runs of each seed at each fleet size (of each seed's runs, 100 by default)."""
    sizes = sorted({r["robots"] for recs in groups.values() for r in recs})
    lines = [f"{'curriculum':10s} {'seed':>4s} " + " ".join(f"{n:>4d}" for n in sizes)]
    for name, recs in groups.items():
        for s in sorted({r["seed"] for r in recs}):
            got = {r["robots"]: r["successful_runs"] for r in recs if r["seed"] == s}
            lines.append(f"{name:10s} {s:4d} " + " ".join(f"{got.get(n, '-'):>4}" for n in sizes))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = OneLineParser(prog="python -m qlmujoco.studies.curriculum_compare", description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path, help="library_multiagent output folders (summary.json)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    groups: dict[str, list[dict]] = {}
    for folder in args.folders:
        try:
            recs = ours(folder)
        except (OSError, ValueError, KeyError) as exc:
            ap.error(f"{folder}: not a library_multiagent run with summary.json ({exc})")
        for r in recs:
            groups.setdefault(r.get("curriculum", "table"), []).append(r)
    print(table(groups))
    print(per_seed(groups))
    print(training(groups))
    return 0


if __name__ == "__main__":
    sys.exit(main())
