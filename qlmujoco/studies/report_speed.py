"""REPORT.md's section for the speed study (`qlmujoco.studies.speed_study`), one per run: its physics
checks, records, least-energy speeds (with no accuracy limit and within the named one) and answer.
Registered as a kind (`qlmujoco.studies.report_kinds`)."""

from __future__ import annotations

from .report_common import fmt, nulls_as_nan
from .report_kinds import NUMBER, OPTIONAL_NUMBER, Run, has_keys, kind

SPEED_FIELDS = {
    "meta": dict, "meta.maps": list, "meta.controllers": list, "meta.speeds": list, "meta.starts": dict,
    "meta.seed": NUMBER, "meta.planners": list, "meta.gain_rule": str, "meta.accuracy_constraint": str,
    "meta.means": str, "meta.run_time_s": OPTIONAL_NUMBER, "records": list, "records[]": dict, "best": list,
    "best[]": dict, "power_curve": list, "physics": dict, "physics.timestep": list, "pareto": list,
    "turn_cell": list, "ranking": list, "records[].map": str, "records[].controller": str,
    "records[].speed_m_s": NUMBER, "records[].runs": NUMBER, "records[].success_rate": OPTIONAL_NUMBER,
    "least_energy": (list, type(None)), "least_energy[]": (dict, type(None)), "drag": (list, type(None)),
    "electronics": (list, type(None)),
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
    """The body of one speed study's section: physics checks, records, the least-energy speeds with
    no accuracy limit (``least_energy``, with the v² drag rows of ``drag``) and within the named
    limit (``best``), the answer. A summary written before the profiled law (issue 24: no
    ``least_energy``, records without the energy's parts) gets its records' common columns and a
    note instead of the tables it lacks."""
    from . import speed_study as ss

    summary = {k: nulls_as_nan(v) if k != "meta" else v for k, v in summary.items()}
    meta = summary["meta"]
    physics = summary["physics"]
    before = "Not in this summary (written before the profiled law of issue 24): run the study again for it."
    least = summary.get("least_energy")
    best = summary["best"] + (summary.get("electronics") or [])
    limits = list(dict.fromkeys(b["limit"] for b in best if "limit" in b and "binds_at_m_s" in b))
    parts = [
        f"Maps {', '.join(meta['maps'])}; controllers {', '.join(meta['controllers'])}; speeds "
        f"{', '.join(f'{v:g}' for v in meta['speeds'])} m/s; starts per map {meta['starts']} (seed {meta['seed']}) x "
        f"{len(meta['planners'])} planners; gains: {meta['gain_rule']}; accuracy constraint: "
        f"{meta['accuracy_constraint']}. {meta['means']}.",
        "", "### Physics first: straight-line motion power against the published P3-DX measurement", "",
        ss.format_power_curve(summary["power_curve"]),
        "", f"### The {meta.get('tour_map', 'lars_map1')} tour with 10 ms and 1.25 ms steps", "",
        ss.format_physics(physics["timestep"]),
        "", "### Per map, controller and speed", "", _records(summary["records"]),
        "", "### Least battery energy with no accuracy limit (the headline; the last rows with a drag c v² added)",
        "", ss.format_least(least + (summary.get("drag") or [])) if isinstance(least, list) else before,
        "", "### Least battery energy within the accuracy limit, per electronics draw", "",
        ("Limit: " + "; ".join(limits) + ".\n\n" if limits else "")
        + (ss.format_best(best) if limits else before),
        "", "### The answer", "", ss.answer(summary),
    ]
    return "\n".join(parts)


NEW_RECORD_FIELDS = ("acceleration_m_s2", "electronics_w", "timed_out", "electronics_energy_j", "cruise_energy_j",
                     "ramp_energy_j", "in_place_energy_j", "corner_energy_j")
"""Fields of a record since the profiled law (issue 24) that `speed_study.format_records` reads."""


def _records(records: list[dict]) -> str:
    """`speed_study.format_records`, or for records from before the profiled law (lacking a field
    of `NEW_RECORD_FIELDS`) the columns both kinds have."""
    from . import speed_study as ss
    from .common import markdown_table

    if all(k in r for r in records for k in NEW_RECORD_FIELDS):
        return ss.format_records(records)
    return "Records written before the profiled law (no energy parts or accelerations):\n\n" + markdown_table(
        ["map", "controller", "speed (m/s)", "runs", "success %", "time (s)", "battery (J)", "motor (J)",
         "track RMS (cm)", "track max (cm)", "contacts"],
        [[r["map"], r["controller"], f"{r['speed_m_s']:g}", r["runs"], fmt(100 * r["success_rate"], 1),
          fmt(r.get("time_s"), 1), fmt(r.get("battery_energy_j"), 0), fmt(r.get("motor_energy_j"), 1),
          fmt(100 * r["tracking_rms_m"] if r.get("tracking_rms_m") is not None else None),
          fmt(100 * r["tracking_max_m"] if r.get("tracking_max_m") is not None else None),
          r.get("shelf_contacts", "-")] for r in records])
