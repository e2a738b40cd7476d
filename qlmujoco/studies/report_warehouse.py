"""REPORT.md's section for the warehouse study (`qlmujoco.studies.warehouse_study`), registered as a kind
(`qlmujoco.studies.report_kinds`)."""

from __future__ import annotations

from .report_kinds import NUMBER, OPTIONAL_NUMBER, Run, kind, study_is

WAREHOUSE_FIELDS = {
    "meta": dict, "meta.problem": str, "meta.action_model": str, "meta.steps": NUMBER, "meta.seeds": NUMBER,
    "meta.time_limit_s": NUMBER, "records": list, "records[]": dict, "aggregates": list, "aggregates[]": dict,
    "aggregates[].method": str, "aggregates[].robots": NUMBER, "aggregates[].throughput_all_runs": dict,
    "aggregates[].upper_bound_throughput": dict, "saturation": list, "saturation[]": dict,
    "saturation[].saturates_at": OPTIONAL_NUMBER,
}


@kind("warehouse study", matches=study_is("warehouse_study"), fields=WAREHOUSE_FIELDS)
def warehouse_sections(runs: list[Run]) -> list[str]:
    """One section per warehouse-study run: the aggregates table and where each method saturates."""
    from .warehouse_study import format_table

    out: list[str] = []
    for run in runs:
        m = run.meta
        out += [run.heading("Warehouse study: lifelong throughput"), "", run.provenance(), "",
                f"Problem `{m['problem']}` ({m.get('assignment')}, reveal {m.get('reveal')}), {m['action_model']} moves, "
                f"{m['steps']} steps, {m['seeds']} seeds, planning limit {m['time_limit_s']:g} s per step. Upper bound: "
                f"{m.get('bound_rule')}. Throughput over every run (a failed run counts 0), 95 % t-intervals over seeds.",
                "", format_table(run.summary["aggregates"]), ""]
        for s in run.summary["saturation"]:
            where = (f"saturates at {s['saturates_at']} robots ({s['throughput_there']:.3f} tasks/step, "
                     f"{100 * s['bound_share_there']:.0f} % of the bound)" if s["saturates_at"] is not None
                     else "still gaining at the largest fleet")
            out.append(f"- {s['method']}: peak {s['peak_throughput']:.3f} tasks/step at {s['peak_robots']} robots; {where}.")
        figs = run.figures(run.folder.parent)
        out += ["", "Figures: " + ", ".join(figs) if figs else "No figures.", ""]
    return out
