"""REPORT.md's section for the fleet study of chapter 3 (`qlmujoco.studies.library_multiagent`):
Table 8 of each run, the published values beside ours. Registered as a kind
(`qlmujoco.studies.report_kinds`)."""

from __future__ import annotations

import math

from .report_common import fmt
from .report_kinds import NUMBER, OPTIONAL_NUMBER, Run, kind, study_is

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
            e_pub = fmt(pub_e.get(n)) if method == "ql_cl_tl" and pub else "-"
            lines.append(f"| {n} | {r.get('label', method)} | {_pct(rate)}{rng} | {interval} | "
                         f"{fmt(pub[2], 0) if pub else '-'} | {verdict} | "
                         f"{fmt(get(r, 'steps_per_robot'))} | {fmt(get(r, 'steps_per_robot_all_runs'))} | "
                         f"{fmt(pub[0]) if pub else '-'} | {fmt(get(r, 'total_steps'))} | {fmt(pub[1]) if pub else '-'} | "
                         f"{fmt(get(r, 'efficiency_normalized'))} | {e_pub} |")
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
