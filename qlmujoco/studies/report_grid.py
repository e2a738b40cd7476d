"""REPORT.md's sections for the grid studies (`qlmujoco.studies.grid_study`): Tables 1, 2 and 3 of
the dissertation with the published values and ours side by side, the comparable columns next to
each other, the counting conventions stated, and a verdict per number (reproduced, within the
published spread, or not, and why); grid studies of other maps alike; the physical execution
columns of the runs made with ``--simulate``. Registered as a kind (`qlmujoco.studies.report_kinds`)."""

from __future__ import annotations

from qlmujoco.report import PUBLISHED, _pm, length_as_published

from .report_common import fmt
from .report_kinds import NUMBER, OPTIONAL_NUMBER, Run, has_keys, kind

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
            f"{_pm(*pub['planning_time_ms']) if pub else '-'} | {fmt(100 * r['success_rate'], 1)} | "
            f"{fmt(100 * pub['success_rate'], 1) if pub else '-'} |")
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
                     f"{fmt(100 * r['sim_success_rate'], 1)} | {fmt(r.get('sim_time_s'), 1)} | "
                     f"{fmt(r.get('effort_rad'), 0)} | {fmt(r.get('battery_energy_j', r.get('energy_j')), 1)} | "
                     f"{fmt(100 * r['tracking_rms_m'] if r.get('tracking_rms_m') is not None else None, 2)} |")
    return "\n".join(lines)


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
             f"{fmt((meta.get('training_time_s') or {}).get('mean'), 3)} s per table.", "", table, ""]
    st = sim_table(run.summary)
    if st:
        lines += [st, ""]
    figs = run.figures(run.folder.parent)
    if figs:
        lines += ["Figures: " + ", ".join(figs), ""]
    return lines, misses
