"""Every experiment with its defaults, then the report: ``python -m experiments.all``.

Runs, each as its own process (``python -m qlmujoco <name> --out RESULTS/<name>``): the grid
studies ``lars_map1`` (Table 2), ``lars_map2`` (Table 3) and ``cba_library`` (Table 1), the
``energy_study`` (chapter 4), the ``speed_study`` (section 4.4) and ``library_multiagent`` (chapter 3);
then the report over RESULTS. An experiment that fails is recorded with its exit code
and the others go on. Wall times go to ``RESULTS/timings.json`` (the report shows them).

Options: ``--results DIR`` (default ``results/``), ``--only NAME ...`` to run some of them,
``--set NAME="ARGS"`` (repeatable) to give one experiment other arguments, e.g.
``--set energy_study="--starts 4"``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path as FilePath

from . import commands
from qlmujoco.cli import OneLineParser
from qlmujoco.files import write_text

from .report import read_timings

EXPERIMENTS = ("lars_map1", "lars_map2", "cba_library", "energy_study", "speed_study", "library_multiagent")


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("all"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=FilePath, default=FilePath("results"), help="output folder (default results/)")
    ap.add_argument("--only", nargs="+", choices=EXPERIMENTS, default=list(EXPERIMENTS), metavar="NAME",
                    help=f"experiments to run, from {' '.join(EXPERIMENTS)} (default: all)")
    ap.add_argument("--set", action="append", default=[], metavar='NAME="ARGS"',
                    help="extra arguments for one experiment (repeatable)")
    args = ap.parse_args(argv)
    extra = {}
    for item in args.set:
        name, sep, rest = item.partition("=")
        if not sep or name not in EXPERIMENTS:
            ap.error(f"--set {item!r}: expected NAME=ARGS with NAME one of {', '.join(EXPERIMENTS)}")
        extra[name] = shlex.split(rest)
    args.extra = extra
    return args


def run_one(name: str, results: FilePath, extra: list[str]) -> dict:
    """Run command ``name`` (`commands.COMMANDS`) in its own process; returns ``{"seconds", "status", "command"}``."""
    cmd = [sys.executable, "-m", "qlmujoco", name, "--out", str(results / name), *extra]
    print(f"== {name}: {shlex.join(cmd[2:])}", flush=True)
    t0 = time.perf_counter()
    rc = subprocess.call(cmd)
    seconds = time.perf_counter() - t0
    status = "ok" if rc == 0 else f"failed (exit {rc})"
    print(f"== {name}: {status} in {seconds:.0f} s", flush=True)
    return {"seconds": seconds, "status": status, "command": shlex.join(["python", *cmd[1:]])}


def main(argv=None) -> int:
    args = parse_args(argv)
    args.results.mkdir(parents=True, exist_ok=True)
    timings_path = args.results / "timings.json"
    timings, problem = read_timings(timings_path)
    if problem:  # a corrupt timings.json: started afresh (it is rewritten below)
        print(f"{problem}; starting a new one", flush=True)
    t0 = time.perf_counter()
    failed = []
    for name in args.only:
        timings[name] = run_one(name, args.results, args.extra.get(name, []))
        if timings[name]["status"].startswith("failed"):
            failed.append(name)
        write_text(timings_path, json.dumps(timings, indent=2) + "\n")
    timings["all (experiments)"] = {"seconds": time.perf_counter() - t0, "status": "failed: " + ", ".join(failed)
                                    if failed else "ok", "command": "python -m experiments.all"}
    write_text(timings_path, json.dumps(timings, indent=2) + "\n")
    from .report import main as report

    report(["--results", str(args.results)])
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
