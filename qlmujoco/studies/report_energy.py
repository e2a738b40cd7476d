"""REPORT.md's section for the energy study (`qlmujoco.studies.energy_study`), one per run: its
tables, fits, robustness and sweep, and its answer. Registered as a kind
(`qlmujoco.studies.report_kinds`); the scaling study's kind is registered before it
(`qlmujoco.studies.report.SECTIONS`), since its summaries also hold ``fits``."""

from __future__ import annotations

from .report_common import fmt, nulls_as_nan
from .report_kinds import NUMBER, OPTIONAL_NUMBER, Run, has_keys, kind

ENERGY_FIELDS = {
    "meta": dict, "meta.maps": list, "meta.controllers": list, "meta.starts": dict, "meta.seed": NUMBER,
    "meta.robustness_controller": str, "meta.robust_starts": dict, "meta.sweep_starts": dict, "meta.runs": NUMBER,
    "meta.means": str, "meta.machine": (dict, type(None)), "meta.energy_planner_calibration": (dict, type(None)),
    "meta.run_time_s": OPTIONAL_NUMBER, "records": list, "records[]": dict, "records[].map": str,
    "records[].planner": str, "records[].controller": str, "fits": dict, "comparisons": dict,
    "robustness": list, "sweep": list,
}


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
        out += [f"Run time of the invocation that wrote it: {fmt(m.get('run_time_s'), 0)} s, "
                f"{m.get('simulations_driven', '?')} simulations driven, on {machine_.get('cpu_count', '?')} "
                f"CPUs ({machine_.get('platform', '?')}).{resumed}", ""]
    return out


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
