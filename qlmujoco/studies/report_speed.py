"""REPORT.md's section for the speed study (`qlmujoco.studies.speed_study`), one per run: its physics
checks, records, least-energy speeds and answer. Registered as a kind (`qlmujoco.studies.report_kinds`)."""

from __future__ import annotations

from .report_common import fmt, nulls_as_nan
from .report_kinds import NUMBER, OPTIONAL_NUMBER, Run, has_keys, kind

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
                f"Run time of the invocation that wrote it: {fmt(m.get('run_time_s'), 0)} s, "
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
