"""One report of every result: ``python -m experiments.report [--results DIR]``.

Reads every ``DIR/*/summary.json`` that exists (default ``results/``) and writes ``DIR/REPORT.md``,
one section per run folder, named after the folder and saying which run made it (the command and
start time from the folder's ``manifest.json``), then links to every figure, the machine,
versions, seeds and run times (``timings.json``, written by `run_all`, when present).

This module is the driver: reading the summaries, finding each one's kind, writing REPORT.md, the
command. Each kind of study has its section in a module of its own, in report order (`SECTIONS`):

* `report_grid`: Tables 1, 2 and 3 of the dissertation, published and ours side by side with a
  verdict per number; grid studies of other maps alike; the physical execution columns of the
  runs made with ``--simulate``;
* `report_scaling`: the scaling study's answer, fits and instances (`scaling_study`);
* `report_energy`: the energy study's tables, fits, robustness and sweep (`energy_study`);
* `report_fleet`: Table 8 of chapter 3's fleet study (`library_multiagent`);
* `report_speed`: the speed study's physics checks, records and least-energy speeds (`speed_study`);
* `report_warehouse`: the warehouse study's throughput (`warehouse_study`);
* `report_generic`: any other experiment's summary as its records, last.

They share `report_kinds` (the registry: `Run`, `Kind`, `kind`, `KINDS`, `check_fields`) and
`report_common` (formatting), both below them and below this module, so nothing imports in a circle.

A summary that cannot be read (not UTF-8, not JSON, nested too deeply), that is not an object or a
list of objects, or that is of a known kind but lacks a field its section needs (`Kind.fields`),
is skipped with one line naming the file and what is wrong, on stderr and in the report; so is a
corrupt ``timings.json``. A results folder the report cannot be written to is refused before
anything is read (one line, exit 2).

Adding a section for a new kind of summary (`Kind`, `report_kinds.KINDS`): in a module of its own
(``report_NAME.py``, importing from `report_kinds` and `report_common`, never from this module),
write one function that takes the list of `Run` of that kind (in folder order) and returns the
section's markdown lines, and register it with `kind`, saying which summaries it takes (best:
``study_is("NAME")`` for a summary whose ``meta.study`` is ``"NAME"``) and which fields it reads::

    @kind("my study", matches=study_is("my_study"),
          fields={"meta": dict, "records": list, "records[].robots": int, "records[].success_rate": NUMBER})
    def my_sections(runs: list[Run]) -> list[str]:
        return [line for run in runs for line in (run.heading("My study"), run.provenance(), ...)]

then add the module to `SECTIONS`. Sections appear in `SECTIONS`' order (kinds registered
elsewhere after them, in the order registered); a summary no kind takes falls to the generic
section (tables of its lists of records), which comes last.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
from pathlib import Path as FilePath

from qlmujoco.cli import OneLineParser, refuse, say
from qlmujoco.files import write_text

from . import (commands, report_energy, report_fleet, report_grid, report_kinds, report_scaling, report_speed,
               report_warehouse)
from .report_common import fmt
from .report_generic import GENERIC, mixed_records
# The registry's names, so that a new section can be written against this module as its docstring shows.
from .report_kinds import (NUMBER, OPTIONAL_NUMBER, Kind, Run, check_fields, command_line, has_keys, kind,  # noqa: F401
                           study_is, type_name)

SECTIONS = (report_grid, report_scaling, report_energy, report_fleet, report_speed, report_warehouse)
"""The section modules, in report order; each registers its kinds (`kind`) when imported. The
scaling study's comes before the energy study's: its summaries also hold ``fits``, and the first
kind that matches wins."""
_RANK = {m.__name__: i for i, m in enumerate(SECTIONS)}
report_kinds.KINDS.sort(key=lambda k: _RANK.get(k.write.__module__, len(SECTIONS)))  # whichever was imported first

# ----------------------------------------------------------------------------------------------
# Loading


class ReportError(ValueError):
    """The report cannot be written: the message names the folder or file."""


MAX_SUMMARY_BYTES = 256 * 2**20
"""Largest summary.json read (256 MiB); a larger one is skipped as not a summary."""


def read_json(path: FilePath):
    """The JSON value in ``path``; ValueError with the reason (unreadable, not UTF-8, not JSON,
    nested too deeply, too large) in one line."""
    try:
        if path.stat().st_size > MAX_SUMMARY_BYTES:
            raise ValueError(f"larger than {MAX_SUMMARY_BYTES // 2**20} MiB")
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise ValueError(f"cannot be read ({exc.strerror or exc})") from None
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError("nested too deeply to be a summary") from None
    except ValueError as exc:
        raise ValueError(f"not readable JSON ({exc})") from None


def load_runs(results: FilePath) -> tuple[list[tuple[Kind, Run]], list[str]]:
    """Every ``results/*/summary.json`` with its kind, in folder order, and one line for each that
    was skipped (also said on stderr)."""
    runs, skipped = [], []
    for path in sorted(results.glob("*/summary.json")):
        folder = path.parent
        rel = str(path)
        try:
            summary = read_json(path)
        except ValueError as exc:
            skipped.append(f"{rel}: skipped, {exc}")
            continue
        if not isinstance(summary, (dict, list)):
            skipped.append(f"{rel}: skipped, {type_name(summary)} is not a summary (an object or a list of records)")
            continue
        k = kind_of(summary)
        problem = check_fields(summary, k.fields) if k is not GENERIC else mixed_records(summary)
        if problem:
            skipped.append(f"{rel}: skipped, {problem} ({k.title} summary)")
            continue
        runs.append((k, Run(folder.name, folder, summary, _manifest(folder))))
    for line in skipped:
        say(line)
    return runs, skipped


def kind_of(summary) -> Kind:
    """The first registered kind that takes ``summary``, else the generic one."""
    for k in report_kinds.KINDS:
        try:
            if k.matches(summary):
                return k
        except Exception:  # a predicate meeting an unexpected shape does not match
            continue
    return GENERIC


def _manifest(folder: FilePath) -> dict | None:
    try:
        data = read_json(folder / "manifest.json")
    except ValueError:
        return None
    return data if isinstance(data, dict) else None


def read_timings(path: FilePath) -> tuple[dict, str | None]:
    """``timings.json`` (`run_all`) as ``{experiment: {"seconds", "status", ...}}`` and None, or
    ``{}`` and the one line saying why it was skipped."""
    if not path.exists():
        return {}, None
    try:
        data = read_json(path)
    except ValueError as exc:
        return {}, f"{path}: skipped, {exc}"
    problem = None if isinstance(data, dict) else f"it is {type_name(data)}, not an object"
    for name, entry in data.items() if not problem else ():
        problem = check_fields(entry, {"seconds": OPTIONAL_NUMBER, "status": (str, type(None))}, f"entry {name!r}")
        if problem:
            break
    if problem:
        return {}, f"{path}: skipped, {problem}"
    return data, None


def machine() -> str:
    import mujoco
    import numba
    import numpy

    from qlmujoco import __version__

    return (f"{platform.platform()}, {os.cpu_count()} CPUs; Python {platform.python_version()}, "
            f"qlmujoco {__version__}, numpy {numpy.__version__}, numba {numba.__version__}, mujoco {mujoco.__version__}")


# ----------------------------------------------------------------------------------------------
# The report


def build_report(results: FilePath) -> str:
    """REPORT.md's text for the run folders in ``results``."""
    runs, skipped = load_runs(results)
    timings, timings_problem = read_timings(results / "timings.json")
    if timings_problem:
        say(timings_problem)
        skipped.append(timings_problem)
    sections: list[str] = []
    for k in report_kinds.KINDS + [GENERIC]:
        lines, failed = _sections(k, [run for kk, run in runs if kk is k])
        sections += lines
        skipped += failed
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    failed_files = {line.split(": skipped", 1)[0] for line in skipped}
    names = [run.name for _, run in runs if str(run.folder / "summary.json") not in failed_files]
    out = ["# qlmujoco: every result in one report", "",
           f"Built by `{commands.prog('report')} --results {results}` at {now} from "
           f"{len(names)} summaries: {', '.join(names) or 'none'}.", "",
           f"Report machine: {machine()}.", ""]
    if skipped:
        out += ["Skipped (each named with what is wrong):", ""] + [f"- {line}" for line in skipped] + [""]
    out += sections + ["## Run times", ""]
    if timings:
        out += ["| experiment | wall time (s) | status |", "| --- | --- | --- |"]
        for name, v in timings.items():
            out.append(f"| {name} | {fmt(v.get('seconds'), 0)} | {v.get('status', '')} |")
    elif timings_problem:
        out.append("timings.json could not be used (see Skipped above).")
    else:
        out.append("No timings.json (written by `python -m experiments.all`); the energy study records its own above.")
    return "\n".join(out) + "\n"


_SECTION_ERRORS = (KeyError, TypeError, ValueError, AttributeError, IndexError, ZeroDivisionError)
"""What a section writer meeting a field of an unexpected shape raises."""


def _sections(k: Kind, runs: list[Run]) -> tuple[list[str], list[str]]:
    """(``k.write(runs)``, no skip lines); when it fails on a field the checks did not cover, the
    runs its section cannot read are found one by one and skipped with one line each, and the
    section is written for the others."""
    if not runs:
        return [], []
    try:
        return k.write(runs), []
    except _SECTION_ERRORS:
        pass
    good, skipped = [], []
    for run in runs:
        try:
            k.write([run])
            good.append(run)
        except _SECTION_ERRORS as exc:
            skipped.append(f"{run.folder / 'summary.json'}: skipped, its {k.title} section cannot read it "
                           f"({type(exc).__name__}: {exc})")
            say(skipped[-1])
    return (k.write(good) if good else []), skipped


def check_writable(results: FilePath) -> None:
    """ReportError unless REPORT.md can be written in ``results`` (checked before anything is read)."""
    target = results / "REPORT.md"
    if target.exists() and not target.is_file():
        raise ReportError(f"--results {results}: {target} is not a file")
    probe = results / f".report-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ReportError(f"--results {results}: cannot write REPORT.md there ({exc.strerror or exc})") from None


def main(argv=None) -> FilePath:
    ap = OneLineParser(prog=commands.prog("report"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=FilePath, default=FilePath("results"), help="folder of experiment folders")
    args = ap.parse_args(argv)
    if args.results.exists() and not args.results.is_dir():
        ap.error(f"--results {args.results}: is a file, not a folder (give the folder that holds the experiments' "
                 "folders, e.g. results)")
    if not args.results.is_dir():
        ap.error(f"--results {args.results}: no such folder")
    try:
        check_writable(args.results)
        text = build_report(args.results)
        path = write_text(args.results / "REPORT.md", text)
    except ReportError as exc:
        refuse(str(exc))
    except OSError as exc:
        refuse(f"--results {args.results}: cannot write REPORT.md ({exc.strerror or exc})")
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
