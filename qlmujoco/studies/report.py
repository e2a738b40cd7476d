"""One report of every result: ``python -m experiments.report [--results DIR]``.

Reads every ``DIR/*/summary.json`` that exists (default ``results/``) and writes ``DIR/REPORT.md``,
one section per run folder, named after the folder and saying which run made it (the command and
start time from the folder's ``manifest.json``):

* Tables 1, 2 and 3 of the dissertation with the published values and ours side by side, the
  comparable columns next to each other, the counting conventions stated, and a verdict per number
  (reproduced, within the published spread, or not, and why); grid studies of other maps alike;
* the physical execution columns of the grid experiments that were run with ``--simulate``;
* the energy study's tables, fits, robustness and sweep (`energy_study`), one section per run;
* the speed study's physics checks, records and least-energy speeds (`speed_study`), one section per run;
* the scaling study's answer, fits and instances (`scaling_study`);
* any other experiment's summary (e.g. ``library_multiagent``) as its records;
* links to every figure, the machine, versions, seeds and run times (``timings.json``, written by
  `run_all`, when present).

A summary that cannot be read (not UTF-8, not JSON, nested too deeply), that is not an object or a
list of objects, or that is of a known kind but lacks a field its section needs (`Kind.fields`),
is skipped with one line naming the file and what is wrong, on stderr and in the report; so is a
corrupt ``timings.json``. A results folder the report cannot be written to is refused before
anything is read (one line, exit 2).

Adding a section for a new kind of summary (`Kind`, `KINDS`): write one function that takes the
list of `Run` of that kind (in folder order) and returns the section's markdown lines, and
register it with `kind`, saying which summaries it takes (best: ``study_is("NAME")`` for a
summary whose ``meta.study`` is ``"NAME"``) and which fields it reads::

    @kind("Fleet study", matches=study_is("library_multiagent"),
          fields={"meta": dict, "records": list, "records[].robots": int, "records[].success_rate": NUMBER})
    def fleet_section(runs: list[Run]) -> list[str]:
        return [line for run in runs for line in (run.heading("Fleet study"), run.provenance(), ...)]

Sections appear in the order their kinds are registered; a summary no kind takes falls to the
generic section (tables of its lists of records), which comes last.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import shlex
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Callable

from . import commands
from qlmujoco.cli import OneLineParser, refuse, say
from qlmujoco.files import write_text
from qlmujoco.report import PUBLISHED, _pm, length_as_published

TABLES = {"cba_library": 1, "lars_map1": 2, "lars_map2": 3}
"""Dissertation table of each map."""
DISPLAY = {"ql": "QL", "dijkstra": "Dijkstra", "astar": "A*", "bfs": "BFS", "optimal": "Optimal",
           "vi_greedy": "VI greedy", "energy": "Energy"}
ROUNDING = 0.005 + 1e-9
"""Half a unit of the published values' last digit: a difference this small is a reproduction."""

CONVENTIONS = """Counting conventions. *Length (moves)* is forward moves x cell size, the convention of the
published QL rows; *length (cells)* counts the cells visited including the start, one cell more,
the convention of the published Dijkstra, A* and BFS rows. *Turns* counts 90-degree units from the
start heading (a reversal is 2); *Turns>1st* leaves out the rotation before the first move, the
convention of all published rows (the QL rows by their own definition; the baseline rows ignored
the start heading). So the comparable pairs are: QL length (moves) and baseline length (cells)
with the published length, and Turns>1st with the published turns. Means ± sd over every free
cell x 4 headings; our QL rows also over the seeds. Planning times come from another machine and
implementation (the published ones in Python on a Ryzen 5 5600G): compare the ratios, not the
values."""

NUMBER = (int, float)
"""A field type of `Kind.fields`: a JSON number (a bool is not one)."""
OPTIONAL_NUMBER = (int, float, type(None))
"""A number or null (missing is allowed too: see `Kind.fields`)."""


# ----------------------------------------------------------------------------------------------
# Runs and their kinds


@dataclass(frozen=True)
class Run:
    """One run folder's summary: ``results/<name>/summary.json`` and the folder's manifest.

    Attributes:
        name: the folder's name (each section is named after it).
        folder: the folder.
        summary: the parsed ``summary.json`` (an object, or a list of objects).
        manifest: the folder's ``manifest.json`` (`qlmujoco.cli.RunFiles`), None when absent or unreadable.
    """

    name: str
    folder: FilePath
    summary: dict | list
    manifest: dict | None

    @property
    def meta(self) -> dict:
        return self.summary.get("meta", {}) if isinstance(self.summary, dict) else {}

    def heading(self, title: str, level: int = 2) -> str:
        """The section's heading: ``title`` and the run folder, e.g. ``## Energy study (run `scratch/`)``."""
        return f"{'#' * level} {title} (run `{self.name}/`)"

    def provenance(self) -> str:
        """Which run wrote the summary: its command and start time, from the folder's manifest."""
        m = self.manifest
        if not m:
            when = _dt.datetime.fromtimestamp((self.folder / "summary.json").stat().st_mtime).strftime("%Y-%m-%dT%H:%M:%S")
            return f"Run folder `{self.name}/`: no readable manifest.json; `summary.json` written {when}."
        state = "complete" if m.get("complete") else "not complete (interrupted or still running)"
        return (f"Run folder `{self.name}/`, made by `{command_line(m.get('command') or [])}`, "
                f"started {m.get('started', '?')}, {state}.")

    def figures(self, results: FilePath) -> list[str]:
        return [f"[{p.name}]({p.relative_to(results).as_posix()})" for p in sorted(self.folder.rglob("*.png"))]


def command_line(argv: list) -> str:
    """A manifest's ``command`` (a ``sys.argv``) as the user would type it."""
    argv = [str(a) for a in argv]
    if not argv:
        return "?"
    first = FilePath(argv[0])
    if first.name == "__main__.py" and first.parent.name == "qlmujoco":
        head = ["qlmujoco"]
    elif first.suffix == ".py" and first.parent.name == "experiments":
        head = ["python", "-m", f"experiments.{first.stem}"]
    else:
        head = [first.name]
    return shlex.join(head + argv[1:])


@dataclass(frozen=True)
class Kind:
    """A kind of summary and the function that writes its sections.

    Attributes:
        title: what the summaries are ("Energy study"), used in skip messages.
        matches: True for a summary of this kind (any JSON value may be passed; an exception
            counts as False).
        fields: what the section reads, checked before it runs: ``"a.b"`` is key ``b`` of the
            object at key ``a``; ``"a[]"`` every item of the list at ``a``, ``"a[].b"`` key ``b``
            of each. Each maps to the allowed type(s); a field whose types include None may be
            missing.
        write: the runs of this kind, in folder order -> the markdown lines of their sections.
    """

    title: str
    matches: Callable[[object], bool]
    fields: dict
    write: Callable[[list[Run]], list[str]]


KINDS: list[Kind] = []
"""The registered kinds, in report order (`kind`)."""


def kind(title: str, matches: Callable[[object], bool], fields: dict | None = None):
    """Register the decorated function as the section writer of summaries that ``matches``."""
    def register(write: Callable[[list[Run]], list[str]]):
        KINDS.append(Kind(title, matches, dict(fields or {}), write))
        return write
    return register


def study_is(name: str) -> Callable[[object], bool]:
    """``matches`` for the summaries whose ``meta.study`` is ``name``."""
    return lambda s: isinstance(s, dict) and isinstance(s.get("meta"), dict) and s["meta"].get("study") == name


def has_keys(*keys: str) -> Callable[[object], bool]:
    """``matches`` for the summary objects that hold every one of ``keys``."""
    return lambda s: isinstance(s, dict) and all(k in s for k in keys)


def check_fields(summary, fields: dict, what: str = "the summary") -> str | None:
    """The first problem of ``summary`` (called ``what``) against ``fields`` (`Kind.fields`), or None."""
    for path, types in fields.items():
        types = types if isinstance(types, tuple) else (types,)
        problem = _check_path(summary, path.replace("[]", ".[]").split("."), types, "", what)
        if problem:
            return problem
    return None


_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null",
               int: "an integer", float: "a number"}


def _type_name(value) -> str:
    """What a JSON value is, in words ("an object", "a number", ...)."""
    return "a number" if type(value) is int else _TYPE_NAMES.get(type(value), type(value).__name__)


def _types_name(types: tuple) -> str:
    """What a field of ``types`` must be, in words ("a number or null")."""
    names = [_TYPE_NAMES.get(t, t.__name__) for t in types if not (t is int and float in types)]
    return " or ".join(dict.fromkeys(names))


def _check_path(value, parts: list[str], types: tuple, where: str, what: str) -> str | None:
    if not parts:
        if isinstance(value, bool) and bool not in types:
            return f"{where} is a boolean"
        if not isinstance(value, types):
            return f"{where} is {_type_name(value)}, not {_types_name(types)}"
        return None
    part, rest = parts[0], parts[1:]
    if part == "[]":
        if not isinstance(value, list):
            return f"{where} is {_type_name(value)}, not a list"
        for i, item in enumerate(value):
            problem = _check_path(item, rest, types, f"{where}[{i}]", what)
            if problem:
                return problem
        return None
    if not isinstance(value, dict):
        return f"{where or what} is {_type_name(value)}, not an object"
    here = f"{where}.{part}" if where else part
    if part not in value:
        return None if type(None) in types else f"{here} is missing"
    return _check_path(value[part], rest, types, here, what)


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
            skipped.append(f"{rel}: skipped, {_type_name(summary)} is not a summary (an object or a list of records)")
            continue
        k = kind_of(summary)
        problem = check_fields(summary, k.fields) if k is not GENERIC else _mixed(summary)
        if problem:
            skipped.append(f"{rel}: skipped, {problem} ({k.title} summary)")
            continue
        runs.append((k, Run(folder.name, folder, summary, _manifest(folder))))
    for line in skipped:
        say(line)
    return runs, skipped


def kind_of(summary) -> Kind:
    """The first registered kind that takes ``summary``, else the generic one."""
    for k in KINDS:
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
    problem = None if isinstance(data, dict) else f"it is {_type_name(data)}, not an object"
    for name, entry in data.items() if not problem else ():
        problem = check_fields(entry, {"seconds": OPTIONAL_NUMBER, "status": (str, type(None))}, f"entry {name!r}")
        if problem:
            break
    if problem:
        return {}, f"{path}: skipped, {problem}"
    return data, None


# ----------------------------------------------------------------------------------------------
# Formatting


def _f(x, digits=2) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def verdict(ours, published) -> str:
    """Reproduced (within the published rounding), within the published sd, or the difference."""
    if ours is None or published is None:
        return "-"
    mean, sd = published
    d = ours - mean
    if abs(d) <= ROUNDING:
        return "reproduced"
    if abs(d) <= sd:
        return f"{d:+.2f}, within 1 sd"
    return f"**{d:+.2f}**"


def grid_table(name: str, summary: dict) -> tuple[str, list[str]]:
    """The Table 1/2/3 block for one grid experiment and the list of differing published numbers."""
    meta, recs = summary.get("meta", {}), summary.get("planners", [])
    map_name = meta.get("map", name)
    cell = 0.5
    if recs and recs[0].get("forward_moves"):
        cell = recs[0]["path_length_m"] / recs[0]["forward_moves"]
    published = PUBLISHED.get(map_name, {})
    lines = [
        "| Path | Length, moves (m) | Length, cells incl. start (m) | **pub. Length (m)** | length vs pub. | "
        "Turns | Turns>1st | **pub. Turns** | turns vs pub. | Time (ms) | pub. Time (ms) | Success % | pub. % |",
        "|" + " --- |" * 13,
    ]
    misses = []
    for r in recs:
        p = r["planner"]
        pub = published.get(p, {})
        if r.get("path_length_m") is not None:
            r = {"path_length_cells_m": r["path_length_m"] + cell, **r}
        cells = r.get("path_length_cells_m")
        lv = verdict(length_as_published(r) if cells is not None else None, pub.get("path_length_m"))
        tv = verdict(r.get("turns_after_first_move"), pub.get("turns"))
        for what, v in (("length", lv), ("turns", tv)):
            if v.startswith("**"):
                misses.append(f"{DISPLAY.get(p, p)} {what} {v.strip('*')}")
        lines.append(
            f"| {DISPLAY.get(p, p)} | {_pm(r.get('path_length_m'), r.get('path_length_m_sd'))} | "
            f"{_pm(cells, r.get('path_length_m_sd'))} | {_pm(*pub['path_length_m']) if pub else '-'} | {lv} | "
            f"{_pm(r.get('turns'), r.get('turns_sd'))} | "
            f"{_pm(r.get('turns_after_first_move'), r.get('turns_after_first_move_sd'))} | "
            f"{_pm(*pub['turns']) if pub else '-'} | {tv} | "
            f"{_pm(r.get('planning_time_ms'), r.get('planning_time_ms_sd'), 4)} | "
            f"{_pm(*pub['planning_time_ms']) if pub else '-'} | {_f(100 * r['success_rate'], 1)} | "
            f"{_f(100 * pub['success_rate'], 1) if pub else '-'} |")
    return "\n".join(lines), misses


def sim_table(summary: dict) -> str:
    recs = [r for r in summary.get("planners", []) if "sim_runs" in r or "sim_starts" in r]
    if not recs:
        return ""
    sim = summary.get("meta", {}).get("simulation", {})
    lines = [f"Physical execution ({sim.get('controller', '?')} controller, {sim.get('starts', '?')} sampled starts, "
             f"seed {sim.get('sample_seed', '?')}; {sim.get('means', '')}):", "",
             "| Path | runs ok | success % | time (s) | effort (rad) | battery (J) | tracking RMS (cm) |",
             "|" + " --- |" * 7]
    for r in recs:
        runs = r.get("sim_runs", r.get("sim_starts"))
        lines.append(f"| {DISPLAY.get(r['planner'], r['planner'])} | {r.get('sim_runs_ok', '?')}/{runs} | "
                     f"{_f(100 * r['sim_success_rate'], 1)} | {_f(r.get('sim_time_s'), 1)} | "
                     f"{_f(r.get('effort_rad'), 0)} | {_f(r.get('battery_energy_j', r.get('energy_j')), 1)} | "
                     f"{_f(100 * r['tracking_rms_m'] if r.get('tracking_rms_m') is not None else None, 2)} |")
    return "\n".join(lines)


def _cell(v) -> str:
    return _f(v, 3) if isinstance(v, float) else str(v)


def machine() -> str:
    import mujoco
    import numba
    import numpy

    from qlmujoco import __version__

    return (f"{platform.platform()}, {os.cpu_count()} CPUs; Python {platform.python_version()}, "
            f"qlmujoco {__version__}, numpy {numpy.__version__}, numba {numba.__version__}, mujoco {mujoco.__version__}")


# ----------------------------------------------------------------------------------------------
# The sections, in report order


GRID_FIELDS = {
    "meta": dict, "meta.map": str, "meta.seeds": (list, type(None)), "planners": list, "planners[]": dict,
    "planners[].planner": str, "planners[].success_rate": NUMBER,
    **{f"planners[].{k}": OPTIONAL_NUMBER for k in (
        "path_length_m", "path_length_m_sd", "path_length_cells_m", "turns", "turns_sd", "turns_after_first_move",
        "turns_after_first_move_sd", "planning_time_ms", "planning_time_ms_sd", "forward_moves", "sim_success_rate",
        "sim_time_s", "effort_rad", "battery_energy_j", "tracking_rms_m")},
}


@kind("grid study", matches=has_keys("planners"), fields=GRID_FIELDS)
def grid_sections(runs: list[Run]) -> list[str]:
    """Tables 1, 2 and 3 (published maps, in table order), then grid studies of other maps."""
    published = sorted((r for r in runs if r.meta["map"] in TABLES), key=lambda r: (TABLES[r.meta["map"]], r.name))
    others = [r for r in runs if r.meta["map"] not in TABLES]
    out: list[str] = []
    misses_all: list[tuple[Run, list[str]]] = []
    if published:
        out += ["## Tables 1, 2 and 3: published and ours", "", CONVENTIONS, ""]
        for run in published:
            table_no = TABLES[run.meta["map"]]
            block, misses = _grid_block(run, f"Table {table_no}: {run.meta['map']}")
            misses_all.append((run, misses))
            out += block
        out += ["### Which published numbers we reproduce", ""]
        for run, misses in misses_all:
            out.append(f"- Table {TABLES[run.meta['map']]} ({run.meta['map']}, run `{run.name}/`): "
                       + ("every length and turn count within the published rounding or spread." if not misses else
                          "outside the published spread: " + "; ".join(misses) + "."))
        out += ["", "Why some do not: the QL rows depend on the training run (the published seeds and "
                "implementation are not ours; our table is the mean over our seeds), and the published baseline "
                "rows depend on a tie rule between equally near targets and on the counting convention, which the "
                "paper does not state. Planning times are never comparable across machines; the exact optimum has "
                "no published row.", ""]
    if others:
        out += ["## Grid studies of other maps (no published table)", ""]
        for run in others:
            out += _grid_block(run, f"Grid study: {run.meta['map']}")[0]
    return out


def _grid_block(run: Run, title: str) -> tuple[list[str], list[str]]:
    meta = run.meta
    seeds = meta.get("seeds") or []
    table, misses = grid_table(run.name, run.summary)
    lines = [run.heading(title, level=3), "", run.provenance(), "",
             f"Schedule {meta.get('schedule', '?')}, reward {meta.get('reward_weights', '?')}, "
             f"{len(seeds)} QL seeds {seeds[:3]}{'...' if len(seeds) > 3 else ''}, "
             f"{meta.get('start_poses', '?')} start poses; training "
             f"{_f((meta.get('training_time_s') or {}).get('mean'), 3)} s per table.", "", table, ""]
    st = sim_table(run.summary)
    if st:
        lines += [st, ""]
    figs = run.figures(run.folder.parent)
    if figs:
        lines += ["Figures: " + ", ".join(figs), ""]
    return lines, misses


ENERGY_FIELDS = {
    "meta": dict, "meta.maps": list, "meta.controllers": list, "meta.starts": dict, "meta.seed": NUMBER,
    "meta.robustness_controller": str, "meta.robust_starts": dict, "meta.sweep_starts": dict, "meta.runs": NUMBER,
    "meta.means": str, "meta.machine": (dict, type(None)), "meta.energy_planner_calibration": (dict, type(None)),
    "meta.run_time_s": OPTIONAL_NUMBER, "records": list, "records[]": dict, "records[].map": str,
    "records[].planner": str, "records[].controller": str, "fits": dict, "comparisons": dict,
    "robustness": list, "sweep": list,
}


SCALING_FIELDS = {"meta": dict, "meta.seeds": int, "meta.sizes": list, "meta.targets": list, "meta.many": list,
                  "meta.target_map": int, "meta.max_episodes": int, "answer": str, "fits": dict, "records": list,
                  "records[]": dict}


# Registered before the energy study's kind: its summaries also hold "fits", and the first kind that matches wins.
@kind("scaling study", matches=has_keys("breaking_point", "fits", "records"), fields=SCALING_FIELDS)
def scaling_sections(runs: list[Run]) -> list[str]:
    """The scaling study (`experiments.scaling_study`): its answer, its fits and every instance."""
    out: list[str] = []
    for run in runs:
        out += [run.heading("How far tabular QL scales"), "", run.provenance(), "", scaling_section(run.summary), ""]
        figs = run.figures(run.folder.parent)
        out += ["Figures: " + ", ".join(figs) if figs else "No figures.", ""]
    return out


def scaling_section(summary: dict) -> str:
    """The body of one scaling study's section."""
    from . import scaling_study as ss

    meta = summary["meta"]
    lines = [f"Warehouse layouts, {meta['seeds']} seeds per point; sizes {meta['sizes']} (4 targets), targets "
             f"{meta['targets']} and {meta['many']} on a {meta['target_map']} x {meta['target_map']} map; a budget of "
             f"{meta['max_episodes']:,} episodes; {meta.get('jobs')} workers, load average "
             f"{meta.get('load_average_start')} at the start; run time {_f(meta.get('run_time_s'), 0)} s.", "",
             "### The answer", "", summary["answer"], "", "### Fits (log-log exponents, 95 % intervals)", "",
             "| sweep | quantity | exponent | R² | points |", "| --- | --- | --- | --- | --- |"]
    for sweep, block in summary["fits"].items():
        for q, f in block["fits"].items():
            fit = f["power_law"]
            e = fit["exponent"]  # null in the JSON where a fit had too few points
            value = "-" if e["value"] is None else f"{_f(e['value'])} [{_f(e['low'])}, {_f(e['high'])}]"
            lines.append(f"| {sweep} (x = {block['x']}) | {q} | {value} | {_f(fit['r2'], 3)} | {fit['n']} |")
    lines += ["", "### Every instance", "", ss.format_records(summary["records"])]
    return "\n".join(lines)


@kind("energy study", matches=has_keys("fits"), fields=ENERGY_FIELDS)
def energy_sections(runs: list[Run]) -> list[str]:
    """One section per energy-study run (a scratch run is a section of its own, named after its folder)."""
    out: list[str] = []
    for run in runs:
        out += [run.heading("Energy study"), "", run.provenance(), "", energy_section(run.summary), ""]
        figs = run.figures(run.folder.parent)
        out += ["Figures: " + ", ".join(figs) if figs else "No figures.", ""]
        m = run.meta
        machine_ = m.get("machine") or {}
        resumed = " It resumed from runs on disk: its time does not include theirs." if m.get("resumed") else ""
        out += [f"Run time of the invocation that wrote it: {_f(m.get('run_time_s'), 0)} s, "
                f"{m.get('simulations_driven', '?')} simulations driven, on {machine_.get('cpu_count', '?')} "
                f"CPUs ({machine_.get('platform', '?')}).{resumed}", ""]
    return out


def nulls_as_nan(value):
    """``value`` with every null (None) inside it a NaN: `qlmujoco.report.write_json` writes NaN
    and inf as null, and the tables' formatters take NaN for "no value"."""
    if value is None:
        return math.nan
    if isinstance(value, dict):
        return {k: nulls_as_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [nulls_as_nan(v) for v in value]
    return value


def energy_section(summary: dict) -> str:
    """The body of one energy study's section."""
    from . import energy_study as es

    summary = {k: nulls_as_nan(v) if k in ("records", "fits", "comparisons", "robustness", "sweep") else v
               for k, v in summary.items()}
    meta = summary["meta"]
    parts = [
        f"Maps {', '.join(meta['maps'])}; controllers {', '.join(meta['controllers'])}; starts per map "
        f"{meta['starts']} (seed {meta['seed']}); robustness and sweep with {meta['robustness_controller']} on "
        f"{meta['robust_starts']} and {meta['sweep_starts']} starts; {meta['runs']} runs "
        f"(identical paths are driven once). {meta['means']}.",
        "", "### Per map, planner and controller (mean ± sd)", "", es.format_records(summary["records"]),
        "", "### Fits: quantity = a x length + b x turns + c (least squares, 95 % t intervals)", "",
        es.format_fits(summary["fits"]),
        "", "### Battery energy by kind of turn: in place (b_p) and corners (b_c)", "",
        es.format_fits_by_kind(summary["fits"]),
        "", "### Turning share, correlations, and where QL needs less battery energy", "",
        "Turning share: b x mean turns / mean battery energy. 'QL < X': share of starts, among those where both "
        "succeeded, on which QL needs less battery energy than X (in brackets: exactly the same, i.e. the same path).",
        "", es.format_comparisons(summary["comparisons"]),
    ]
    cal = meta.get("energy_planner_calibration") or {}
    if cal:
        parts += ["", "The `energy` planner's costs (exact optimum of the battery fit): " + "; ".join(
            f"{n} {c}: {v.get('forward_cost_j_per_cell', float('nan')):.3g} J per cell, "
            f"{v.get('turn_cost_j_per_turn', float('nan')):.3g} J per turn" for n, per_c in cal.items()
            for c, v in per_c.items()) + "."]
    if summary["robustness"]:
        parts += ["", "### Robustness: ranking by battery energy with each uncertain parameter halved and doubled",
                  "", es.format_robustness(summary["robustness"])]
    if summary["sweep"]:
        parts += ["", "### Turn-penalty sweep", "", es.format_sweep(summary["sweep"])]
    parts += ["", "### The answer", "", es.answer(summary)]
    return "\n".join(parts)


FLEET_FIELDS = {
    "meta": dict, "meta.study": str, "meta.seeds": list, "meta.runs": NUMBER, "meta.books": NUMBER,
    "meta.handover": (str, type(None)), "meta.certificate": (dict, type(None)), "records": list, "records[]": dict,
    "records[].method": str, "records[].robots": NUMBER,
    **{f"records[].{k}": OPTIONAL_NUMBER for k in (
        "seed", "success_rate", "steps_per_robot", "steps_per_robot_all_runs", "total_steps", "efficiency_normalized",
        "success_rate_mean", "success_rate_min", "success_rate_max", "steps_per_robot_mean",
        "steps_per_robot_all_runs_mean", "total_steps_mean", "efficiency_normalized_mean")},
}


@kind("fleet study", matches=study_is("library_multiagent"), fields=FLEET_FIELDS)
def fleet_sections(runs: list[Run]) -> list[str]:
    """Table 8 of each fleet run (`library_multiagent`), the published values beside ours."""
    out: list[str] = []
    for run in runs:
        out += [run.heading("Table 8: the fleet in the two-floor library"), "", run.provenance(), "",
                fleet_table(run.summary), ""]
        figs = run.figures(run.folder.parent)
        if figs:
            out += ["Figures: " + ", ".join(figs), ""]
    return out


def _pct(v) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.0f}"


def fleet_table(summary: dict) -> str:
    """Table 8 with the published "Ours" and QL rows beside ours: success over every run with its
    95 % interval (Wilson's over the runs with one seed, Student's t over the seeds with several;
    mean, min and max over the seeds then), steps per robot over the successful runs and over
    every run, total steps, eq. 3.7's normalised efficiency, and the centralized planners' success
    and totals; every method by its label (what ran), and a verdict per published success rate
    against the interval: above it, within it, or below it (by how many points)."""
    from .library_multiagent import TABLE_8, TABLE_8_QL, published_efficiency

    meta, records = summary["meta"], summary["records"]
    seeds = meta["seeds"]
    note = "" if meta.get("library") == "library_2floor" else f" Library `{meta.get('library')}`: no published values."
    several = len(seeds) > 1
    if several:
        rows = {(r["method"], r["robots"]): r for r in records if "seeds" in r}
        get = lambda r, f: r.get(f"{f}_mean")  # noqa: E731
        ci = ("success_rate_mean_ci_low", "success_rate_mean_ci_high")
    else:
        rows = {(r["method"], r["robots"]): r for r in records if r.get("seed") == seeds[0]}
        get = lambda r, f: r.get(f)  # noqa: E731
        ci = ("success_ci_low", "success_ci_high")
    pub_e = published_efficiency()
    published = meta.get("library") == "library_2floor"  # Table 8 is of the dissertation's library only
    spread = " (min-max)" if several else ""
    streams = (f"fresh streams of evaluation seed {meta['eval_seed']}" if meta.get("eval_seed") is not None
               else "each seed's own streams")
    lines = [f"Seeds {seeds} ({'mean over them' if several else 'one seed'}), {meta['runs']} streams of "
             f"{meta['books']} books per fleet size and seed ({streams}), hand-over rule "
             f"`{meta.get('handover') or 'ours'}`. Success over every run with its 95 % interval "
             f"({'t over the seeds' if several else 'Wilson'}); steps and totals over the successful runs ('-' with "
             "fewer than 10), and steps over every run with an unfinished robot counted at the 500-step cap." + note, "",
             f"| robots | method | success %{spread} | 95 % interval | **pub. success %** | pub. vs interval | "
             "steps/robot | all runs | **pub. steps** | total | **pub. total** | E norm | **pub. E norm** |",
             "|" + " --- |" * 13]
    sizes = sorted({n for _, n in rows})
    methods = ["ql_cl_tl", "ql_cl_tl_escape", "ql_plain_13950", "ql_plain_27900", "prioritized", "cbs"] + sorted(
        {m for m, _ in rows if m.startswith("cbs_")})
    for n in sizes:
        for method in methods:
            r = rows.get((method, n))
            if r is None or (method.startswith("ql_plain") and n != 1):
                continue
            pub = (TABLE_8.get(n) if method == "ql_cl_tl" else TABLE_8_QL.get(method) if n == 1 else None
                   ) if published else None
            rate = get(r, "success_rate")
            rng = (f" ({_pct(r.get('success_rate_min'))}-{_pct(r.get('success_rate_max'))})" if several else "")
            low, high = r.get(ci[0]), r.get(ci[1])
            interval = f"{_pct(low)}-{_pct(high)}" if low is not None and high is not None else "-"
            verdict = _fleet_verdict(pub[2] if pub else None, low, high)
            e_pub = _f(pub_e.get(n)) if method == "ql_cl_tl" and pub else "-"
            lines.append(f"| {n} | {r.get('label', method)} | {_pct(rate)}{rng} | {interval} | "
                         f"{_f(pub[2], 0) if pub else '-'} | {verdict} | "
                         f"{_f(get(r, 'steps_per_robot'))} | {_f(get(r, 'steps_per_robot_all_runs'))} | "
                         f"{_f(pub[0]) if pub else '-'} | {_f(get(r, 'total_steps'))} | {_f(pub[1]) if pub else '-'} | "
                         f"{_f(get(r, 'efficiency_normalized'))} | {e_pub} |")
    cert = meta.get("certificate") or {}
    if any(cert.values()):
        lines += ["", "Arrival check at the end of training (states and two-robot encounters whose greedy "
                  "policy never arrives): " + "; ".join(
                      f"seed {s}: {c.get('total')} single-robot states, {c.get('encounters')} encounters"
                      for s, c in cert.items() if c) + "."]
    return "\n".join(lines)


def _fleet_verdict(published: float | None, low: float | None, high: float | None) -> str:
    """Where a published success rate (%) lies against our 95 % interval (rates 0 to 1): ``within``,
    ``above ours by N points`` (the published rate exceeds our interval: not reached) or ``below
    ours by N points`` (we exceed it); ``-`` without both."""
    if published is None or low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return "-"
    if published > 100 * high + 1e-9:
        return f"**above ours by {published - 100 * high:.1f} points**"
    if published < 100 * low - 1e-9:
        return f"below ours by {100 * low - published:.1f} points"
    return "within"


SPEED_FIELDS = {
    "meta": dict, "meta.maps": list, "meta.controllers": list, "meta.speeds": list, "meta.starts": dict,
    "meta.seed": NUMBER, "meta.planners": list, "meta.gain_rule": str, "meta.accuracy_constraint": str,
    "meta.means": str, "meta.run_time_s": OPTIONAL_NUMBER, "records": list, "records[]": dict, "best": list,
    "best[]": dict, "power_curve": list, "physics": dict, "physics.timestep": list, "pareto": list,
    "turn_cell": list, "ranking": list,
}


@kind("speed study", matches=has_keys("power_curve", "best"), fields=SPEED_FIELDS)
def speed_sections(runs: list[Run]) -> list[str]:
    """One section per speed-study run (`qlmujoco.studies.speed_study`)."""
    out: list[str] = []
    for run in runs:
        figs = run.figures(run.folder.parent)
        m = run.meta
        resumed = " It resumed from runs on disk: its time does not include theirs." if m.get("resumed") else ""
        out += [run.heading("Speed study"), "", run.provenance(), "", speed_section(run.summary), "",
                "Figures: " + ", ".join(figs) if figs else "No figures.", "",
                f"Run time of the invocation that wrote it: {_f(m.get('run_time_s'), 0)} s, "
                f"{m.get('simulations_driven', '?')} simulations driven.{resumed}", ""]
    return out


def speed_section(summary: dict) -> str:
    """The body of one speed study's section: physics checks, records, the least-energy speeds,
    the answer."""
    from . import speed_study as ss

    summary = {k: nulls_as_nan(v) if k != "meta" else v for k, v in summary.items()}
    meta = summary["meta"]
    physics = summary["physics"]
    parts = [
        f"Maps {', '.join(meta['maps'])}; controllers {', '.join(meta['controllers'])}; speeds "
        f"{', '.join(f'{v:g}' for v in meta['speeds'])} m/s; starts per map {meta['starts']} (seed {meta['seed']}) x "
        f"{len(meta['planners'])} planners; gains: {meta['gain_rule']}; accuracy constraint: "
        f"{meta['accuracy_constraint']}. {meta['means']}.",
        "", "### Physics first: straight-line motion power against the published P3-DX measurement", "",
        ss.format_power_curve(summary["power_curve"]),
        "", f"### The {meta.get('tour_map', 'lars_map1')} tour with 10 ms and 1.25 ms steps", "",
        ss.format_physics(physics["timestep"]),
        "", "### The fastest speed with the heading-gain limit halved and doubled", "",
        ss.format_heading_gain(physics.get("heading_gain", [])),
        "", "### Per map, controller and speed", "", ss.format_records(summary["records"]),
        "", "### Least battery energy within the accuracy constraint (electronics x1, x0.5, x2)", "",
        ss.format_best(summary["best"] + summary.get("electronics", [])),
        "", "### The answer", "", ss.answer(summary),
    ]
    return "\n".join(parts)


def generic_section(summary) -> str:
    """Any other summary (an object or a list of records): a table of each list of records in it,
    its columns the scalar fields of its records (the first 12, in order of appearance)."""
    lines = []
    items = summary.items() if isinstance(summary, dict) else [("records", summary)]
    for key, value in items:
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            fields = list(dict.fromkeys(k for rec in value for k, v in rec.items() if not isinstance(v, (dict, list))))
            fields = fields[:12]
            lines += [f"`{key}`:", "", "| " + " | ".join(fields) + " |", "|" + " --- |" * len(fields)]
            for rec in value:
                lines.append("| " + " | ".join(_cell(rec.get(k, "")) for k in fields) + " |")
            lines.append("")
    return "\n".join(lines) or "(no records)"


def _generic_sections(runs: list[Run]) -> list[str]:
    out: list[str] = []
    for run in runs:
        out += [run.heading("Other results"), "", run.provenance(), "", generic_section(run.summary), ""]
        figs = run.figures(run.folder.parent)
        if figs:
            out += ["Figures: " + ", ".join(figs), ""]
    return out


GENERIC = Kind("records", matches=lambda s: True, fields={}, write=_generic_sections)
"""The section of a summary no registered kind takes; its lists must hold objects only (`_mixed`)."""


def _mixed(summary) -> str | None:
    """The first list of records in a generic summary that mixes objects with other values."""
    items = summary.items() if isinstance(summary, dict) else [("records", summary)]
    for key, value in items:
        if isinstance(value, list) and any(isinstance(v, dict) for v in value):
            for i, v in enumerate(value):
                if not isinstance(v, dict):
                    return f"{key}[{i}] is {_type_name(v)} among records (objects)"
    if isinstance(summary, list) and summary and not any(isinstance(v, dict) for v in summary):
        return "a list of records holds no object"
    return None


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
    for k in KINDS + [GENERIC]:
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
            out.append(f"| {name} | {_f(v.get('seconds'), 0)} | {v.get('status', '')} |")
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


from . import report_warehouse  # noqa: E402,F401  (registers the warehouse study's kind)

if __name__ == "__main__":
    main()
