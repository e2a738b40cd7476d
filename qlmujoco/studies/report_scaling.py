"""REPORT.md's section for the scaling study (`qlmujoco.studies.scaling_study`): its answer, its
fits and every instance. Registered as a kind (`qlmujoco.studies.report_kinds`)."""

from __future__ import annotations

from .report_common import fmt
from .report_kinds import Run, has_keys, kind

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
             f"{meta.get('load_average_start')} at the start; run time {fmt(meta.get('run_time_s'), 0)} s.", "",
             "### The answer", "", summary["answer"], "", "### Fits (log-log exponents, 95 % intervals)", "",
             "| sweep | quantity | exponent | R² | points |", "| --- | --- | --- | --- | --- |"]
    for sweep, block in summary["fits"].items():
        for q, f in block["fits"].items():
            fit = f["power_law"]
            e = fit["exponent"]  # null in the JSON where a fit had too few points
            value = "-" if e["value"] is None else f"{fmt(e['value'])} [{fmt(e['low'])}, {fmt(e['high'])}]"
            lines.append(f"| {sweep} (x = {block['x']}) | {q} | {value} | {fmt(fit['r2'], 3)} | {fit['n']} |")
    lines += ["", "### Every instance", "", ss.format_records(summary["records"])]
    return "\n".join(lines)
